"""Prometheus and Grafana files: every metric a dashboard names is in a service's real registry;
the generated scrape files and the dashboards' queries pass promtool where it is installed."""

from __future__ import annotations

import importlib
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from deploy.dashboards import DASHBOARDS, DASHBOARDS_DIR, DATASOURCE, render
from deploy.scrape import scrape_config
from deploy.site import services_with_process
from deploy.sitefile import SITES_DIR, SiteFileError, load_site
from proto.bus import BusConfig
from tests.support import REPO_ROOT

GRAFANA = REPO_ROOT / "deploy" / "grafana"
BRIDGE_DASHBOARD = "latticetwin-bridge.json"
_METRIC = re.compile(r"\blt_[a-zA-Z0-9_]+")
_SUFFIXES = {
    "counter": ("_total", "_created"),
    "histogram": ("_bucket", "_sum", "_count", "_created"),
    "gauge": ("",),
    "summary": ("", "_sum", "_count", "_created"),
}


def exported_names() -> dict[str, set[str]]:
    """Service -> every sample name its registry exports, built in-process as ``__main__``
    would build it (no session opened, no port bound)."""
    names: dict[str, set[str]] = {}
    for service in services_with_process():
        module = importlib.import_module(f"services.{service}.service")
        runtime = module.build("monitoring", BusConfig(), None)
        names[service] = {
            family.name + suffix
            for family in runtime.metrics.registry.collect()
            for suffix in _SUFFIXES[family.type]
        }
    return names


def dashboard_files() -> list[Path]:
    files = sorted(DASHBOARDS_DIR.glob("*.json"))
    assert {f.name for f in files} == set(DASHBOARDS)
    return files


def expressions(dashboard: dict[str, Any]) -> list[str]:
    return [t["expr"] for p in dashboard["panels"] for t in p.get("targets", [])]


def test_every_dashboard_metric_is_exported_by_a_service() -> None:
    exported = exported_names()
    everything = set().union(*exported.values())
    checked = 0
    for path in dashboard_files():
        if path.name == BRIDGE_DASHBOARD and "bridge" not in exported:
            continue  # the bridge's dashboard is checked once services/bridge/ has a process
        used = {m for e in expressions(json.loads(path.read_text())) for m in _METRIC.findall(e)}
        assert used, path
        missing = sorted(used - everything)
        assert not missing, f"{path.name} names metrics no service exports: {missing}"
        checked += 1
    assert checked >= 1
    site = json.loads((DASHBOARDS_DIR / "latticetwin-site.json").read_text())
    used = {m for e in expressions(site) for m in _METRIC.findall(e)}
    for required in ("lt_service_up", "lt_rpc_requests_total", "lt_rpc_errors_total",
                     "lt_rpc_duration_seconds_bucket", "lt_stability_solve_seconds_bucket",
                     "lt_planner_env_steps_total"):  # fmt: skip
        assert required in used


def test_the_name_check_can_fail() -> None:
    exported = set().union(*exported_names().values())
    assert "lt_rpc_requests_total" in exported
    assert "lt_rpc_requests" not in exported  # a counter is only read with its suffix
    assert "lt_no_such_metric" not in exported


def test_dashboards_are_well_formed_and_up_to_date() -> None:
    for path in dashboard_files():
        dashboard = json.loads(path.read_text())
        assert path.read_text() == render(DASHBOARDS[path.name]), (
            f"{path.name} is stale: run python -m deploy.dashboards"
        )
        ids = [p["id"] for p in dashboard["panels"]]
        assert len(ids) == len(set(ids)) and "id" not in dashboard
        assert dashboard["uid"] and dashboard["title"] and dashboard["schemaVersion"] >= 36
        for panel in dashboard["panels"]:
            assert panel["datasource"] == DATASOURCE
            assert set(panel["gridPos"]) == {"x", "y", "w", "h"}
            assert panel["targets"] and all(t["refId"] and t["expr"] for t in panel["targets"])
    provisioning = (GRAFANA / "provisioning" / "datasources" / "latticetwin.yaml").read_text()
    assert f"uid: {DATASOURCE['uid']}" in provisioning
    provider = (GRAFANA / "provisioning" / "dashboards" / "latticetwin.yaml").read_text()
    assert "type: file" in provider and "path:" in provider


def _promtool() -> str:
    exe = shutil.which("promtool")
    if exe is None:
        pytest.skip("promtool is not installed (Debian package prometheus): check skipped")
    return exe


@pytest.mark.parametrize("site_file", sorted(SITES_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_promtool_checks_the_generated_scrape_config(site_file: Path, tmp_path: Path) -> None:
    text = scrape_config(load_site(site_file))
    site = load_site(site_file)
    for name, service in site.services.items():
        assert f'"{site.hosts[service.host].address}:{service.metrics_port}"' in text, name
    exe = _promtool()
    config = tmp_path / "prometheus.yml"
    config.write_text(text)
    check = subprocess.run(
        [exe, "check", "config", str(config)], capture_output=True, text=True, timeout=60
    )
    assert check.returncode == 0, check.stdout + check.stderr
    broken = tmp_path / "broken.yml"
    broken.write_text(text.replace("static_configs:", "static_config:"))
    bad = subprocess.run(
        [exe, "check", "config", str(broken)], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode != 0


def test_scrape_config_needs_fixed_ports(tmp_path: Path) -> None:
    text = (SITES_DIR / "local.toml").read_text().replace("metrics_port = 9461", "")
    path = tmp_path / "site.toml"
    path.write_text(text)
    with pytest.raises(SiteFileError, match=r"voxeliser\.metrics_port"):
        scrape_config(load_site(path))


def test_promtool_parses_every_dashboard_query(tmp_path: Path) -> None:
    exe = _promtool()
    lines = ["groups:", "  - name: dashboards", "    rules:"]
    n = 0
    for path in dashboard_files():
        for expr in expressions(json.loads(path.read_text())):
            concrete = expr.replace("$__rate_interval", "1m").replace("$site", ".*")
            lines += [
                f"      - record: lt:dashboard_query_{n}",
                f"        expr: {json.dumps(concrete)}",
            ]
            n += 1
    rules = tmp_path / "rules.yml"
    rules.write_text("\n".join(lines) + "\n")
    check = subprocess.run(
        [exe, "check", "rules", str(rules)], capture_output=True, text=True, timeout=60
    )
    assert check.returncode == 0, check.stdout + check.stderr
    assert f"{n} rules found" in check.stdout
