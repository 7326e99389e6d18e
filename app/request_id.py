"""A request id for every request: taken from a well-formed incoming `X-Request-ID`, else a fresh UUID4 hex. It
is stored in the request's state (`request.state.request_id`), returned in the `X-Request-ID` response header,
and the 500 handler puts it in the problem body and the log line, so a reported error can be found in the log."""

from __future__ import annotations

import re
import uuid

from starlette.requests import Request
from starlette.types import Message, Receive, Scope, Send

from app.asgi import HttpMiddleware

HEADER = "x-request-id"
INCOMING_RE = re.compile(r"[A-Za-z0-9._-]{8,64}")


def request_id_of(request: Request) -> str:
    """The id the middleware gave this request ("-" outside it)."""
    return getattr(request.state, "request_id", "-")


class RequestIdMiddleware(HttpMiddleware):
    """Pure ASGI middleware; install it outermost so every answer but the 500 handler's carries the header
    (that handler, outside all middleware, sets it itself)."""

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        incoming = dict(scope.get("headers") or ()).get(HEADER.encode(), b"").decode("latin-1")
        rid = incoming if INCOMING_RE.fullmatch(incoming) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = rid

        async def send_with_id(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != HEADER.encode()]
                message["headers"] = [*headers, (HEADER.encode(), rid.encode())]
            await send(message)

        await self.app(scope, receive, send_with_id)
