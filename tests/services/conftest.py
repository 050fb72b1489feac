"""Fixtures of the service tests: one embedded router per module and a client session on it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import zenoh

from app.bus.session import open_session
from tests.services.support import router_on_free_port


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    yield from router_on_free_port()


@pytest.fixture(scope="module")
def client(endpoint: str) -> Iterator[zenoh.Session]:
    with open_session(connect=endpoint) as session:
        yield session
