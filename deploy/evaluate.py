"""``latticetwin evaluate``: Chapter 6's benchmarks run through the site's services (issue 14).

The thesis's numbers came "from the same code path a user runs" (Chapter 8); these do too.
Every number here is a reply of a running service to a query over the bus, the same queries
the CLI and the studio send: nothing imports a service's functions. Each section returns
plain data (JSON-able dicts); ``deploy.evaluate_report`` draws the figures and writes the
report beside the thesis's values. The sections:

- ``patterns`` (§6.1, Figs. 6.1, 6.2): each target patterned greedily and by the staggered
  MIP (the planner's ``pattern``), each layout judged by the stability service's ``analyse``;
  support material by simple columns and by tree (the evolver's ``supports``) under every
  greedy layout that does not stand;
- ``sequences`` (§6.2, Figs. 6.3-6.6): the suite planned as ``plan`` jobs by the search and
  by the masked PPO policy over several seeds; the action funnel, legal placements per step,
  training cost per structure and per patch, all read off the replies;
- ``evolution`` (§6.3, Table 6.1, Fig. 6.7): Table 6.1's shapes detected, probed, grown and
  built by the evolver's ``evolve`` job;
- ``builds`` (§6.4, Fig. 6.8): planned structures built by the fleet's ``build`` job in
  Fig. 6.8's three modes (sequential, sequential with step-on, the fleet in parallel);
- ``cost`` (§6.5, Figs. 6.9, 6.10): solid cubes built by the twin's ``build`` job, the
  projection beyond 16^3, and eqs. 6.1-6.6 at the moves per cell the cubes spent;
- ``stability`` (§3.1.6, Fig. 3.8; §7.2): the force balance's solve time against size on
  greedily patterned Table D.3 structures, and the robot-load map (``load_map``) against an
  exact solve per robot load.

``--quick`` runs a small profile (minutes); the full profile runs every structure and the
policy over three seeds uncapped (hours on a laptop).

This module holds the two profiles and the run: join or start a site, run the sections
(``deploy.evaluate_runs``), write the report (``deploy.evaluate_report``).
"""

from __future__ import annotations

import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final

import zenoh

from deploy.evaluate_runs import (
    CALL_TIMEOUT_S,
    EVALUATE_SERVICES,
    SECTION_RUNS,
    SECTIONS,
    Context,
    Profile,
)
from deploy.site import Site
from proto.client import Client, connect
from proto.planner import PLAN_SUITE

SUITE: Final[tuple[str, ...]] = PLAN_SUITE
"""The eight structures of §6.2.1."""

FIG_6_1: Final[tuple[str, ...]] = (
    "simple-bench",
    "voxel-cart",
    "covered-shelter",
    "archway",
    "enclosed-bench",
)
"""The five targets of Figures 3.8 and 6.1."""

TABLE_6_1: Final[tuple[str, ...]] = ("gen-cantilever-3", "gen-deck", "gen-bridge", "gen-tower")
"""Table 6.1's four shapes, by our generalisation names."""

GENERALISATION: Final[tuple[str, ...]] = (
    "gen-cantilever-1",
    "gen-cantilever-2",
    "gen-portal-short-leg",
    "gen-odd-deck-5x7",
    "gen-odd-deck-3x6",
    "gen-ribbon-wall",
    "gen-islands",
    "gen-odd-u",
    "gen-pocket",
    "gen-control",
)
"""The other generalisation shapes of §6.3 (the thesis: thirteen of thirteen build)."""

QUICK: Final = Profile(
    name="quick",
    pattern_structures=FIG_6_1,
    ilp_time_limit_s=10.0,
    plan_structures=SUITE,
    rl_structures=("cantilever-half", "simple-bench", "archway"),
    rl_max_env_steps=4096,
    evolve_structures=TABLE_6_1,
    build_structures=(("cantilever-half", 2), ("simple-bench", 2)),
    cube_edges=(4, 8, 16),
    stability_structures=("simple-bench", "voxel-cart", "covered-shelter", "enclosed-bench"),
    loadmap_structures=("simple-bench",),
    loadmap_checks=12,
    seeds=(0, 1),
    warm_start=False,
)
"""The ``--quick`` profile: minutes on two cores; the policy capped, from scratch (the
warm-start policy alone takes minutes to train here), two seeds."""

FULL: Final = Profile(
    name="full",
    pattern_structures=FIG_6_1,
    ilp_time_limit_s=60.0,
    plan_structures=SUITE,
    rl_structures=SUITE,
    rl_max_env_steps=None,
    evolve_structures=(*TABLE_6_1, *GENERALISATION, "arche"),
    build_structures=(
        ("cantilever-half", 2),
        ("simple-bench", 2),
        ("archway", 2),
        ("c-pod", 2),
        ("voxel-cart", 4),
    ),
    cube_edges=(4, 8, 16),
    stability_structures=(
        "cantilever-half",
        "simple-bench",
        "voxel-cart",
        "single-layer",
        "c-pod",
        "covered-shelter",
        "archway",
        "tiny-house-v2",
        "tiny-house-v1",
        "enclosed-bench",
        "small-bridge",
        "arche",
        "bhutan-house",
    ),
    loadmap_structures=("simple-bench", "voxel-cart"),
    loadmap_checks=40,
    seeds=(0, 1, 2),
    check_stances=False,
)
"""The full profile: every structure, the policy uncapped over three seeds; its builds do not
check stances (``Profile.check_stances``: hours on the archway, c-pod and cart)."""


# -- the run -----------------------------------------------------------------------------------


def machine() -> dict[str, Any]:
    """The machine the numbers come from: platform, processor and CPU count."""
    import os

    return {
        "platform": platform.platform(terse=True),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count() or 0,
        "python": platform.python_version(),
    }


def git_commit(repo: Path) -> str:
    """The checkout's short commit (with "+changes" when the tree differs), else "unknown"."""
    git = shutil.which("git")
    if git is None:
        return "unknown"

    def run(*args: str) -> str:
        return subprocess.run(
            [git, *args], cwd=repo, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        head = run("rev-parse", "--short", "HEAD")
        dirty = run("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{head}+changes" if dirty else head or "unknown"


def check_sections(names: Sequence[str]) -> list[str]:
    """The named sections in report order; a ValueError names an unknown one."""
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown section {unknown[0]!r}: choose from {', '.join(SECTIONS)}")
    return [s for s in SECTIONS if s in names]


def check_out(out: Path) -> None:
    """Make the report folder, or say in one line why it cannot be written."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise OSError(f"cannot write the report folder {out}: {exc.strerror or exc}") from exc


def run_sections(
    client: Client,
    profile: Profile,
    sections: Sequence[str],
    note: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the sections against the site behind ``client``; the results, with the machine,
    the commit, the seeds and each section's wall time."""
    ctx = Context(client=client, profile=profile, note=note)
    t0 = time.perf_counter()
    results: dict[str, Any] = {
        "profile": asdict(profile),
        "machine": machine(),
        "commit": git_commit(Path(__file__).resolve().parents[1]),
        "seeds": list(profile.seeds),
        "started_unix_s": time.time(),
        "sections": {},
        "section_s": {},
    }
    for name in check_sections(sections):
        t_section = time.perf_counter()
        results["sections"][name] = SECTION_RUNS[name](ctx)
        results["section_s"][name] = time.perf_counter() - t_section
    results["wall_s"] = time.perf_counter() - t0
    return results


@contextmanager
def site_client(
    site: str,
    endpoint: str | None,
    data_dir: Path,
    log_dir: Path | None,
    note: Callable[[str], None] = print,
) -> Iterator[tuple[Client, str]]:
    """A client of the site at ``endpoint`` and a line saying which site it is. When no router
    answers there on loopback (or no endpoint is given: a free loopback port), a local site of
    the evaluation's services is started there, its job stores in ``data_dir``, and stopped on
    the way out."""
    from deploy.cli_studio import _is_loopback
    from deploy.site import free_loopback_port

    with ExitStack() as stack:
        client: Client | None = None
        where = ""
        if endpoint is not None:
            try:
                client = stack.enter_context(
                    connect(site=site, endpoint=endpoint, timeout_s=CALL_TIMEOUT_S)
                )
                where = (
                    f"the running site {site} at {endpoint} (its job stores answer a "
                    "request they have seen before from the store)"
                )
            except zenoh.ZError as exc:
                if not _is_loopback(endpoint):
                    raise OSError(f"no site router answers at {endpoint}") from exc
        if client is None:
            endpoint = endpoint or f"tcp/127.0.0.1:{free_loopback_port()}"
            note(f"starting a local site on {endpoint} ({', '.join(EVALUATE_SERVICES)})")
            local = Site(
                name=site,
                listen=(endpoint,),
                services=list(EVALUATE_SERVICES),
                log_dir=log_dir,
                data_dir=data_dir,
            )
            local.start()
            stack.callback(local.stop)
            client = stack.enter_context(
                connect(site=site, endpoint=local.endpoint, timeout_s=CALL_TIMEOUT_S)
            )
            where = (
                f"a local site started for this run on {endpoint} ({', '.join(EVALUATE_SERVICES)}"
                ", fresh job stores)"
            )
        yield client, where


def run_evaluation(
    out: Path,
    profile: Profile,
    sections: Sequence[str] = SECTIONS,
    site: str = "local",
    endpoint: str | None = None,
    note: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Join (or start) a site, run the sections, write ``out/index.html``, ``out/index.md``,
    ``out/results.json`` and the figures; returns the results."""
    from deploy.evaluate_report import write_report

    chosen = check_sections(sections)
    check_out(out)
    data_dir = out / "data"  # a started site's own job stores: fresh, so nothing is replayed
    shutil.rmtree(data_dir, ignore_errors=True)
    t0 = time.perf_counter()
    with site_client(site, endpoint, data_dir, out / "logs", note) as (client, where):
        results = run_sections(client, profile, chosen, note)
        results["site"] = where
    results["total_s"] = time.perf_counter() - t0
    write_report(out, results)
    return results


def main() -> None:
    """``python -m deploy.evaluate [--quick]``: the CLI's ``evaluate``."""
    from deploy.cli import main as cli_main

    sys.exit(cli_main(["evaluate", *sys.argv[1:]]))


if __name__ == "__main__":
    main()


__all__ = [
    "FULL",
    "QUICK",
    "SECTIONS",
    "Profile",
    "check_sections",
    "run_evaluation",
    "run_sections",
    "site_client",
]
