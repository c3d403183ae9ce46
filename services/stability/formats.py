"""Readers of LEGO structure documents: StableLego's brick JSON and BrickGPT's text.

Both give ``Block``s in stud cells (x, y) and brick layers (z), with their LEGO masses, for the
``lego`` connection model:

* StableLego (``test_lego/*.json``): ``{key: {"x", "y", "z", "brick_id", "ori"}}``; ``brick_id``
  indexes the library (height x width studs, mass); ``ori = 1`` swaps height and width; the
  brick spans x..x+h-1, y..y+w-1 on layer z. The block id is the key.
* BrickGPT (``LegoBrick.to_txt``): one brick a line, ``hxw (x,y,z)``, h studs along x, w along
  y; blank lines are skipped; block ids are the line numbers of the bricks, from "1" (as its
  ``to_json``). The mass is that of the library brick of the same footprint (either way round;
  StableLego's 2x2 test weight, id "1", is never matched).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from services.stability.errors import BadFormatError, UnknownBlockTypeError
from services.stability.model import LEGO_LIBRARY, LEGO_WEIGHT_BRICK_ID, LegoBrickType
from services.stability.types import Block

DOCUMENT_FIELD: Final[str] = "structure.document"
"""The request field a document arrives in; named by every reader error."""

_BRICKGPT_LINE: Final = re.compile(r"^\s*(\d+)x(\d+)\s*\(\s*(-?\d+),\s*(-?\d+),\s*(-?\d+)\s*\)\s*$")


def brick_cells(x: int, y: int, z: int, h: int, w: int) -> NDArray[np.int64]:
    """(h * w, 3) int64 cells of an h x w brick with its minimum corner at (x, y, z)."""
    ii, jj = np.meshgrid(np.arange(x, x + h), np.arange(y, y + w), indexing="ij")
    return np.column_stack([ii.ravel(), jj.ravel(), np.full(h * w, z)]).astype(np.int64)


def _int_field(brick: Mapping[str, Any], name: str, key: str) -> int:
    value = brick.get(name)
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadFormatError(f"brick {key!r}: {name} is {value!r}, not an integer", DOCUMENT_FIELD)
    return value


def read_stablelego(text: str, library: Mapping[str, LegoBrickType] = LEGO_LIBRARY) -> list[Block]:
    """Blocks of a StableLego brick JSON document."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadFormatError(f"not JSON: {exc}", DOCUMENT_FIELD) from exc
    if not isinstance(doc, dict):
        raise BadFormatError("a StableLego document is an object of bricks", DOCUMENT_FIELD)
    blocks: list[Block] = []
    for key, brick in doc.items():
        if not isinstance(brick, dict):
            raise BadFormatError(f"brick {key!r} is not an object", DOCUMENT_FIELD)
        brick_id = str(brick.get("brick_id"))
        if brick_id not in library:
            raise UnknownBlockTypeError(
                f"brick {key!r} has brick_id {brick.get('brick_id')!r}, which the LEGO library "
                f"does not list (known: {', '.join(sorted(library, key=int))})",
                DOCUMENT_FIELD,
            )
        kind = library[brick_id]
        x, y, z = (_int_field(brick, n, key) for n in ("x", "y", "z"))
        ori = _int_field(brick, "ori", key)
        if ori not in (0, 1):
            raise BadFormatError(f"brick {key!r}: ori is {ori}, not 0 or 1", DOCUMENT_FIELD)
        h, w = kind.height_studs, kind.width_studs
        if ori == 1:
            h, w = w, h
        blocks.append(Block(str(key), brick_cells(x, y, z, h, w), kind.mass_kg))
    return blocks


def _mass_by_footprint(library: Mapping[str, LegoBrickType]) -> dict[tuple[int, int], float]:
    out: dict[tuple[int, int], float] = {}
    for brick_id, kind in library.items():
        if brick_id == LEGO_WEIGHT_BRICK_ID:
            continue
        dims = (min(kind.height_studs, kind.width_studs), max(kind.height_studs, kind.width_studs))
        out.setdefault(dims, kind.mass_kg)
    return out


def read_brickgpt(text: str, library: Mapping[str, LegoBrickType] = LEGO_LIBRARY) -> list[Block]:
    """Blocks of a BrickGPT text document (one ``hxw (x,y,z)`` brick a line)."""
    masses = _mass_by_footprint(library)
    blocks: list[Block] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        match = _BRICKGPT_LINE.match(line)
        if match is None:
            raise BadFormatError(
                f"line {line_no}: {line.strip()!r} is not 'hxw (x,y,z)'", DOCUMENT_FIELD
            )
        h, w, x, y, z = (int(g) for g in match.groups())
        dims = (min(h, w), max(h, w))
        if dims not in masses:
            known = ", ".join(f"{a}x{b}" for a, b in sorted(masses))
            raise UnknownBlockTypeError(
                f"line {line_no}: a {h}x{w} brick is not in the LEGO library (known: {known})",
                DOCUMENT_FIELD,
            )
        blocks.append(Block(str(len(blocks) + 1), brick_cells(x, y, z, h, w), masses[dims]))
    return blocks
