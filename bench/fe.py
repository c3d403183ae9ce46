"""FE cross-check bench (§3.1.1, Figure 3.2): solve time against voxel count, and the staircase
on which the bonded continuum and the force balance disagree.

Solve times are for solid cubes of 64 to about 20,000 cells at refine = 1 (the worst case for
the direct solver's fill), median of ``--repeats`` runs of ``fe_analyse``: assembly, SuperLU
factorisation and solve, and the whole call. Then the staircase (``examples.staircase()``)
without and with the robot on its top step: the FE peak displacement (mm) and peak von Mises
stress (MPa) against the 1.78 MPa bearing strength of Table A.1, the FE verdict, and the
force balance's (``analyse``: blocks stable / total, and which fail); and the robot case at
refine 1 to 4, where the peak stress keeps growing at the corner joints (§3.1.1).

The thesis (Figure 3.2): with the robot on the top step the FE displacement peaks at 0.0413 cm,
"a fraction of a millimeter per joint", while the force balance calls the same state four of
six blocks unstable.

Run: ``.venv/bin/python bench/fe.py [--max-cells N] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import time
from typing import Final

import numpy as np

from services.stability.equilibrium import analyse
from services.stability.examples import running_bond, staircase, staircase_robot, voxels
from services.stability.fe import FeReport, fe_analyse
from services.stability.types import Block, RobotStance

CUBE_SIDES: Final[tuple[int, ...]] = (4, 8, 16, 22, 27)
"""Solid cubes of 64, 512, 4,096, 10,648 and 19,683 cells."""

WALLS: Final[tuple[tuple[int, int, int], ...]] = ((40, 2, 12), (50, 2, 30))
"""Running-bond 2x4 walls (length, width, courses) of about 1,000 and 3,000 cells: the slender
structures the planner builds, far cheaper to factorise than a cube of the same size."""

REFINE_STUDY: Final[tuple[int, ...]] = (1, 2, 3, 4)

THESIS_ROBOT_PEAK_MM: Final[float] = 0.413
"""The thesis's FE peak displacement with the robot on the top step (Figure 3.2: 0.0413 cm)."""


def cube(side: int) -> list[Block]:
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1)
    return [Block("cube", grid.reshape(-1, 3).astype(np.int64))]


def timed(blocks: list[Block], repeats: int) -> tuple[FeReport, float, float, float]:
    """The last report and the median assembly, factor-and-solve and total seconds."""
    assemble, solve, total = [], [], []
    report = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        report = fe_analyse(blocks)
        total.append(time.perf_counter() - t0)
        assemble.append(report.assemble_s)
        solve.append(report.solve_s)
    assert report is not None
    return report, float(np.median(assemble)), float(np.median(solve)), float(np.median(total))


def solve_times(max_cells: int, repeats: int) -> None:
    print(f"FE solve time, refine = 1, median of {repeats}:")
    print(
        f"{'structure':<18}{'cells':>7}{'nodes':>8}{'dofs':>8}{'assemble s':>12}"
        f"{'solve s':>9}{'total s':>9}{'max |u| um':>12}"
    )
    cases = [(f"cube {s}^3", cube(s)) for s in CUBE_SIDES]
    cases += [(f"wall {x}x{y}x{c}", running_bond(x, y, c)) for x, y, c in WALLS]
    for name, blocks in cases:
        if voxels(blocks) > max_cells:
            continue
        report, assemble_s, solve_s, total_s = timed(blocks, repeats)
        print(
            f"{name:<18}{voxels(blocks):>7}{report.n_nodes:>8}{report.n_dofs:>8}"
            f"{assemble_s:>12.3f}{solve_s:>9.3f}{total_s:>9.3f}"
            f"{report.max_displacement_m * 1e6:>12.2f}",
            flush=True,
        )


def staircase_verdicts() -> None:
    print("Staircase (Figure 3.2), FE at refine = 1 beside the force balance:")
    print(
        f"{'state':<14}{'FE max mm':>10}{'mm/joint':>9}{'at (m)':>22}{'peak vM MPa':>13}"
        f"{'bearing MPa':>13}{'FE verdict':>16}{'balance':>10}  failing"
    )
    blocks = staircase()
    joints = len(blocks)  # the ground interface and one corner interface per step above it
    peaks_mm: dict[str, float] = {}
    stances: tuple[tuple[str, list[RobotStance]], ...] = (
        ("bare", []),
        ("robot on top", [staircase_robot()]),
    )
    for name, stance in stances:
        fe = fe_analyse(blocks, stance)
        balance = analyse(blocks, stance)
        held = sum(v.status == "stable" for v in balance.blocks)
        failing = ", ".join(f"{v.block_id} {v.status}" for v in balance.failing) or "-"
        at = "(" + ", ".join(f"{c:.3f}" for c in fe.max_displacement_at_m) + ")"
        verdict = "within bearing" if fe.within_bearing else "over bearing"
        peaks_mm[name] = fe.max_displacement_m * 1e3
        print(
            f"{name:<14}{peaks_mm[name]:>10.3f}{peaks_mm[name] / joints:>9.3f}{at:>22}"
            f"{fe.peak_von_mises_pa / 1e6:>13.4f}{fe.bearing_strength_pa / 1e6:>13.2f}"
            f"{verdict:>16}{f'{held}/{len(balance.blocks)}':>10}  {failing}"
        )
    print()
    print("Robot on top, refining the mesh (peak stress at the corner joints does not converge):")
    print(f"{'refine':>6}{'elements':>10}{'FE max mm':>11}{'peak vM MPa':>13}{'solve s':>9}")
    for refine in REFINE_STUDY:
        fe = fe_analyse(blocks, [staircase_robot()], refine=refine)
        print(
            f"{refine:>6}{fe.n_elements:>10}{fe.max_displacement_m * 1e3:>11.3f}"
            f"{fe.peak_von_mises_pa / 1e6:>13.4f}{fe.solve_s:>9.3f}"
        )
    robot_mm = peaks_mm["robot on top"]
    print(
        "\nThesis, Figure 3.2: peak 0.0413 cm (0.413 mm) with the robot, 'a fraction of a "
        "millimeter per joint'; force balance four of six blocks unstable. Ours with the "
        f"robot: {robot_mm:.3f} mm, {robot_mm / THESIS_ROBOT_PEAK_MM:.1f}x the thesis's peak "
        f"({robot_mm / joints:.2f} mm per joint over {joints} joints)."
    )


def main(max_cells: int, repeats: int) -> None:
    solve_times(max_cells, repeats)
    print()
    staircase_verdicts()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-cells", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    main(args.max_cells, args.repeats)
