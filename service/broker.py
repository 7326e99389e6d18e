"""The embedded broker: kombu's SQLAlchemy transport, except that a consumed message is deleted.

kombu's own channel marks a fetched row `visible = False` and never reads it again (an unacked message lives in
the consumer's memory and is put back as a new row when the channel closes), so its table only grows. Deleting
the row on fetch keeps exactly those semantics without the dead rows. Importing this module points kombu's
`sqla` and `sqlalchemy` URL prefixes at this transport; `service.queue` does, so every process of the service
(API, worker, reaper, CLI) uses it.
"""

from __future__ import annotations

from json import loads
from queue import Empty

from kombu.transport import TRANSPORT_ALIASES, _transport_cache
from kombu.transport import sqlalchemy as kombu_sqla
from kombu.utils.encoding import bytes_to_str
from sqlalchemy import text


class Channel(kombu_sqla.Channel):
    def _get(self, queue: str) -> dict:
        obj = self._get_or_create(queue)
        if self.session.bind.name == "sqlite":
            self.session.execute(text("BEGIN IMMEDIATE TRANSACTION"))
        try:
            msg = (self.session.query(self.message_cls).with_for_update()
                   .filter(self.message_cls.queue_id == obj.id, self.message_cls.visible != False)  # noqa: E712
                   .order_by(self.message_cls.sent_at, self.message_cls.id).limit(1).first())
            if msg is None:
                raise Empty()
            payload = loads(bytes_to_str(msg.payload))
            self.session.delete(msg)
            return payload
        finally:
            self.session.commit()


class Transport(kombu_sqla.Transport):
    Channel = Channel


for _alias in ("sqla", "sqlalchemy"):
    TRANSPORT_ALIASES[_alias] = f"{__name__}:Transport"
    _transport_cache.pop(_alias, None)
