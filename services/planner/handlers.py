"""The planner's procedures as plain functions; ``service.py`` wires them to the bus."""

from __future__ import annotations

import dataclasses

import numpy as np

from proto.catalog import BlockNameError, placement_cells
from proto.errors import BadTargetError, ServiceError, target_cells
from proto.messages import BlockPlacement, Structure
from proto.planner import (
    PatchBox,
    PatchesReply,
    PatchesRequest,
    PatchSummary,
    PatternReply,
    PatternRequest,
    PlanReply,
    PlanRequest,
    SkinReply,
    SkinRequest,
    SkinStep,
)
from proto.skins import panel_mass_kg
from services.planner.buildability import CertifyOracle, RobotSetup, StateOracle
from services.planner.executors import Executor
from services.planner.learn import TrainSettings, describe
from services.planner.patches import decompose
from services.planner.patterns import greedy_layers, staggered_ilp
from services.planner.plan import (
    PlanOutcome,
    PlanSettings,
    ProgressFn,
    plan_target,
    pretrain_target,
)
from services.planner.registry import ModelRegistry
from services.planner.search import SearchSettings
from services.planner.skins import order_with_skin, panel_loads, skin_layout
from services.planner.tasks import PatchPlan, PatchTask


class PlanningError(ServiceError):
    """A plan request the planner cannot take (an empty or malformed target)."""

    code = "bad_target"


def handle_pattern(request: PatternRequest) -> PatternReply:
    """Greedy layer-by-layer or staggered MIP cover of the target's cells."""
    cells = np.asarray(request.target.cells, dtype=np.int64).reshape(-1, 3)
    if request.strategy == "greedy":
        result = greedy_layers(cells)
    else:
        result = staggered_ilp(cells, time_limit_s=request.time_limit_s)
    return PatternReply(
        structure=Structure(name=request.name, grid=request.target, blocks=list(result.placements)),
        untileable=result.untileable.astype(np.int32),
        strategy=request.strategy,
        status=result.status,
        solve_s=result.solve_s,
        mip_gap=result.mip_gap,
        aligned_joints=result.aligned_joints,
    )


MAX_PLAN_VOXELS = 100_000
"""Largest target ``plan`` takes, voxels: ten times the largest of Table D.3 (Bhutan house)."""

PRETRAIN_STRUCTURE = "pretrain-cantilever"
"""The registry's name for the warm-start policy (§3.4.2: patch-trained targets warm-start
from the cantilever checkpoint)."""


def _percentile(values: list[int], q: float) -> float:
    return float(np.percentile(values, q)) if values else 0.0


def warm_start_checkpoint(
    registry: ModelRegistry, train: TrainSettings, executor: Executor
) -> bytes:
    """The cantilever policy from the registry, trained and registered first if missing.

    It trains until a deterministic evaluation builds the cantilever: a training episode that
    happens to build it first (``keep_sampled``) would end the pretraining before the policy
    has learnt anything to pass on."""
    entry = registry.latest(PRETRAIN_STRUCTURE)
    if entry is not None:
        return entry.checkpoint()
    train = dataclasses.replace(train, keep_sampled=False)
    req = pretrain_target()
    task = PatchTask(-1, req, req, np.ones(req.shape[:2], dtype=bool), strategy="rl", train=train)
    plan = executor.map([task])[0]
    if not isinstance(plan, PatchPlan) or plan.checkpoint is None:
        raise PlanningError(f"the warm-start cantilever could not be trained ({plan.stop})")
    registry.register(
        PRETRAIN_STRUCTURE,
        {"recipe": "pretrain", **describe(train)},
        0,
        plan.env_steps,
        plan.train_s,
        {"coverage": plan.coverage, "stop": plan.stop},
        plan.checkpoint,
    )
    return plan.checkpoint


def plan_settings(request: PlanRequest, warm_start: bytes | None) -> PlanSettings:
    train = TrainSettings(max_total_steps=request.max_env_steps)
    return PlanSettings(
        strategy=request.strategy,
        seed=request.seed,
        search=SearchSettings(request.node_budget, request.patch_time_limit_s),
        train=train,
        warm_start=warm_start,
        robots=RobotSetup() if request.robots else RobotSetup(mode="none"),
        certify=request.certify,
    )


def plan_reply(request: PlanRequest, outcome: PlanOutcome, models: list[str]) -> PlanReply:
    """The bus reply of one finished plan."""
    report = outcome.report
    patches = []
    for p in outcome.decomposition.patches:
        plan = outcome.plans.get(p.patch_id)
        rep = outcome.results.get(p.representative)
        counts = plan.legal_counts[:-1] if plan is not None else []
        funnel = plan.funnel if plan is not None else None
        mirror = ("x" if p.mirror[0] else "") + ("y" if p.mirror[1] else "")
        patches.append(
            PatchSummary(
                patch_id=p.patch_id,
                offset=p.offset,
                representative=p.representative,
                mirror=mirror,
                voxels=p.n_required,
                coverage=plan.coverage if plan is not None else 0.0,
                complete=plan.complete if plan is not None else False,
                stop=plan.stop if plan is not None else (rep.stop if rep is not None else "none"),
                blocks=len(plan.block_ids) if plan is not None else 0,
                env_steps=plan.env_steps if plan is not None and p.unique else 0,
                train_s=plan.train_s if plan is not None and p.unique else 0.0,
                nodes=plan.nodes if plan is not None and p.unique else 0,
                solve_s=plan.solve_s if plan is not None and p.unique else 0.0,
                conceivable=funnel.conceivable if funnel else 0,
                in_bounds=funnel.in_bounds if funnel else 0,
                on_target=funnel.on_target if funnel else 0,
                legal_median=_percentile(counts, 50),
                legal_p90=_percentile(counts, 90),
            )
        )
    counts = outcome.legal_counts()
    blocks = [
        BlockPlacement(block=s.block_name, yaw_quarter_turns=s.yaw, anchor=s.anchor)
        for s in outcome.steps
    ]
    complete = outcome.coverage >= 1.0
    buildable = complete and (report is None or report.buildable)
    cause: str | None = None
    if report is not None and not report.buildable:
        cause = report.cause
    elif not complete:
        cause = "incomplete"
    return PlanReply(
        structure=Structure(name=request.name, grid=request.target, blocks=blocks),
        strategy=request.strategy,
        coverage=outcome.coverage,
        unstable_voxels=outcome.unstable_voxels,
        buildable=buildable,
        first_failing_step=None if report is None else report.first_failing_step,
        cause=cause,
        failing=[] if report is None else list(report.failing_block_ids),
        voxels_required=outcome.voxels_required,
        voxels_used=outcome.voxels_used,
        blocks=len(blocks),
        stagger_fraction=outcome.stagger_fraction,
        patches=patches,
        unique_patches=len(outcome.decomposition.unique_ids),
        symmetry=[f"{pl.axis}={pl.position_cells:g}" for pl in outcome.decomposition.planes],
        env_steps=sum(p.env_steps for p in outcome.solves),
        train_s=sum(p.train_s for p in outcome.solves),
        plan_s=outcome.plan_s,
        certify_s=outcome.certify_s,
        legal_median=_percentile(counts, 50),
        legal_p90=_percentile(counts, 90),
        models=models,
    )


def _target_cells(request: PlanRequest | PatchesRequest) -> np.ndarray:
    return target_cells(request.target.cells, MAX_PLAN_VOXELS, "plan")


def _scaffold_cells(request: PlanRequest | PatchesRequest) -> np.ndarray | None:
    if request.scaffold is None:
        return None
    scaffold = np.asarray(request.scaffold, dtype=np.int64).reshape(-1, 3)
    if len(scaffold) and scaffold.min() < 0:
        raise PlanningError("scaffold cells must be non-negative grid indices", "scaffold")
    return scaffold


def handle_patches(request: PatchesRequest) -> PatchesReply:
    """The target's 16^3 windows as ``plan`` cuts them (``plan`` then cuts the repeated layers
    of a large window into bands, ``patches.repeat_bands``; the evolver grows window by
    window)."""
    dec = decompose(_target_cells(request), _scaffold_cells(request))
    return PatchesReply(
        patches=[
            PatchBox(
                patch_id=p.patch_id,
                offset=p.offset,
                extent=p.extent,
                voxels=p.n_required,
                representative=p.representative,
                mirror=("x" if p.mirror[0] else "") + ("y" if p.mirror[1] else ""),
            )
            for p in dec.patches
        ],
        unique_patches=len(dec.unique_ids),
        symmetry=[f"{pl.axis}={pl.position_cells:g}" for pl in dec.planes],
    )


def handle_skin(request: SkinRequest) -> SkinReply:
    """The skin of a planned structure, laid for its build order (services.planner.skins)."""
    blocks = list(request.structure.blocks)
    if not blocks:
        raise BadTargetError("the structure has no blocks: plan it first", field="structure")
    try:
        cells = np.concatenate(
            [placement_cells(b.block, b.yaw_quarter_turns, b.anchor) for b in blocks]
        )
    except BlockNameError as exc:
        raise BadTargetError(str(exc), field="structure.blocks") from exc
    if len({tuple(c) for c in cells.tolist()}) != len(cells):
        raise BadTargetError("two blocks share a cell", field="structure.blocks")
    if len(cells) > MAX_PLAN_VOXELS:
        raise BadTargetError(
            f"{len(cells):,} voxels, over the cap of {MAX_PLAN_VOXELS:,}", field="structure"
        )
    layout = skin_layout(cells, request.faces, request.openings, blocks=blocks)
    order = order_with_skin(blocks, layout)
    return SkinReply(
        layout=layout,
        steps=[SkinStep(kind=kind, index=i) for kind, i in order.steps],
        loads=panel_loads(layout),
        panel_mass_kg=sum(panel_mass_kg(p.module) for p in layout.panels),
    )


def handle_plan(
    request: PlanRequest,
    progress: ProgressFn,
    oracle: CertifyOracle | None,
    executor: Executor,
    registry: ModelRegistry | None,
    judge: StateOracle | None = None,
) -> PlanReply:
    """Plan a build order and register the trained policies (rl)."""
    cells = _target_cells(request)
    scaffold = _scaffold_cells(request)
    warm = None
    if request.strategy == "rl" and request.warm_start and registry is not None:
        progress("warm_start", 0.0, "cantilever policy")
        warm = warm_start_checkpoint(registry, TrainSettings(), executor)
    settings = plan_settings(request, warm)
    outcome = plan_target(cells, settings, executor, oracle, scaffold, progress, judge)
    models: list[str] = []
    if registry is not None and request.strategy == "rl":
        for pid in outcome.decomposition.unique_ids:
            plan = outcome.plans.get(pid)
            if plan is None or plan.checkpoint is None:
                continue
            models.append(
                registry.register(
                    request.name,
                    {
                        "patch": pid,
                        "warm_start": warm is not None,
                        **describe(settings.train or TrainSettings()),
                    },
                    request.seed,
                    plan.env_steps,
                    plan.train_s,
                    {"coverage": plan.coverage, "stop": plan.stop, "blocks": len(plan.block_ids)},
                    plan.checkpoint,
                )
            )
    return plan_reply(request, outcome, models)
