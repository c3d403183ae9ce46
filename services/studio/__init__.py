"""The studio (issue 11): a browser page, served by viser on loopback, where the whole
pipeline runs as a client of the services over the bus."""

from services.studio.app import Studio, StudioState

__all__ = ["Studio", "StudioState"]
