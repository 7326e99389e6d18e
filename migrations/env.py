"""Alembic environment: the URL is the `sqlalchemy.url` set by service.db.session, else DATABASE_URL / the default."""

from __future__ import annotations

from alembic import context

from service.db.models import Base
from service.db.session import make_engine
from service.settings import ServiceSettings

config = context.config


def _url() -> str:
    url = config.get_main_option("sqlalchemy.url")
    return url or ServiceSettings().resolved_database_url


def run_migrations_offline() -> None:
    context.configure(url=_url(), target_metadata=Base.metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    engine = make_engine(_url())
    with engine.connect() as connection:
        context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
