"""Site files, the launcher's plan for one host, systemd units, certificates, access control."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh

from deploy.cli import main as cli_main
from deploy.scrape import scrape_config
from deploy.security import access_control, router_config_text, router_names
from deploy.site import Site, services_with_process
from deploy.sitefile import LOCAL_SITE, SITES_DIR, SiteFileError, load_site
from deploy.units import host_units
from proto.bus import DEFAULT_ROUTER_ENDPOINT, BusSecurity, CredentialsError, read_credentials
from tests.support import REPO_ROOT

VILLAGE = SITES_DIR / "village-example.toml"


def test_local_site_file_is_the_default_site() -> None:
    site = load_site(LOCAL_SITE)
    launcher = Site.from_file(site, LOCAL_SITE, site.default_host())
    default = Site()
    assert launcher.name == default.name == "local"
    assert launcher.endpoint == default.endpoint == DEFAULT_ROUTER_ENDPOINT
    assert launcher.expected == default.expected == services_with_process()
    assert launcher.run_router and launcher.router_security is None
    assert launcher.metrics_host == default.metrics_host
    assert launcher.data_dir == default.data_dir
    argv = launcher.service_argv("voxeliser")
    assert argv[argv.index("--metrics-port") + 1] == "9461"
    assert "--credentials" not in argv and "--tls-ca" not in argv


def test_village_places_services_and_passes_ray_and_robots() -> None:
    site = load_site(VILLAGE)
    assert site.services_on("edge-a") == ["voxeliser", "stability"]
    assert site.role_of("fleet") == "fleet" and site.role_of("planner") == "service"
    hub = Site.from_file(site, VILLAGE, "hub")
    edge = Site.from_file(site, VILLAGE, "edge-a")
    assert hub.run_router and not edge.run_router
    assert edge.endpoint == "tls/10.0.0.5:7447" and edge.metrics_host == "10.0.0.6"
    planner = hub.service_argv("planner")
    assert planner[planner.index("--ray-address") + 1] == "10.0.0.5:6379"
    assert planner[planner.index("--role") + 1] == "service"
    if "bridge" in hub.expected:
        bridge = hub.service_argv("bridge")
        assert bridge[bridge.index("--robots") + 1] == str(VILLAGE.resolve())
    stability = edge.service_argv("stability")
    assert stability[stability.index("--threads") + 1] == "2"
    assert router_names(site) == ["10.0.0.5", "127.0.0.1", "localhost"]
    with pytest.raises(SiteFileError, match="no host"):
        site.services_on("nowhere")
    with pytest.raises(SiteFileError, match="--host"):
        site.default_host()


@pytest.mark.parametrize(
    ("old", "new", "error"),
    [
        ('host = "edge-a"', 'host = "edge-z"', "not in \\[hosts\\]"),
        ("[router.tls]", "[router.tlsx]", "tlsx"),
        ("[services.voxeliser]", "[services.voxelizer]", "voxelizer"),
        ('name = "village"', 'name = "vil/lage"', "site"),
    ],
)
def test_inconsistent_site_files_are_one_clear_error(
    old: str, new: str, error: str, tmp_path: Path
) -> None:
    path = tmp_path / "site.toml"
    path.write_text(VILLAGE.read_text().replace(old, new, 1))
    with pytest.raises(SiteFileError, match=error):
        load_site(path)


def test_a_site_beyond_loopback_needs_tls_and_auth(tmp_path: Path) -> None:
    text = VILLAGE.read_text()
    start, end = text.index("[router.tls]"), text.index("[hosts.hub]")
    path = tmp_path / "site.toml"
    path.write_text(text[:start] + text[end:])
    with pytest.raises(SiteFileError, match=r"need \[router.tls\] and \[router.auth\]"):
        load_site(path)


def test_systemd_units_restart_every_service_on_failure(tmp_path: Path) -> None:
    site = load_site(VILLAGE)
    units = host_units(site, VILLAGE, "hub", REPO_ROOT)
    services = [n for n in units if n.endswith(".service") and "router" not in n]
    assert "latticetwin-village-router.service" in units
    assert "latticetwin-village-planner.service" in units
    for name in services:
        text = units[name]
        assert "Restart=on-failure" in text and "KillSignal=SIGTERM" in text
        assert "After=network-online.target latticetwin-village-router.service" in text
        service = name.removeprefix("latticetwin-village-").removesuffix(".service")
        assert f" -m services.{service} --site village --connect tls/10.0.0.5:7447" in text
    assert "deploy.cli router --site" in units["latticetwin-village-router.service"]
    edge = host_units(site, VILLAGE, "edge-a", REPO_ROOT)
    assert "latticetwin-village-router.service" not in edge
    analyze = shutil.which("systemd-analyze")
    if analyze is not None:
        for name, text in edge.items():
            (tmp_path / name).write_text(text)
        run = subprocess.run(
            [analyze, "verify", *(str(tmp_path / n) for n in edge if n.endswith(".service"))],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert "Restart" not in run.stderr and "ExecStart" not in run.stderr, run.stderr


def test_certs_command_writes_a_ca_router_certificate_and_passwords(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "certs"
    assert cli_main(["certs", "--site", str(VILLAGE), "--out", str(out), "--json"]) == 0
    written = json.loads(capsys.readouterr().out)
    assert written["names"] == ["10.0.0.5", "127.0.0.1", "localhost"]
    text = subprocess.run(
        ["openssl", "x509", "-in", written["certificate"], "-noout", "-ext", "subjectAltName"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "IP Address:10.0.0.5" in text and "IP Address:127.0.0.1" in text
    verify = subprocess.run(
        ["openssl", "verify", "-CAfile", written["ca_certificate"], written["certificate"]],
        capture_output=True,
        text=True,
    )
    assert verify.returncode == 0, verify.stderr
    passwords = {
        r: read_credentials(Path(written["credentials_file"]), r) for r in written["role_files"]
    }
    assert len(set(passwords.values())) == len(passwords) == 5
    assert read_credentials(Path(written["role_files"]["fleet"]), "fleet") == passwords["fleet"]
    with pytest.raises(CredentialsError, match="operator"):
        read_credentials(Path(written["role_files"]["fleet"]), "operator")
    assert (out / "router.key").stat().st_mode & 0o077 == 0
    assert cli_main(["certs", "--out", str(out)]) == 1  # never replaces a CA unasked
    assert "--force" in capsys.readouterr().err
    assert "secret" not in repr(BusSecurity(user="x", password="secret"))


def test_secrets_are_ignored_by_git() -> None:
    paths = ["certs/ca.pem", "deploy/sites/router.key", "credentials.txt", "x/credentials-op.txt"]
    run = subprocess.run(
        ["git", "check-ignore", *paths], cwd=REPO_ROOT, capture_output=True, text=True
    )
    assert run.stdout.split() == paths


def test_access_control_classes_every_job_as_operator_only() -> None:
    acl = access_control("village")
    rules = {r["id"]: r for r in acl["rules"]}
    jobs = rules["start-jobs"]["key_exprs"]
    for key in ("planner/rpc/plan", "evolver/rpc/evolve", "twin/rpc/build", "site/rpc/down"):
        assert f"lt/village/@v1/{key}" in jobs
    assert not any("voxelise" in k for k in jobs)
    assert rules["robot-commands"]["key_exprs"] == [
        "lt/village/@v1/fleet/evt/robots/**",
        "lt/village/@v1/twin/evt/robots/**",
    ]
    denied = next(p for p in acl["policies"] if p["rules"] == ["robot-commands"])
    assert sorted(denied["subjects"]) == ["operator", "service", "viewer"]
    assert acl["default_permission"] == "deny"


@pytest.mark.parametrize("site_file", sorted(SITES_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_committed_router_and_scrape_files_are_up_to_date(site_file: Path) -> None:
    site = load_site(site_file)
    router = REPO_ROOT / "deploy" / "router" / f"{site_file.stem}.json5"
    scrape = REPO_ROOT / "deploy" / "prometheus" / f"{site_file.stem}.yml"
    regenerate = f"latticetwin router-config / prometheus --site {site_file.name}"
    assert router.read_text() == router_config_text(site), f"stale: {regenerate}"
    assert scrape.read_text() == scrape_config(site), f"stale: {regenerate}"
    zenoh.Config.from_json5(router.read_text())  # the real library accepts every section
    secured = "access_control" in router.read_text()
    assert secured == site.secured


def test_the_bridge_reads_the_example_sites_robots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    robots_module = pytest.importorskip("services.bridge.robots")
    token = tmp_path / "milabot-1.token"
    token.write_text("secret-1\n")
    text = VILLAGE.read_text().replace("/etc/latticetwin/milabot-1.token", str(token))
    path = tmp_path / "site.toml"
    path.write_text(text)
    monkeypatch.setenv("LT_MILABOT_2_TOKEN", "secret-2")
    robots = robots_module.load_robots(path)
    assert len(robots) == len(load_site(path).robots) == 2
