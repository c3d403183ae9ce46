"""``python -m services.bridge --robots FILE``: a robots file it cannot use is one log line and
exit code 1, before anything is bound or connected."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.support import REPO_ROOT, free_port


def test_a_bad_robots_file_exits_with_one_line(tmp_path: Path) -> None:
    robots = tmp_path / "site.toml"
    robots.write_text('[robots.milabot-1]\nurl = "ws://127.0.0.1:8765"\nhardware = true\n')
    argv = [sys.executable, "-m", "services.bridge", "--robots", str(robots),
            "--connect", f"tcp/127.0.0.1:{free_port()}", "--metrics-port", "-1"]  # fmt: skip
    done = subprocess.run(argv, cwd=REPO_ROOT, capture_output=True, timeout=30, check=False)
    assert done.returncode == 1
    lines = [json.loads(line) for line in done.stderr.decode().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0]["event"] == "service_failed"
    assert lines[0]["reason"].startswith("robots.milabot-1.token_file")
