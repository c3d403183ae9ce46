"""The stability service's exceptions: broken input or a broken solver, never a verdict.

An unstable structure is an answer (``StabilityReport(stable=False, ...)``); these are for input
the oracle cannot take and for a solver that did not finish. Each carries a ``code`` and a
``field`` (the request field at fault), which the adapter turns into a structured ErrorReply.

StabilityError                  base (proto.errors.ServiceError)
├── BadStructureError           bad_structure: malformed block list (shape, dtype, ids, mass)
│   ├── OverlappingBlocksError  overlapping_blocks: two blocks claim one cell
│   ├── BlockOutsideGridError   block_outside_grid: a cell below the ground layer (k < 0)
│   └── StructureTooLargeError  structure_too_large: more blocks than one LP takes
├── BadLoadError                bad_load: a NaN/negative load, a load or foot on an empty cell
├── BadSettingsError            bad_settings: a capacity or weight that is not positive, finite
├── UnknownBlockTypeError       unknown_block_type: a brick size or id no library lists
├── BadFormatError              bad_format: a document the reader cannot parse
└── SolverFailedError           solver_failed: HiGHS did not reach an optimum
"""

from __future__ import annotations

from proto.errors import ServiceError


class StabilityError(ServiceError):
    """Base of the stability service's errors; ``code`` and ``field`` form the error reply."""

    code: str = "stability_error"


class BadStructureError(StabilityError):
    code = "bad_structure"


StructureError = BadStructureError
"""The name the adapter (``handlers.py``) uses for a malformed structure."""


class OverlappingBlocksError(BadStructureError):
    code = "overlapping_blocks"


class BlockOutsideGridError(BadStructureError):
    code = "block_outside_grid"


class StructureTooLargeError(BadStructureError):
    code = "structure_too_large"


class BadLoadError(StabilityError):
    code = "bad_load"


class BadSettingsError(StabilityError):
    code = "bad_settings"


class UnknownBlockTypeError(StabilityError):
    code = "unknown_block_type"


class BadFormatError(StabilityError):
    code = "bad_format"


class SolverFailedError(StabilityError):
    code = "solver_failed"
