"""Every procedure the contract in ``proto/`` declares, found by walking its modules.

The API reference (``deploy/api_docs.py``) and the router's access control
(``deploy/security.py``) both start here, so a procedure added to ``proto/`` is documented and
classed (read-only, or a job only operators start) without a list kept by hand.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Any

import proto
from proto.procedures import JobProcedure, Procedure


@dataclass(frozen=True)
class Declared:
    """One procedure and where it is declared (``proto.voxeliser.VOXELISE``)."""

    module: str
    constant: str
    procedure: Procedure[Any, Any] | JobProcedure[Any, Any]

    @property
    def is_job(self) -> bool:
        return isinstance(self.procedure, JobProcedure)


def declared_procedures() -> list[Declared]:
    """Module-level Procedure and JobProcedure constants of every ``proto`` module, sorted by
    service then name."""
    found: dict[tuple[str, str], Declared] = {}
    for info in sorted(pkgutil.iter_modules(proto.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"proto.{info.name}")
        for constant, value in sorted(vars(module).items()):
            if isinstance(value, Procedure | JobProcedure) and constant.isupper():
                key = (value.service, value.name)
                found.setdefault(key, Declared(module.__name__, constant, value))
    return [found[k] for k in sorted(found)]


def job_procedures() -> list[JobProcedure[Any, Any]]:
    """Every long-work procedure: what only operators (and services) may start."""
    return [d.procedure for d in declared_procedures() if isinstance(d.procedure, JobProcedure)]
