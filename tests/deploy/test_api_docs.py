"""docs/API.md: generated from proto/, up to date, naming every procedure with valid examples."""

from __future__ import annotations

from deploy.api_docs import _examples, render
from deploy.contract import declared_procedures
from proto import keys
from tests.support import REPO_ROOT

API_MD = REPO_ROOT / "docs" / "API.md"


def test_api_reference_is_up_to_date() -> None:
    assert API_MD.read_text() == render(), (
        "docs/API.md is stale: run python -m deploy.api_docs > docs/API.md"
    )


def test_every_procedure_and_message_is_documented() -> None:
    text = render()
    procedures = declared_procedures()
    assert {d.procedure.service for d in procedures} >= {"voxeliser", "stability", "planner"}
    for d in procedures:
        p = d.procedure
        assert f"`{keys.rpc('local', p.service, p.name)}`" in text, p
        assert f"### {p.request_type.__name__}\n" in text, p
    assert "### ErrorReply\n" in text and "### Progress\n" in text
    assert "lt/local/@v1/twin/evt/robots/{id}" in text


def test_examples_are_valid_requests() -> None:
    by_key = {(d.procedure.service, d.procedure.name): d.procedure for d in declared_procedures()}
    examples = _examples()
    assert ("voxeliser", "voxelise") in examples and ("stability", "analyse") in examples
    for key, example in examples.items():
        request_type = by_key[key].request_type
        again = request_type.model_validate_json(example.model_dump_json(exclude_defaults=True))
        assert again == example
