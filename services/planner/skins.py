"""Skins in the pipeline (§5.2.3): a panel layout for a structure's exposed faces, the loads
its panels hang on the blocks that carry them, and their place in a build order.

**Layout.** Per face direction, the exposed faces (the neighbouring cell is empty and the
target does not mark the face as an opening) are tiled greedily in reading order (the face's
plane, then up, then along): a 2x2 module where four faces are free, else a horizontal 2x1,
else a vertical 2x1; a face no module fits stays bare and is reported. A module whose plate
would share volume with one already laid (at a concave corner two plates meet in one
neighbouring cell) is not laid.

**Loads.** A panel's weight (``proto.skins.panel_weight_n``) is split equally over the cells
it covers, a downward point load on each: the stability service's ``Load``, so a clad
structure is analysed with exactly the mass its panels add (applied at the carrying cells,
not half a cell out at the plate: the Load type's point).

**Order.** A wall panel is placed from a stance on the top face of its top row of cells,
reaching down the face (``proto.skins.GROUND_REACH_COURSES``: a panel lower than that is
placed from the ground beside the structure): after the last block that carries it, and
before a block covers that stance (what would wall it in). Each panel goes in at the first
such moment; one with no such moment is reported unreachable, never placed out of order. Top
skins go after every block, once no robot needs to walk those faces again. This is the
pipeline's reach rule; the twin has no validated panel gesture yet (it sets each panel at
its moment and walks around it, ``services.twin.build``).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from proto.catalog import placement_cells
from proto.messages import BlockPlacement, Index3
from proto.skins import (
    NORMALS,
    WALL_FACES,
    Face,
    Module,
    Panel,
    SkinLayout,
    boxes_overlap,
    panel_box_m,
    panel_weight_n,
    stance_cover_cells,
    volume_cells,
)
from proto.stability import Load

Cell = tuple[int, int, int]

# In-plane axes (u along, v up) of each face: walls run along their horizontal axis and up z;
# the top runs along x and y.
_PLANE_AXES: Final[dict[Face, tuple[int, int]]] = {
    "+x": (1, 2),
    "-x": (1, 2),
    "+y": (0, 2),
    "-y": (0, 2),
    "+z": (0, 1),
}
_SHAPES: Final[tuple[tuple[Module, tuple[tuple[int, int], ...]], ...]] = (
    ("2x2", ((0, 0), (1, 0), (0, 1), (1, 1))),
    ("2x1", ((0, 0), (1, 0))),
    ("2x1", ((0, 0), (0, 1))),
)


def _as_cells(cells: NDArray[np.integer] | Iterable[Index3]) -> set[Cell]:
    arr = np.asarray(list(cells) if not isinstance(cells, np.ndarray) else cells, dtype=np.int64)
    return {(int(i), int(j), int(k)) for i, j, k in arr.reshape(-1, 3).tolist()}


def _step(cell: Cell, d: tuple[int, int, int]) -> Cell:
    return (cell[0] + d[0], cell[1] + d[1], cell[2] + d[2])


def exposed_faces(cells: set[Cell], face: Face) -> set[Cell]:
    """The cells whose ``face`` neighbour is empty (a side face at k = 0 included)."""
    normal = NORMALS[face]
    return {c for c in cells if _step(c, normal) not in cells}


def skin_layout(
    cells: NDArray[np.integer] | Iterable[Index3],
    faces: Sequence[Face] = WALL_FACES,
    openings: Iterable[tuple[Index3, Face]] = (),
    blocks: Sequence[BlockPlacement] | None = None,
) -> SkinLayout:
    """Panels over the exposed ``faces`` of ``cells`` (module docstring), none over the
    ``openings`` ((cell, face) pairs the target leaves open). With the build order
    ``blocks``, a module is laid only where it has a moment to be placed (``panel_window``):
    where a 2x2 has none a 2x1 may, and a face none fits stays bare."""
    occupied = _as_cells(cells)
    owner = _block_of_cell(blocks) if blocks is not None else None
    open_faces = {((int(c[0]), int(c[1]), int(c[2])), f) for c, f in openings}
    panels: list[Panel] = []
    bare: dict[str, list[Index3]] = {}
    n_openings = 0
    plates_at: dict[Cell, list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = defaultdict(list)
    for face in faces:
        u_axis, v_axis = _PLANE_AXES[face]
        normal_axis = "xyz".index(face[1])
        exposed = exposed_faces(occupied, face)
        n_openings += sum((c, face) in open_faces for c in exposed)
        free = {c for c in exposed if (c, face) not in open_faces}
        claimed: set[Cell] = set()
        left: list[Index3] = []
        for c in sorted(free, key=lambda c: (c[normal_axis], c[v_axis], c[u_axis])):
            if c in claimed:
                continue
            for module, shape in _SHAPES:
                group = []
                for du, dv in shape:
                    g = list(c)
                    g[u_axis] += du
                    g[v_axis] += dv
                    group.append((g[0], g[1], g[2]))
                if not all(g in free and g not in claimed for g in group):
                    continue
                panel = Panel(module=module, face=face, cells=group)
                if owner is not None and not _placeable(panel, owner):
                    continue
                box = panel_box_m(panel)
                homes = [(int(a), int(b), int(k)) for a, b, k in volume_cells(panel).tolist()]
                if any(boxes_overlap(box, other) for h in homes for other in plates_at[h]):
                    continue
                for h in homes:
                    plates_at[h].append(box)
                claimed.update(group)
                panels.append(panel)
                break
            else:
                left.append(c)
        if left:
            bare[face] = left
    return SkinLayout(panels=panels, bare=bare, openings=n_openings)


def panel_loads(layout: SkinLayout) -> list[Load]:
    """The panels' weight as downward point loads on the cells they cover, summed per cell."""
    per_cell: dict[Cell, float] = defaultdict(float)
    for panel in layout.panels:
        share_n = panel_weight_n(panel.module) / len(panel.cells)
        for c in panel.cells:
            per_cell[(int(c[0]), int(c[1]), int(c[2]))] += share_n
    return [Load(cell=c, force_n=f) for c, f in sorted(per_cell.items())]


Step = tuple[Literal["block", "panel"], int]


@dataclass(frozen=True)
class SkinOrder:
    """A build order with its panels: ``steps`` ("block", i) and ("panel", p) in placing
    order; ``unreachable``: panels with no moment they can be placed (index, why)."""

    steps: tuple[Step, ...]
    unreachable: tuple[tuple[int, str], ...]


def _block_of_cell(blocks: Sequence[BlockPlacement]) -> dict[Cell, int]:
    owner: dict[Cell, int] = {}
    for b, placement in enumerate(blocks):
        for c in placement_cells(
            placement.block, placement.yaw_quarter_turns, placement.anchor
        ).tolist():
            owner[(int(c[0]), int(c[1]), int(c[2]))] = b
    return owner


def _carriers(panel: Panel, owner: dict[Cell, int]) -> set[int]:
    cells = [(int(c[0]), int(c[1]), int(c[2])) for c in panel.cells]
    missing = [c for c in cells if c not in owner]
    if missing:
        raise ValueError(f"panel over cells no block fills: {missing}")
    return {owner[c] for c in cells}


def _stance_cover(panel: Panel, owner: dict[Cell, int]) -> set[int]:
    """The blocks that would cover the panel's stance (``proto.skins.stance_cover_cells``)."""
    return {owner[c] for c in stance_cover_cells(panel) if c in owner}


def _placeable(panel: Panel, owner: dict[Cell, int]) -> bool:
    """Whether some moment of the build order lets the panel go in (module docstring)."""
    return max(_carriers(panel, owner)) < min(_stance_cover(panel, owner), default=len(owner))


def panel_window(panel: Panel, owner: dict[Cell, int], n_blocks: int) -> tuple[int, int]:
    """(after, before): the panel may be placed once blocks ``0..after`` stand and before
    block ``before`` is placed (``n_blocks``: never walled in), for blocks placed in index
    order. ``after`` is the last block carrying it; ``before`` the first block over its
    stance (module docstring)."""
    return max(_carriers(panel, owner)), min(_stance_cover(panel, owner), default=n_blocks)


def order_with_skin(blocks: Sequence[BlockPlacement], layout: SkinLayout) -> SkinOrder:
    """The blocks in their order with every reachable panel at its earliest moment (after
    its carriers); top skins after the last block."""
    owner = _block_of_cell(blocks)
    n = len(blocks)
    after_block: dict[int, list[int]] = defaultdict(list)
    last: list[int] = []
    unreachable: list[tuple[int, str]] = []
    for p, panel in enumerate(layout.panels):
        after, before = panel_window(panel, owner, n)
        if panel.face == "+z":
            last.append(p)
        elif after < before:
            after_block[after].append(p)
        else:
            unreachable.append(
                (p, f"block {before} covers its stance before block {after} carries it")
            )
    steps: list[Step] = []
    for b in range(n):
        steps.append(("block", b))
        steps += [("panel", p) for p in after_block[b]]
    steps += [("panel", p) for p in last]
    return SkinOrder(tuple(steps), tuple(unreachable))


def order_problems(
    blocks: Sequence[BlockPlacement], layout: SkinLayout, steps: Sequence[Step]
) -> list[str]:
    """What is wrong with ``steps`` as a clad build: a panel before its carriers or after
    what covers its stance, a top skin before the last block, a block or panel missing or
    twice. Empty when the order is sound."""
    owner = _block_of_cell(blocks)
    n = len(blocks)
    problems: list[str] = []
    placed_blocks = [i for kind, i in steps if kind == "block"]
    if sorted(placed_blocks) != list(range(n)):
        problems.append("the blocks are not each placed once")
    placed: set[int] = set()
    seen: set[int] = set()
    for kind, i in steps:
        if kind == "block":
            placed.add(i)
            continue
        if i in seen:
            problems.append(f"panel {i} placed twice")
        seen.add(i)
        panel = layout.panels[i]
        waiting = _carriers(panel, owner) - placed
        if waiting:
            problems.append(f"panel {i} before block {min(waiting)}, which carries it")
        if panel.face == "+z" and len(placed) < n:
            problems.append(f"top panel {i} before the last block")
        covered = _stance_cover(panel, owner) & placed
        if covered:
            problems.append(f"panel {i} after block {min(covered)} covered its stance")
    return problems
