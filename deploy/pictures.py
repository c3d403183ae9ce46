"""Pictures of cells: an isometric render of the occupied voxels, drawn with Pillow.

Only faces that touch an empty neighbour are drawn, far to near (painter's order), seen from
(+x, -y, +z), so a 10,000-cell house renders in well under a second. Colour follows the layer
height; the three visible face directions get three shades so edges read without outlines.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

VIEW_DIR: Final = np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0)
"""Direction towards the viewer: visible faces are +x, -y and +z."""
Colours = NDArray[np.floating]
"""(n, 3) RGB per cell, 0..255."""
SCREEN_RIGHT: Final = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
SCREEN_UP: Final = np.cross(VIEW_DIR, SCREEN_RIGHT)
MIN_OUTLINE_PX: Final[float] = 6.0
"""Below this many pixels per cell, edges are left out: they would only darken the picture."""

# a perceptual ramp (viridis stops) for layer height
_RAMP: Final = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64
)
_SHADE: Final = {"z": 1.0, "x": 0.78, "y": 0.62}

# unit-square corners of each visible face, as offsets from the cell's min corner
_FACES: Final[dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]]] = {
    "z": (np.array([0, 0, 1]), np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)),
    "x": (np.array([1, 0, 0]), np.array([[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]], float)),
    "y": (np.array([0, -1, 0]), np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], float)),
}


def _ramp(t: NDArray[np.float64]) -> NDArray[np.float64]:
    pos = np.clip(t, 0.0, 1.0) * (len(_RAMP) - 1)
    lo = np.floor(pos).astype(int).clip(0, len(_RAMP) - 2)
    frac = (pos - lo)[:, None]
    colours: NDArray[np.float64] = _RAMP[lo] * (1 - frac) + _RAMP[lo + 1] * frac
    return colours


def render_cells(
    cells: NDArray[np.integer],
    title: str = "",
    size_px: tuple[int, int] = (960, 720),
    cell_colours: NDArray[np.floating] | None = None,
) -> Image.Image:
    """An isometric picture of the cells.

    cells: (n, 3) integer cell indices. cell_colours: optional (n, 3) RGB in 0..255 per cell
    (a verdict, a block identity); by default the colour follows the layer height.
    Returns an RGB image.
    """
    image = Image.new("RGB", size_px, (250, 250, 247))
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=18)
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    if title:
        draw.text((16, 12), title, fill=(30, 30, 30), font=font)
    if cells.shape[0] == 0:
        draw.text((16, 40), "no occupied cells", fill=(160, 30, 30), font=font)
        return image
    occupied = {tuple(c) for c in cells.tolist()}
    z_max = max(1, int(cells[:, 2].max()))
    quads: list[tuple[float, NDArray[np.float64], tuple[int, int, int]]] = []
    base = (
        np.asarray(cell_colours, dtype=np.float64).reshape(-1, 3)
        if cell_colours is not None
        else _ramp(cells[:, 2] / z_max)
    )
    for axis, (normal, corners) in _FACES.items():
        neighbour = cells + normal
        exposed = np.array([tuple(n) not in occupied for n in neighbour.tolist()], dtype=bool)
        for idx in np.flatnonzero(exposed):
            cell = cells[idx]
            rgb = tuple(int(v * _SHADE[axis]) for v in base[idx])
            pts = cell + corners
            depth = float((cell + 0.5) @ VIEW_DIR) + 0.01 * float(normal @ VIEW_DIR)
            quads.append((depth, pts, (rgb[0], rgb[1], rgb[2])))
    all_pts = np.concatenate([q[1] for q in quads])
    sx, sy = all_pts @ SCREEN_RIGHT, all_pts @ SCREEN_UP
    margin, top = 24, 44
    scale = min(
        (size_px[0] - 2 * margin) / max(np.ptp(sx), 1e-9),
        (size_px[1] - top - margin) / max(np.ptp(sy), 1e-9),
    )
    x0 = margin + ((size_px[0] - 2 * margin) - np.ptp(sx) * scale) / 2 - sx.min() * scale
    y0 = (
        size_px[1]
        - margin
        - ((size_px[1] - top - margin) - np.ptp(sy) * scale) / 2
        + sy.min() * scale
    )
    outline = scale >= MIN_OUTLINE_PX  # cell edges only where a cell is big enough to show them
    for _depth, pts, rgb in sorted(quads, key=lambda q: q[0]):
        u = x0 + (pts @ SCREEN_RIGHT) * scale
        v = y0 - (pts @ SCREEN_UP) * scale
        edge = tuple(int(c * 0.8) for c in rgb) if outline else None
        draw.polygon(list(zip(u.tolist(), v.tolist(), strict=True)), fill=rgb, outline=edge)
    return image


def save_cells_picture(path: Path, cells: NDArray[np.integer], title: str = "") -> Path:
    """Render the cells and write a PNG; returns the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    render_cells(cells, title).save(path, format="PNG", optimize=True)
    return path


def contact_sheet(
    items: Sequence[tuple[NDArray[np.integer], str] | tuple[NDArray[np.integer], str, Colours]],
    columns: int = 4,
    tile_px: tuple[int, int] = (480, 360),
) -> Image.Image:
    """Several renders on one page, ``columns`` across, each titled: (cells, title) or
    (cells, title, per-cell colours)."""
    rows = max(1, -(-len(items) // columns))
    sheet = Image.new("RGB", (tile_px[0] * columns, tile_px[1] * rows), (255, 255, 255))
    for i, item in enumerate(items):
        colours = item[2] if len(item) == 3 else None
        tile = render_cells(item[0], item[1], size_px=tile_px, cell_colours=colours)
        sheet.paste(tile, ((i % columns) * tile_px[0], (i // columns) * tile_px[1]))
    return sheet


VERDICT_MAGENTA: Final = (214.0, 0.0, 160.0)
"""The colour reserved for a block that admits no admissible force assignment (§3.1 figures)."""
_SCORE_RAMP: Final = np.array([[40, 170, 80], [240, 215, 60], [235, 90, 40]], dtype=np.float64)


def score_colours(scores: NDArray[np.floating], failing: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per-cell colours for stability scores: green (0) through yellow to red (near 1) for
    blocks that stand, magenta for blocks that fail. scores, failing: (n,). Returns (n, 3)."""
    t = np.clip(np.asarray(scores, dtype=np.float64), 0.0, 1.0) * (len(_SCORE_RAMP) - 1)
    lo = np.floor(t).astype(int).clip(0, len(_SCORE_RAMP) - 2)
    frac = (t - lo)[:, None]
    colours: NDArray[np.float64] = _SCORE_RAMP[lo] * (1 - frac) + _SCORE_RAMP[lo + 1] * frac
    colours[np.asarray(failing, dtype=bool)] = VERDICT_MAGENTA
    return colours


SKIN_RGB: Final[dict[str, tuple[float, float, float]]] = {
    "bare": (200.0, 190.0, 170.0),
    "2x2": (40.0, 140.0, 150.0),
    "2x1": (230.0, 140.0, 40.0),
}
"""A clad structure's colours: a cell no panel covers (sand), under a 2x2 (teal) or a 2x1
(orange) panel."""


def clad_colours(cells: NDArray[np.integer], panels: Sequence[Any]) -> NDArray[np.float64]:
    """Per-cell colours (n, 3) of ``cells``: each cell a panel covers (``panels``: objects
    with ``module`` and ``cells``, as ``proto.skins.Panel``) in its module's ``SKIN_RGB``
    colour, the last panel winning; the rest sand."""
    index = {(int(c[0]), int(c[1]), int(c[2])): n for n, c in enumerate(np.asarray(cells).tolist())}
    colours = np.tile(np.asarray(SKIN_RGB["bare"]), (len(index), 1))
    for panel in panels:
        for c in panel.cells:
            colours[index[(int(c[0]), int(c[1]), int(c[2]))]] = SKIN_RGB[panel.module]
    return colours
