"""What the bridge tests share: a small macro table, metrics, and an event recorder."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from prometheus_client import CollectorRegistry

from proto.twin import MacroMissing, MacroPoses, MacrosReply
from services.bridge.macros import MacroTable
from services.bridge.metrics import BridgeMetrics, bridge_metrics

ACTIONS = ("goForward", "switchLeg", "turnLeft")


def small_table() -> MacroTable:
    """goForward and turnLeft in every payload and parity, switchLeg at split 0; turnLeft's
    carrying/b variant failed validation."""
    macros, missing = [], []
    for action in ACTIONS:
        for payload in ("empty", "carrying"):
            for parity in ("a", "b"):
                if (action, payload, parity) == ("turnLeft", "carrying", "b"):
                    missing.append(
                        MacroMissing(action=action, payload=payload, parity=parity,
                                     entry_split_half=0, reason="keyframe 7 misses by 6 mm")
                    )  # fmt: skip
                    continue
                q = np.linspace(0.0, 1.0, 22 * 5).reshape(22, 5)
                macros.append(
                    MacroPoses(action=action, payload=payload, parity=parity,
                               entry_split_half=0, duration_s=9.0, joint_angles_rad=q)
                )  # fmt: skip
    reply = MacrosReply(
        model_hash="ab" * 32, library_key="cd" * 32, unchanged=False, actions=[*ACTIONS, "pickup"],
        macros=macros, missing=missing,
    )  # fmt: skip
    return MacroTable(reply)


def metrics() -> tuple[BridgeMetrics, CollectorRegistry]:
    registry = CollectorRegistry()
    return bridge_metrics(registry), registry


@dataclass
class Events:
    """Records ``on_event`` calls as dicts, thread-safe, with a bounded wait."""

    seen: list[dict[str, Any]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, robot: str, kind: str, **fields: Any) -> None:
        with self._lock:
            self.seen.append({"robot": robot, "kind": kind, **fields})

    def kinds(self, kind: str) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self.seen if e["kind"] == kind]

    def wait(self, test: Callable[[], bool], timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not test():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out; events: {[e['kind'] for e in self.seen][-30:]}")
            time.sleep(0.005)
