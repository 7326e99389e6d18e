"""FastAPI dependencies shared by the routes: settings, database session, broker client, upload store."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from typing import TypeVar

from fastapi import Request
from sqlalchemy.orm import Session

from app.settings import ApiSettings
from service.db.session import get_sessionmaker

T = TypeVar("T")


def get_app_settings(request: Request) -> ApiSettings:
    return request.app.state.settings


def releases_connection(endpoint: Callable[..., T]) -> Callable[..., T]:
    """Close the endpoint's session (returning its connection) in the endpoint's own thread.

    FastAPI runs a sync generator dependency's teardown in a later threadpool hop; a connection held until then
    by hundreds of waiting requests exhausts the pool (seen at 200 concurrent polls).
    """

    @functools.wraps(endpoint)
    def wrapper(*args: object, **kwargs: object) -> T:
        try:
            return endpoint(*args, **kwargs)
        finally:
            kwargs["session"].close()

    return wrapper


def get_session(request: Request) -> Iterator[Session]:
    session = get_sessionmaker(request.app.state.settings.resolved_database_url)()
    try:
        yield session
    finally:
        session.close()
