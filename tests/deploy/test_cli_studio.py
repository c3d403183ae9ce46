"""`latticetwin studio` as a user meets it: help with an example, loopback detection, and a
one-line failure for a bad site file (the page itself: tests/integration/test_studio.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.cli import build_parser, main
from deploy.cli_studio import _is_loopback


def test_studio_has_help_with_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        build_parser().parse_args(["studio", "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out and "--port" in out and "--site-file" in out


def test_defaults_bind_loopback() -> None:
    args = build_parser().parse_args(["studio"])
    assert args.host == "127.0.0.1" and args.port is None and args.site_file is None


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/localhost:7447", True),
        ("tcp/[::1]:7447", True),
        ("tcp/10.0.0.2:7447", False),
        ("tls/127.0.0.1:7447", False),
    ],
)
def test_only_a_loopback_tcp_endpoint_gets_a_local_site(endpoint: str, loopback: bool) -> None:
    assert _is_loopback(endpoint) is loopback


def test_a_missing_site_file_is_a_one_line_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["studio", "--site-file", str(tmp_path / "none.toml")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("latticetwin: error:") and len(err.splitlines()) == 1
    assert "none.toml" in err
