"""Bad input gets a structured error (code, message naming the culprit, request field)."""

from __future__ import annotations

import numpy as np
import pytest

from proto.errors import ServiceError
from services.stability.certify import certify
from services.stability.equilibrium import analyse
from services.stability.errors import (
    BadFormatError,
    BadLoadError,
    BadSettingsError,
    BadStructureError,
    BlockOutsideGridError,
    OverlappingBlocksError,
    StabilityError,
    StructureTooLargeError,
    UnknownBlockTypeError,
)
from services.stability.examples import place, stack
from services.stability.formats import read_brickgpt, read_stablelego
from services.stability.loadmap import load_map
from services.stability.types import Block, PointLoad, RobotStance, StabilitySettings


def test_the_hierarchy_is_one_service_error_family() -> None:
    for cls in (
        BadStructureError,
        OverlappingBlocksError,
        BlockOutsideGridError,
        BadLoadError,
        BadSettingsError,
        UnknownBlockTypeError,
        BadFormatError,
    ):
        assert issubclass(cls, StabilityError) and issubclass(cls, ServiceError)
    codes = {OverlappingBlocksError.code, BlockOutsideGridError.code, BadLoadError.code}
    assert codes == {"overlapping_blocks", "block_outside_grid", "bad_load"}


def test_a_block_below_the_ground_layer() -> None:
    blocks = [*stack(1), Block("sunk", np.array([[4, 4, 0], [4, 4, -1]]))]
    with pytest.raises(BlockOutsideGridError) as err:
        analyse(blocks)
    assert err.value.code == "block_outside_grid"
    assert "'sunk'" in err.value.message and "(4, 4, -1)" in err.value.message
    assert err.value.field == "blocks[1].cells"


def test_overlapping_blocks() -> None:
    blocks = [place("2x4", (0, 0, 0), "a"), place("2x2", (1, 3, 0), "b")]
    with pytest.raises(OverlappingBlocksError) as err:
        certify(blocks)
    assert err.value.code == "overlapping_blocks"
    assert "'a'" in err.value.message and "'b'" in err.value.message
    assert "(1, 3, 0)" in err.value.message
    assert err.value.field == "blocks[1].cells"


@pytest.mark.parametrize("force", [float("nan"), float("inf"), -1.0])
def test_a_bad_point_load(force: float) -> None:
    with pytest.raises(BadLoadError) as err:
        analyse(stack(2), loads=[PointLoad((0, 0, 3), 1.0), PointLoad((0, 0, 3), force)])
    assert err.value.code == "bad_load"
    assert err.value.field == "loads[1].force_n"
    assert "load 1" in err.value.message


def test_a_load_on_an_empty_cell() -> None:
    with pytest.raises(BadLoadError) as err:
        analyse(stack(2), loads=[PointLoad((9, 9, 0), 1.0)])
    assert "(9, 9, 0)" in err.value.message and err.value.field == "loads[0].cell"


def test_a_foot_that_is_not_on_a_top_cell() -> None:
    feet = (np.array([[0, 0, 2], [1, 0, 2]]), np.array([[0, 1, 3], [1, 1, 3]]))
    with pytest.raises(BadLoadError) as err:
        analyse(stack(2), robots=[RobotStance(feet)])
    assert err.value.field == "robots[0].feet_cells[0]"
    assert "(0, 0, 2)" in err.value.message


def test_a_robot_with_a_nan_centre_of_mass() -> None:
    feet = (np.array([[0, 0, 3], [1, 0, 3]]), np.array([[0, 1, 3], [1, 1, 3]]))
    with pytest.raises(BadLoadError) as err:
        analyse(stack(2), robots=[RobotStance(feet, com_m=(0.0, float("nan"), 0.0))])
    assert err.value.field == "robots[0].com_m"


def test_malformed_blocks() -> None:
    with pytest.raises(BadStructureError) as err:
        analyse([Block("flat", np.array([[0, 0], [1, 0]]))])
    assert err.value.code == "bad_structure" and "'flat'" in err.value.message
    with pytest.raises(BadStructureError) as err:
        analyse([*stack(1), *stack(1)])
    assert "'c0'" in err.value.message and err.value.field == "blocks[1].block_id"
    with pytest.raises(BadStructureError):
        analyse([Block("real", np.array([[0.5, 0.0, 0.0]]))])


@pytest.mark.parametrize("field", ["t_snap_n", "c_max_n", "beta"])
def test_bad_settings(field: str) -> None:
    settings = StabilitySettings(**{field: 0.0})  # type: ignore[arg-type]
    with pytest.raises(BadSettingsError) as err:
        load_map(stack(1), settings)
    assert err.value.field == f"settings.{field}"


def test_unknown_block_types_in_the_readers() -> None:
    doc = '{"1": {"x": 0, "y": 0, "z": 0, "brick_id": 7, "ori": 0}}'
    with pytest.raises(UnknownBlockTypeError) as err:
        read_stablelego(doc)
    assert err.value.code == "unknown_block_type"
    assert "brick '1'" in err.value.message and "7" in err.value.message
    assert err.value.field == "structure.document"
    with pytest.raises(UnknownBlockTypeError) as err:
        read_brickgpt("2x4 (0,0,0)\n3x3 (0,0,1)\n")
    assert "line 2" in err.value.message and "3x3" in err.value.message


def test_unreadable_documents() -> None:
    with pytest.raises(BadFormatError):
        read_stablelego("{not json")
    with pytest.raises(BadFormatError) as err:
        read_stablelego('{"1": {"x": 0, "y": "a", "z": 0, "brick_id": 2, "ori": 0}}')
    assert "brick '1'" in err.value.message
    with pytest.raises(BadFormatError) as err:
        read_brickgpt("2x4 (0,0,0)\n2x4 0,0,1\n")
    assert "line 2" in err.value.message


def test_stances_must_match_the_steps() -> None:
    with pytest.raises(BadLoadError) as err:
        certify(stack(3), [[], []])
    assert err.value.field == "stances"


@pytest.mark.parametrize("procedure", ["analyse", "certify", "load_map", "fe"])
def test_a_structure_past_the_lp_cap_is_refused_before_any_lp(
    procedure: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from proto.stability import (
        AnalyseRequest,
        BlockCells,
        CertifyRequest,
        FeRequest,
        LoadMapRequest,
        StructureInput,
    )
    from services.stability import handlers

    monkeypatch.setattr(handlers, "MAX_LP_BLOCKS", 2)
    column = [BlockCells(block_id=f"b{k}", cells=np.array([[0, 0, k]])) for k in range(3)]
    structure = StructureInput(blocks=column)
    call = {
        "analyse": lambda: handlers.handle_analyse(AnalyseRequest(structure=structure)),
        "certify": lambda: handlers.handle_certify(CertifyRequest(structure=structure)),
        "load_map": lambda: handlers.handle_load_map(LoadMapRequest(structure=structure)),
        "fe": lambda: handlers.handle_fe(FeRequest(structure=structure)),
    }[procedure]
    with pytest.raises(StructureTooLargeError) as refused:
        call()
    assert refused.value.code == "structure_too_large" and refused.value.field == "structure"
    assert "3 blocks" in refused.value.message
    monkeypatch.setattr(handlers, "MAX_LP_BLOCKS", 3)
    call()  # at the cap: answered
