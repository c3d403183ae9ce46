"""The evaluation's sections, each a client of the site (issue 14): what ``latticetwin
evaluate`` asks the running services, and the plain data (JSON-able dicts) it keeps of their
replies. No service function is imported: every number is a reply over the bus.

``Profile`` says what one evaluation runs (``deploy.evaluate`` holds the quick and full ones);
``Context`` carries the client and caches the voxeliser's grids and the plan jobs a run has
already asked, so the builds reuse the sequences' plans.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from deploy.cli_stability import analyse_structure, unstable_voxels
from proto import codec, keys
from proto.client import Client
from proto.evolver import EVOLVE, SUPPORTS, EvolveReply, EvolveRequest, SupportsRequest
from proto.fleet import BUILD as FLEET_BUILD
from proto.fleet import FleetBuildRequest, SceneStructure, VillageScene
from proto.lattice import GRAVITY_M_PER_S2, ROBOT_MASS_KG, SNAP_FIT_FRESH_N
from proto.messages import Structure
from proto.planner import PATTERN, PLAN, PatternRequest, PlanReply, PlanRequest, PlanStrategy
from proto.stability import (
    ANALYSE,
    LOAD_MAP,
    AnalyseRequest,
    Load,
    LoadMapRequest,
    StructureInput,
)
from proto.twin import BUILD as TWIN_BUILD
from proto.twin import BuildRequest
from proto.voxeliser import VOXELISE, VoxeliseReply, VoxeliseRequest
from services.fleet import cost

SECTIONS: Final[tuple[str, ...]] = (
    "patterns",
    "sequences",
    "evolution",
    "builds",
    "cost",
    "stability",
)
"""The report's sections, in Chapter 6's order (the stability solve times last)."""

EVALUATE_SERVICES: Final[tuple[str, ...]] = tuple(s for s in keys.SERVICES if s != "bridge")
"""The services a local site started for the evaluation runs (the bridge is not asked)."""

JOB_TIMEOUT_S: Final[float] = 24 * 3600.0
"""Longest wait for one job: an uncapped policy on the hardest patch can take hours here."""

CALL_TIMEOUT_S: Final[float] = 600.0
"""Per-call timeout: a support search on the largest structure takes minutes."""

ROBOT_WEIGHT_N: Final[float] = ROBOT_MASS_KG * GRAVITY_M_PER_S2
"""One robot's weight (Table A.2: 44.1 N), the load of the load map's checks."""


@dataclass(frozen=True)
class Profile:
    """What one evaluation runs: the structures of each section and the training budget."""

    name: str
    """The profile's name: "quick", "full" or a test's own."""
    pattern_structures: tuple[str, ...]
    """§6.1's targets (Fig. 6.1: the simple bench, enclosed bench, archway, covered shelter and
    voxel cart)."""
    ilp_time_limit_s: float
    """The staggered MIP's time limit per structure."""
    plan_structures: tuple[str, ...]
    """Structures planned by the search (§6.2.1's suite)."""
    rl_structures: tuple[str, ...]
    """Structures planned by the policy, once per seed."""
    rl_max_env_steps: int | None
    """Cap on the PPO steps of one patch (None: uncapped, as the thesis's runs)."""
    evolve_structures: tuple[str, ...]
    """Targets of the evolver (Table 6.1's shapes; the arche for Fig. 6.7)."""
    build_structures: tuple[tuple[str, int], ...]
    """(structure, robots) built by the fleet in Fig. 6.8's three modes."""
    cube_edges: tuple[int, ...]
    """Edges of the solid cubes of Fig. 6.9 (at most 16: one workspace)."""
    stability_structures: tuple[str, ...]
    """Table D.3 structures whose greedy layout is timed in the force balance."""
    loadmap_structures: tuple[str, ...]
    """Structures (their MIP layout) whose load map is compared with exact solves."""
    loadmap_checks: int
    """Exact solves per load-map structure (evenly spaced walkable top cells)."""
    seeds: tuple[int, ...] = (0, 1)
    """The policy's seeds."""
    check_stances: bool = True
    """Whether the fleet's builds check every stance with the stability service (the build
    job's default). Off, the builds are Fig. 6.8's as the thesis ran them, with no stance
    checks: on a 1,700-voxel state one check costs seconds here (a limit-load or exact solve
    per stance), so the full profile's fifteen builds would take hours."""
    warm_start: bool = True
    """Start every patch's policy from the registry's cantilever policy (§3.3.4, §3.4.2),
    trained first on a fresh site (minutes here); False trains each patch from scratch."""


@dataclass
class Context:
    """One evaluation's client, profile and progress line."""

    client: Client
    profile: Profile
    note: Callable[[str], None] = print
    _grids: dict[str, VoxeliseReply] = field(default_factory=dict)
    _plans: dict[tuple[str, str, int], PlanReply] = field(default_factory=dict)

    def voxels(self, name: str) -> VoxeliseReply:
        """The voxeliser's cells of a named structure (asked once per run)."""
        if name not in self._grids:
            self._grids[name] = self.client.call(VOXELISE, VoxeliseRequest(structure=name))
        return self._grids[name]

    def plan(self, name: str, strategy: PlanStrategy, seed: int = 0) -> tuple[PlanReply, float]:
        """A ``plan`` job and its round trip, seconds (0 when this run asked it already)."""
        key = (name, strategy, seed)
        if key in self._plans:
            return self._plans[key], 0.0
        request = PlanRequest(
            target=self.voxels(name).grid,
            name=name,
            strategy=strategy,
            seed=seed,
            max_env_steps=self.profile.rl_max_env_steps if strategy == "rl" else None,
            warm_start=self.profile.warm_start,
        )
        t0 = time.perf_counter()
        reply = self.client.run_job(PLAN, request, timeout_s=JOB_TIMEOUT_S)
        self._plans[key] = reply
        return reply, time.perf_counter() - t0


# -- §6.1: patterns and supports ---------------------------------------------------------------


def patterns_section(ctx: Context) -> dict[str, Any]:
    """Greedy and staggered-MIP layouts judged by the force balance; supports under the greedy
    layouts that fail, by columns and by tree."""
    rows: list[dict[str, Any]] = []
    supports: list[dict[str, Any]] = []
    for name in ctx.profile.pattern_structures:
        voxels = ctx.voxels(name)
        layouts: dict[str, Structure] = {}
        for strategy in ("greedy", "ilp"):
            ctx.note(f"patterns: {name} {strategy}")
            t0 = time.perf_counter()
            pattern = ctx.client.call(
                PATTERN,
                PatternRequest(
                    target=voxels.grid,
                    name=name,
                    strategy=strategy,
                    time_limit_s=ctx.profile.ilp_time_limit_s,
                ),
            )
            verdict = analyse_structure(ctx.client, pattern.structure, SNAP_FIT_FRESH_N)
            unstable, placed = unstable_voxels(verdict)
            layouts[strategy] = pattern.structure
            rows.append(
                {
                    "structure": name,
                    "voxels": voxels.n_cells,
                    "strategy": strategy,
                    "blocks": len(pattern.structure.blocks),
                    "untileable": int(pattern.untileable.shape[0]),
                    "status": pattern.status,
                    "pattern_s": pattern.solve_s,
                    "unstable_voxels": unstable,
                    "placed_voxels": placed,
                    "pass_rate": 1.0 - unstable / placed if placed else 1.0,
                    "solve_s": verdict.solve_s,
                    "wall_s": time.perf_counter() - t0,
                }
            )
        if rows[-2]["unstable_voxels"] == 0:
            continue  # the greedy layout stands: no supports (Fig. 6.2 leaves it out)
        for mode in ("columns", "tree"):
            ctx.note(f"supports: {name} {mode}")
            reply = ctx.client.call(
                SUPPORTS, SupportsRequest(structure=layouts["greedy"], mode=mode)
            )
            supports.append(
                {
                    "structure": name,
                    "mode": mode,
                    "support_voxels": reply.support_voxels,
                    "structure_voxels": reply.structure_voxels,
                    "fraction": reply.fraction,
                    "iterations": reply.iterations,
                    "stable": reply.stable,
                    "seconds": reply.seconds,
                }
            )
    return {"patterns": rows, "supports": supports}


# -- §6.2: sequence planning -------------------------------------------------------------------


def plan_row(name: str, seed: int | None, reply: PlanReply, wall_s: float) -> dict[str, Any]:
    """One plan's figures: funnel, legal placements, cost, and each unique patch's cost."""
    unique = [p for p in reply.patches if p.representative == p.patch_id]
    widest = max(unique, key=lambda p: p.on_target) if unique else None
    return {
        "structure": name,
        "strategy": reply.strategy,
        "seed": seed,
        "voxels": reply.voxels_required,
        "patches": len(reply.patches),
        "unique_patches": reply.unique_patches,
        "coverage": reply.coverage,
        "buildable": reply.buildable and reply.coverage >= 1.0,
        "unstable_voxels": reply.unstable_voxels,
        "blocks": reply.blocks,
        "stagger_fraction": reply.stagger_fraction,
        "env_steps": reply.env_steps,
        "train_s": reply.train_s,
        "plan_s": reply.plan_s,
        "certify_s": reply.certify_s,
        "wall_s": wall_s,
        "legal_median": reply.legal_median,
        "legal_p90": reply.legal_p90,
        "funnel": None
        if widest is None
        else [widest.conceivable, widest.in_bounds, widest.on_target, widest.legal_median],
        "patch_costs": [
            {"steps": p.env_steps, "train_s": p.train_s, "solve_s": p.solve_s, "stop": p.stop}
            for p in unique
        ],
    }


def sequences_section(ctx: Context) -> dict[str, Any]:
    """The suite planned by the search, and by the policy once per seed, as ``plan`` jobs."""
    rows: list[dict[str, Any]] = []
    suites: list[dict[str, Any]] = []
    t_suite = time.perf_counter()
    for name in ctx.profile.plan_structures:
        ctx.note(f"sequences: {name} search")
        reply, wall_s = ctx.plan(name, "search")
        rows.append(plan_row(name, None, reply, wall_s))
    suites.append({"strategy": "search", "seed": None, "wall_s": time.perf_counter() - t_suite})
    for seed in ctx.profile.seeds:
        t_suite = time.perf_counter()
        for name in ctx.profile.rl_structures:
            ctx.note(f"sequences: {name} rl seed {seed}")
            reply, wall_s = ctx.plan(name, "rl", seed)
            rows.append(plan_row(name, seed, reply, wall_s))
        suites.append({"strategy": "rl", "seed": seed, "wall_s": time.perf_counter() - t_suite})
    return {
        "plans": rows,
        "suites": suites,
        "rl_max_env_steps": ctx.profile.rl_max_env_steps,
        "warm_start": ctx.profile.warm_start,
    }


# -- §6.3: target evolution --------------------------------------------------------------------


def evolve_row(name: str, reply: EvolveReply, wall_s: float) -> dict[str, Any]:
    """One evolution's row of Table 6.1 and its patch-wise growth (Fig. 6.7)."""
    return {
        "structure": name,
        "voxels_raw": reply.voxels_raw,
        "voxels_grown": reply.voxels_grown,
        "voxels_used": reply.voxels_used,
        "coverage": reply.coverage,
        "buildable": reply.buildable and reply.coverage >= 1.0,
        "blocks": reply.blocks,
        "outcome": reply.outcome,
        "violations": list(reply.violations),
        "detect_grow_s": reply.detect_grow_s,
        "probe_s": reply.probe_s,
        "plan_s": reply.plan_s,
        "total_s": reply.total_s,
        "wall_s": wall_s,
        "env_steps": reply.plan.env_steps,
        "patches": [
            {"patch": p.patch_id, "voxels": p.voxels, "added": p.added_voxels}
            for p in reply.patches
        ],
    }


def evolution_section(ctx: Context) -> dict[str, Any]:
    """Each target detected, probed, grown and built by the policy (seed 0) as ``evolve``."""
    rows: list[dict[str, Any]] = []
    for name in ctx.profile.evolve_structures:
        ctx.note(f"evolution: {name}")
        request = EvolveRequest(
            target=ctx.voxels(name).grid,
            name=name,
            strategy="rl",
            seed=ctx.profile.seeds[0],
            max_env_steps=ctx.profile.rl_max_env_steps,
            warm_start=ctx.profile.warm_start,
        )
        t0 = time.perf_counter()
        reply = ctx.client.run_job(EVOLVE, request, timeout_s=JOB_TIMEOUT_S)
        rows.append(evolve_row(name, reply, time.perf_counter() - t0))
    return {
        "evolutions": rows,
        "rl_max_env_steps": ctx.profile.rl_max_env_steps,
        "warm_start": ctx.profile.warm_start,
    }


# -- §6.4: builds in three modes ---------------------------------------------------------------

BUILD_MODES: Final[tuple[tuple[str, bool, bool], ...]] = (
    ("sequential", False, True),
    ("step_on", True, True),
    ("parallel", False, False),
)
"""Fig. 6.8's modes: (name, step-on, one robot at a time)."""


def builds_section(ctx: Context) -> dict[str, Any]:
    """Each structure planned by the search (every prefix certified; by the policy, first
    seed, where the search does not cover it) and built by its fleet in Fig. 6.8's three
    modes, on the fleet's simulated clock."""
    rows: list[dict[str, Any]] = []
    for name, robots in ctx.profile.build_structures:
        plan, _ = ctx.plan(name, "search")
        if plan.coverage < 1.0:
            ctx.note(f"builds: {name}: the search covers {plan.coverage:.0%}; the policy plans it")
            by_policy, _ = ctx.plan(name, "rl", ctx.profile.seeds[0])
            plan = by_policy if by_policy.coverage > plan.coverage else plan
        blocks, coverage = list(plan.structure.blocks), plan.coverage
        strategy: str = plan.strategy
        if coverage < 1.0:  # a target the mask cannot build as it is grows first (§3.4)
            ctx.note(f"builds: {name}: the plans cover {coverage:.0%}; the evolver grows it")
            grown = ctx.client.run_job(
                EVOLVE,
                EvolveRequest(target=ctx.voxels(name).grid, name=name, strategy="search"),
                timeout_s=JOB_TIMEOUT_S,
            )
            if grown.coverage > coverage:
                blocks, coverage = list(grown.structure.blocks), grown.coverage
                strategy = f"evolved ({grown.outcome}), search"
        entry = SceneStructure(id=name[:32], name=name, blocks=blocks, robots=robots)
        scene = VillageScene(name=f"eval-{name}"[:64], structures=[entry])
        row: dict[str, Any] = {
            "structure": name,
            "robots": robots,
            "voxels": ctx.voxels(name).n_cells,
            "plan_coverage": coverage,
            "plan_strategy": strategy,
        }
        for mode, step_on, sequential in BUILD_MODES:
            ctx.note(f"builds: {name} ({robots} robots) {mode}")
            reply = ctx.client.run_job(
                FLEET_BUILD,
                FleetBuildRequest(
                    scene=scene,
                    real_mode=step_on,
                    sequential=sequential,
                    play=False,
                    check_stances=ctx.profile.check_stances,
                ),
                timeout_s=JOB_TIMEOUT_S,
            )
            row[mode] = {
                "sim_s": reply.sim_time_s,
                "moves": reply.moves,
                "placements": reply.placements,
                "planned": sum(s.placements_planned for s in reply.structures),
                "failed": sum(len(s.failed) for s in reply.structures),
                "wall_s": reply.wall_s,
            }
        rows.append(row)
    return {"builds": rows, "check_stances": ctx.profile.check_stances}


# -- §6.5: solid cubes and throughput ----------------------------------------------------------


def cost_section(ctx: Context) -> dict[str, Any]:
    """Solid cubes of 2x2 blocks built by one robot (the twin's ``build`` job), and eqs.
    6.1-6.6 at the moves per cell they spent."""
    cubes: list[dict[str, Any]] = []
    for edge in ctx.profile.cube_edges:
        ctx.note(f"cost: {edge}^3 cube")
        t0 = time.perf_counter()
        reply = ctx.client.run_job(
            TWIN_BUILD, BuildRequest(name=f"cube-{edge}", cube_edge=edge), timeout_s=JOB_TIMEOUT_S
        )
        cubes.append(
            {
                "edge": edge,
                "cells": edge**3,
                "placements": reply.placements_done,
                "planned": reply.placements_planned,
                "moves": reply.total_moves,
                "sim_s": reply.sim_time_s,
                "sim_s_per_placement": reply.sim_s_per_placement,
                "failed": len(reply.failed),
                "planning_wall_s": reply.planning_wall_s,
                "wall_s": time.perf_counter() - t0,
            }
        )
    moves = sum(c["moves"] for c in cubes)
    cells = sum(c["cells"] for c in cubes)
    mu = moves / cells if cells else float("nan")
    mine = cost.ours(mu) if cells else None
    matches = [
        {
            "system": s.name,
            "rate_mm3_per_min": s.rate_mm3_per_min,
            "price_usd": s.price_usd,
            "ours": list(cost.cost_ratio(s, mine.rate_mm3_per_min, cost.UNIT_COST_V2_USD))
            if mine
            else None,
            "thesis": list(
                cost.cost_ratio(s, cost.MILABOT_V2.rate_mm3_per_min, cost.UNIT_COST_V2_USD)
            ),
        }
        for s in cost.SYSTEMS
    ]
    return {
        "cubes": cubes,
        "moves_per_cell": mu,
        "rate_mm3_per_min": mine.rate_mm3_per_min if mine else None,
        "matches": matches,
    }


# -- §3.1.6 and §7.2: stability solve times and the load map -----------------------------------


def _layout_input(structure: Structure) -> StructureInput:
    return StructureInput(document=codec.encode(structure, codec.JSON).decode(), format="lattice")


def stability_section(ctx: Context) -> dict[str, Any]:
    """The force balance's solve time on greedy layouts against size (Fig. 3.8's model), and
    the load map against one exact solve per robot load (§7.2's missing per-stance check)."""
    solves: list[dict[str, Any]] = []
    for name in ctx.profile.stability_structures:
        ctx.note(f"stability: {name}")
        voxels = ctx.voxels(name)
        layout = ctx.client.call(
            PATTERN, PatternRequest(target=voxels.grid, name=name, strategy="greedy")
        ).structure
        t0 = time.perf_counter()
        verdict = analyse_structure(ctx.client, layout, SNAP_FIT_FRESH_N)
        solves.append(
            {
                "structure": name,
                "voxels": voxels.n_cells,
                "blocks": len(verdict.blocks),
                "rows": verdict.rows,
                "cols": verdict.cols,
                "build_s": verdict.build_s,
                "solve_s": verdict.solve_s,
                "round_trip_s": time.perf_counter() - t0,
                "failing": len(verdict.failing),
            }
        )
    maps: list[dict[str, Any]] = []
    for name in ctx.profile.loadmap_structures:
        ctx.note(f"stability: load map of {name}")
        voxels = ctx.voxels(name)
        layout = ctx.client.call(
            PATTERN,
            PatternRequest(
                target=voxels.grid,
                name=name,
                strategy="ilp",
                time_limit_s=ctx.profile.ilp_time_limit_s,
            ),
        ).structure
        structure = _layout_input(layout)
        t0 = time.perf_counter()
        load_map = ctx.client.call(LOAD_MAP, LoadMapRequest(structure=structure))
        map_round_trip_s = time.perf_counter() - t0
        cells = np.asarray(load_map.cells)
        capacity = np.asarray(load_map.max_load_n, dtype=np.float64)
        picks = np.unique(np.linspace(0, len(cells) - 1, ctx.profile.loadmap_checks).astype(int))
        exact_s: list[float] = []
        lookup_s: list[float] = []
        agree = 0
        safe = 0
        for k in picks:
            cell = (int(cells[k][0]), int(cells[k][1]), int(cells[k][2]))
            t0 = time.perf_counter()
            by_map = float(capacity[k]) >= ROBOT_WEIGHT_N  # the whole load on one cell
            lookup_s.append(time.perf_counter() - t0)
            exact = ctx.client.call(
                ANALYSE,
                AnalyseRequest(
                    structure=structure, loads=[Load(cell=cell, force_n=ROBOT_WEIGHT_N)]
                ),
            )
            exact_s.append(exact.solve_s)
            agree += by_map == exact.stable
            safe += by_map
        exact_median_s = statistics.median(exact_s) if exact_s else float("nan")
        maps.append(
            {
                "structure": name,
                "voxels": voxels.n_cells,
                "top_cells": len(cells),
                "map_s": load_map.solve_s,
                "map_round_trip_s": map_round_trip_s,
                "checks": len(picks),
                "exact_median_s": exact_median_s,
                "lookup_median_s": statistics.median(lookup_s) if lookup_s else float("nan"),
                "agree": agree,
                "safe_by_map": safe,
                "speedup": len(cells) * exact_median_s / load_map.solve_s
                if load_map.solve_s > 0
                else float("nan"),
            }
        )
    return {"solves": solves, "load_maps": maps}


SECTION_RUNS: Final[dict[str, Callable[[Context], dict[str, Any]]]] = {
    "patterns": patterns_section,
    "sequences": sequences_section,
    "evolution": evolution_section,
    "builds": builds_section,
    "cost": cost_section,
    "stability": stability_section,
}
