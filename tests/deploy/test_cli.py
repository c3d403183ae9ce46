"""The command line as a user meets it: help with examples, one-line failures, pictures."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.cli import build_parser, main
from deploy.pictures import render_cells, score_colours
from tests.support import free_port

COMMANDS = [
    ["up"],
    ["down"],
    ["status"],
    ["router"],
    ["certs"],
    ["systemd"],
    ["prometheus"],
    ["router-config"],
    ["voxelise"],
    ["structures"],
    ["structures", "list"],
    ["structures", "export"],
    ["analyse"],
    ["pattern"],
    ["supports"],
    ["plan"],
    ["evolve"],
    ["twin"],
    ["twin", "fk"],
    ["twin", "ik"],
    ["twin", "catalog"],
    ["twin", "path"],
    ["twin", "build"],
    ["demo"],
]


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_has_help_with_an_example(
    command: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as done:
        build_parser().parse_args([*command, "--help"])
    assert done.value.code == 0
    assert "example:" in capsys.readouterr().out


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("latticetwin: error:"), err
    assert len(err.splitlines()) == 1, err
    return err


def test_no_site_is_a_one_line_failure(capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    assert main(["voxelise", "simple-bench", "--connect", endpoint, "--timeout", "2"]) == 1
    assert "router" in _one_line_error(capsys)


def test_bad_arguments_are_one_line_failures(
    tmp_path: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["voxelise", "simple-bench", "--scale", "-2"]) == 1
    assert "scale" in _one_line_error(capsys)
    assert main(["voxelise", "no/such/file.stl"]) == 1
    assert "no such file" in _one_line_error(capsys)
    assert main(["structures", "export", "arche"]) == 1
    assert "--out" in _one_line_error(capsys)


def test_picture_shows_the_cells() -> None:
    cells = np.array([[i, j, k] for i in range(4) for j in range(2) for k in range(3)])
    image = np.asarray(render_cells(cells, "block"))
    background = image[-1, -1]
    drawn = np.any(image != background, axis=2)
    assert drawn.mean() > 0.05
    failing = np.zeros(len(cells), dtype=bool)
    failing[cells.tolist().index([3, 0, 2])] = True  # a corner: top, +x and -y faces visible
    coloured = np.asarray(
        render_cells(cells, cell_colours=score_colours(np.zeros(len(cells)), failing))
    ).astype(int)
    magenta = (coloured[..., 0] > 120) & (coloured[..., 1] < 40) & (coloured[..., 2] > 90)
    assert magenta.sum() > 100
    plain = np.asarray(render_cells(cells)).astype(int)
    assert ((plain[..., 0] > 120) & (plain[..., 1] < 40) & (plain[..., 2] > 90)).sum() == 0
    empty = np.asarray(render_cells(np.zeros((0, 3), dtype=int)))
    assert empty.shape == image.shape
