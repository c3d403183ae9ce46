"""Fixtures shared by the whole suite: paths to the shared test data and loopback routers."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from proto.bus import open_session, router_config
from tests.support import SHARED, free_port


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.fail(f"the shared test data folder {SHARED} is missing")
    return SHARED


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """A router-mode Zenoh session on a fresh loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router: zenoh.Session = open_session(router_config([endpoint]))
    try:
        yield endpoint
    finally:
        router.close()
