"""The site's Grafana dashboards, written as JSON into ``deploy/grafana/dashboards/``.

    python -m deploy.dashboards          # rewrite the committed files

Every expression names only metrics the services export (``lt_*``, see ``proto/observe.py`` and
each ``services/*/service.py``); tests/deploy/test_monitoring.py checks each name against the
services' real registries. ``latticetwin-bridge.json`` reads the bridge's metrics and is
checked once the bridge service is in the tree. The site dashboard's fleet panels read the fleet
service's progress per structure copy.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Final

DASHBOARDS_DIR: Final[Path] = Path(__file__).resolve().parent / "grafana" / "dashboards"
DATASOURCE: Final[dict[str, str]] = {"type": "prometheus", "uid": "lt-prom"}
"""The data source ``deploy/grafana/provisioning/datasources/latticetwin.yaml`` provisions."""

SITE: Final[str] = 'site=~"$site"'
"""Every selector is filtered by the dashboard's site variable (a label of the scrape job)."""

_GRID_W: Final[int] = 12
_GRID_H: Final[int] = 8


def _quantiles(metric: str, by: str, legend: str) -> list[tuple[str, str]]:
    return [
        (
            f"histogram_quantile({q}, sum by (le, {by}) "
            f"(rate({metric}_bucket{{{SITE}}}[$__rate_interval])))",
            f"p{round(q * 100)} {legend}",
        )
        for q in (0.5, 0.95, 0.99)
    ]


def _panel(
    title: str,
    targets: list[tuple[str, str]],
    kind: str = "timeseries",
    unit: str = "short",
    description: str = "",
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    panel: dict[str, Any] = {
        "type": kind,
        "title": title,
        "description": description,
        "datasource": DATASOURCE,
        "fieldConfig": {"defaults": {"unit": unit}, "overrides": []},
        "options": {},
        "targets": [
            {
                "refId": chr(ord("A") + i),
                "datasource": DATASOURCE,
                "expr": expr,
                "legendFormat": leg,
            }
            for i, (expr, leg) in enumerate(targets)
        ],
    }
    panel.update(extra or {})
    return panel


def _layout(panels: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Two panels a row, ids in order."""
    for i, panel in enumerate(panels):
        panel["id"] = i + 1
        panel["gridPos"] = {
            "x": (i % 2) * _GRID_W,
            "y": (i // 2) * _GRID_H,
            "w": _GRID_W,
            "h": _GRID_H,
        }
    return panels


def _dashboard(uid: str, title: str, description: str, panels: list[dict[str, Any]]) -> Any:
    return {
        "uid": uid,
        "title": title,
        "description": description,
        "tags": ["latticetwin"],
        "timezone": "utc",
        "schemaVersion": 39,
        "version": 1,
        "editable": True,
        "refresh": "30s",
        "time": {"from": "now-6h", "to": "now"},
        "templating": {
            "list": [
                {
                    "name": "site",
                    "label": "site",
                    "type": "query",
                    "datasource": DATASOURCE,
                    "query": "label_values(lt_service_up, site)",
                    "definition": "label_values(lt_service_up, site)",
                    "refresh": 2,
                    "includeAll": True,
                    "multi": True,
                    "current": {"text": "All", "value": "$__all"},
                }
            ]
        },
        "annotations": {"list": []},
        "panels": _layout(panels),
    }


_UP_MAPPING: Final[list[dict[str, Any]]] = [
    {
        "type": "value",
        "options": {"0": {"text": "DOWN", "color": "red"}, "1": {"text": "UP", "color": "green"}},
    },
]


def site_dashboard() -> Any:
    rate = "[$__rate_interval]"
    panels = [
        _panel(
            "Services up",
            [(f"max by (service) (lt_service_up{{{SITE}}})", "{{service}}")],
            kind="stat",
            description="1 while a service serves; a scrape that fails shows no value.",
            extra={
                "fieldConfig": {
                    "defaults": {"unit": "none", "mappings": _UP_MAPPING},
                    "overrides": [],
                }
            },
        ),
        _panel(
            "Request rate",
            [
                (
                    f"sum by (service, procedure) (rate(lt_rpc_requests_total{{{SITE}}}{rate}))",
                    "{{service}} {{procedure}}",
                )
            ],
            unit="reqps",
        ),
        _panel(
            "Error rate",
            [
                (
                    f"sum by (service, procedure, code) "
                    f"(rate(lt_rpc_errors_total{{{SITE}}}{rate}))",
                    "{{service}} {{procedure}} {{code}}",
                )
            ],
            unit="reqps",
            description="Structured error replies, by error code.",
        ),
        _panel(
            "Error ratio",
            [
                (
                    "sum by (service) "
                    f'(rate(lt_rpc_requests_total{{{SITE}, outcome="error"}}{rate}))'
                    f" / sum by (service) (rate(lt_rpc_requests_total{{{SITE}}}{rate}))",
                    "{{service}}",
                )
            ],
            unit="percentunit",
        ),
        _panel(
            "Request latency (p50, p95, p99)",
            _quantiles("lt_rpc_duration_seconds", "service", "{{service}}"),
            unit="s",
        ),
        _panel(
            "Requests in flight",
            [(f"sum by (service) (lt_rpc_in_flight{{{SITE}}})", "{{service}}")],
        ),
        _panel(
            "Stability solve time (p50, p95, p99)",
            _quantiles("lt_stability_solve_seconds", "host", "{{host}}"),
            unit="s",
            description="HiGHS time per analysed state (§3.1).",
        ),
        _panel(
            "Stability: unstable states and blocks per state",
            [
                (f"sum(rate(lt_stability_unstable_states_total{{{SITE}}}{rate}))", "unstable/s"),
                (
                    f"sum(rate(lt_stability_blocks_sum{{{SITE}}}{rate})) / "
                    f"sum(rate(lt_stability_blocks_count{{{SITE}}}{rate}))",
                    "blocks per state",
                ),
            ],
        ),
        _panel(
            "Planner training progress",
            [(f"max(lt_planner_plan_fraction_done{{{SITE}}})", "plan job done")],
            unit="percentunit",
            description="The running plan job's progress (training, search, certification).",
        ),
        _panel(
            "Planner env steps and patches",
            [
                (
                    f"sum by (strategy) (rate(lt_planner_env_steps_total{{{SITE}}}{rate}))",
                    "env steps/s {{strategy}}",
                ),
                (
                    f"sum by (strategy) (increase(lt_planner_patches_total{{{SITE}}}[1h]))",
                    "patches/h {{strategy}}",
                ),
                (
                    f"histogram_quantile(0.5, sum by (le) "
                    f"(rate(lt_planner_train_seconds_bucket{{{SITE}}}[1h])))",
                    "median train s",
                ),
            ],
        ),
        _panel(
            "Plans by verdict",
            [
                (
                    "sum by (strategy, buildable) "
                    f"(increase(lt_planner_plans_total{{{SITE}}}[1h]))",
                    "{{strategy}} buildable={{buildable}}",
                )
            ],
        ),
        _panel(
            "Jobs running and queued",
            [
                (f"sum by (service) (lt_jobs_running{{{SITE}}})", "running {{service}}"),
                (f"sum by (service) (lt_jobs_queued{{{SITE}}})", "queued {{service}}"),
            ],
        ),
        _panel(
            "Jobs finished by outcome",
            [
                (
                    f"sum by (service, procedure, outcome) (increase(lt_jobs_total{{{SITE}}}[1h]))",
                    "{{service}} {{procedure}} {{outcome}}",
                )
            ],
            description="done, failed or interrupted, per hour.",
        ),
        _panel(
            "Job duration (p50, p95, p99)",
            _quantiles("lt_job_duration_seconds", "procedure", "{{procedure}}"),
            unit="s",
        ),
        _panel(
            "Job submits by answer",
            [
                (
                    f"sum by (procedure, answer) (rate(lt_job_submits_total{{{SITE}}}{rate}))",
                    "{{procedure}} {{answer}}",
                )
            ],
            unit="reqps",
            description="started, resumed, or from_store (answered from the job store).",
        ),
        _panel(
            "Fleet progress per structure",
            [
                (
                    f"max by (structure) (lt_fleet_blocks_placed{{{SITE}}}) / "
                    f"max by (structure) (lt_fleet_blocks_planned{{{SITE}}})",
                    "{{structure}}",
                )
            ],
            unit="percentunit",
            description="Blocks placed over blocks planned, per structure copy of the running "
            "or last fleet build (§5.1.3).",
        ),
        _panel(
            "Fleet: cycle planning time and conflicts",
            [
                *_quantiles("lt_fleet_cycle_plan_seconds", "host", "{{host}}"),
                (f"sum(rate(lt_fleet_conflicts_total{{{SITE}}}{rate}))", "conflicts/s"),
            ],
            description="Wall time of one cycle query to the twin; cycles deferred for another "
            "robot (defer-and-retry, §5.1.2).",
        ),
        _panel(
            "Voxeliser: triangles and time per mesh",
            [
                (f"sum(rate(lt_voxeliser_triangles_total{{{SITE}}}{rate}))", "triangles/s"),
                *_quantiles("lt_voxeliser_voxelise_seconds", "host", "{{host}}"),
            ],
        ),
    ]
    return _dashboard(
        "lt-site",
        "LatticeTwin site",
        "Services, requests, errors, latency, stability solves, planner training, fleet "
        "progress and jobs of a LatticeTwin site.",
        panels,
    )


def bridge_dashboard() -> Any:
    rate = "[$__rate_interval]"
    panels = [
        _panel(
            "Robot link status",
            [(f"max by (robot) (lt_bridge_link_up{{{SITE}}})", "{{robot}}")],
            kind="stat",
            extra={
                "fieldConfig": {
                    "defaults": {"unit": "none", "mappings": _UP_MAPPING},
                    "overrides": [],
                }
            },
        ),
        _panel(
            "Robot commands by outcome",
            [
                (
                    f"sum by (robot, outcome) (rate(lt_bridge_commands_total{{{SITE}}}{rate}))",
                    "{{robot}} {{outcome}}",
                )
            ],
            unit="reqps",
        ),
        _panel(
            "Command queue depth",
            [(f"max by (robot) (lt_bridge_queue_depth{{{SITE}}})", "{{robot}}")],
        ),
        _panel(
            "Command acknowledgement latency (p50, p95, p99)",
            _quantiles("lt_bridge_ack_latency_seconds", "host", "{{host}}"),
            unit="s",
        ),
    ]
    return _dashboard(
        "lt-robots", "LatticeTwin robots", "The bridge's robot links and commands.", panels
    )


DASHBOARDS: Final = {
    "latticetwin-site.json": site_dashboard,
    "latticetwin-bridge.json": bridge_dashboard,
}
"""File name -> the function that builds it."""


def render(build: Any) -> str:
    return json.dumps(build(), indent=2) + "\n"


def main() -> int:
    DASHBOARDS_DIR.mkdir(parents=True, exist_ok=True)
    for name, build in DASHBOARDS.items():
        (DASHBOARDS_DIR / name).write_text(render(build))
        print(DASHBOARDS_DIR / name, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
