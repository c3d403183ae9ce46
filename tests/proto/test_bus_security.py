"""How a session is told its TLS CA and credentials: flags, environment, config sections."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from proto.bus import (
    CREDENTIALS_ENV,
    ROLE_ENV,
    TLS_CA_ENV,
    BusConfig,
    BusSecurity,
    CredentialsError,
    read_credentials,
    router_config,
    security_from_env,
)
from proto.launch import add_service_arguments, bus_from_args
from tests.support import REPO_ROOT


def _credentials(tmp_path: Path) -> Path:
    path = tmp_path / "credentials.txt"
    path.write_text("# site passwords\noperator:op-secret\n\nservice:svc-secret\n")
    return path


def test_credentials_file(tmp_path: Path) -> None:
    path = _credentials(tmp_path)
    assert read_credentials(path, "service") == "svc-secret"
    with pytest.raises(CredentialsError, match="no credentials for the role 'fleet'"):
        read_credentials(path, "fleet")
    path.write_text("operator\n")
    with pytest.raises(CredentialsError, match="role:password"):
        read_credentials(path, "operator")
    with pytest.raises(CredentialsError, match="cannot read"):
        read_credentials(tmp_path / "missing.txt", "operator")


def test_security_from_the_environment(tmp_path: Path) -> None:
    path = _credentials(tmp_path)
    assert security_from_env({}) is None
    env = {CREDENTIALS_ENV: str(path), ROLE_ENV: "operator", TLS_CA_ENV: "ca.pem"}
    assert security_from_env(env) == BusSecurity(Path("ca.pem"), "operator", "op-secret")
    with pytest.raises(CredentialsError, match="both"):
        security_from_env({ROLE_ENV: "operator"})


def test_config_sections(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(CREDENTIALS_ENV, raising=False)
    monkeypatch.delenv(ROLE_ENV, raising=False)
    monkeypatch.delenv(TLS_CA_ENV, raising=False)
    plain = json.loads(BusConfig().to_zenoh().get_json("transport"))
    assert plain["auth"]["usrpwd"]["user"] is None
    client = BusConfig(connect=("tls/127.0.0.1:7447",),
                       security=BusSecurity(Path("/ca.pem"), "viewer", "pw"))  # fmt: skip
    transport = json.loads(client.to_zenoh().get_json("transport"))
    assert transport["link"]["tls"]["root_ca_certificate"] == "/ca.pem"
    assert transport["auth"]["usrpwd"]["user"] == "viewer"
    monkeypatch.setenv(CREDENTIALS_ENV, str(_credentials(tmp_path)))
    monkeypatch.setenv(ROLE_ENV, "service")
    from_env = json.loads(BusConfig().to_zenoh().get_json("transport"))
    assert from_env["auth"]["usrpwd"]["user"] == "service"
    router = json.loads(router_config().to_zenoh().get_json("transport"))
    assert router["auth"]["usrpwd"]["user"] is None  # a router never logs in from the env


def test_service_flags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(CREDENTIALS_ENV, raising=False)
    monkeypatch.delenv(ROLE_ENV, raising=False)
    monkeypatch.delenv(TLS_CA_ENV, raising=False)
    parser = argparse.ArgumentParser()
    add_service_arguments(parser)
    path = _credentials(tmp_path)
    args = parser.parse_args(["--credentials", str(path), "--role", "service", "--tls-ca", "c"])
    assert bus_from_args(args).security == BusSecurity(Path("c"), "service", "svc-secret")
    assert bus_from_args(parser.parse_args([])).security is None
    with pytest.raises(CredentialsError, match="go together"):
        bus_from_args(parser.parse_args(["--role", "service"]))
    run = subprocess.run(
        [sys.executable, "-m", "services.stability", "--role", "service"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 1
    assert json.loads(run.stderr.strip().splitlines()[-1])["event"] == "service_failed"
