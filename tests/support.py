"""Helpers the tests share: where the repository and the shared test data are, free ports."""

from __future__ import annotations

from pathlib import Path

from deploy.site import free_loopback_port

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED = REPO_ROOT.parent / "shared"


free_port = free_loopback_port
