"""Calls of the site launcher itself: which services are live, and stopping the site."""

from __future__ import annotations

from typing import Final

from proto import keys
from proto.messages import Empty, Message
from proto.procedures import Procedure


class LiveService(Message):
    """One service instance that holds a liveliness token on the site."""

    service: str
    instance: str


class SiteStatus(Message):
    """The site's router endpoints, its live services and the services it is meant to run."""

    site: str
    router: list[str]
    services: list[LiveService]
    expected: list[str]


STATUS: Final = Procedure(keys.SITE_SERVICE, "status", Empty, SiteStatus)
DOWN: Final = Procedure(keys.SITE_SERVICE, "down", Empty, SiteStatus)
