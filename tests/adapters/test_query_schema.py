"""docs/query.schema.json describes what ``costmap-learning query`` really prints."""

from __future__ import annotations

import copy
import io
import json
from pathlib import Path
from typing import Any

import pytest

from costmap_learning.adapters.cli import main
from costmap_learning.model.persistence import save_model
from costmap_learning.model.records import PlacementModel

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema is in the [test] extra")

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "docs" / "query.schema.json"
ALICE = ["--human", "ALICE", "--context", "BREAKFAST"]


@pytest.fixture(scope="module")
def validator() -> Any:
    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory, bundled_model: PlacementModel) -> Path:
    return save_model(bundled_model, tmp_path_factory.mktemp("schema") / "bundled.model.json")


def query(*argv: str) -> Any:
    out = io.StringIO()
    assert main(["query", *argv, "-q"], out=out) == 0
    return json.loads(out.getvalue())


BUNDLED_QUERIES = [
    pytest.param(["location", "SPOON", *ALICE], id="location"),
    pytest.param(["location", "spoonsoup", "--storage", *ALICE], id="location-storage"),
    pytest.param(["costmap", "SPOON", *ALICE], id="costmap-all"),
    pytest.param(["costmap", "BOWL", "--storage", *ALICE], id="costmap-storage"),
    pytest.param(["costmap", "SPOON", "--placed", "BOWL:-0.65,2.22", *ALICE], id="costmap-relational"),
    pytest.param(["costmap", "SPOON", "--placed", "SPOON:-0.63,2.45", *ALICE], id="costmap-cut"),
    pytest.param(["costmap", "CUP", "--placed", "TEAPOT:0,0", "--compact", *ALICE], id="costmap-ignored"),
    pytest.param(
        ["costmap", "KNIFE", "--raster", "--resolution", "0.05", "--samples", "7", "--seed", "2", *ALICE],
        id="costmap-raster-samples",
    ),
    pytest.param(["costmap", "MILK", "--equal-weights", "--human", "BOB", "--context", "BRUNCH"], id="equal-weights"),
]


@pytest.mark.parametrize("argv", BUNDLED_QUERIES)
def test_bundled_outputs_match_the_schema(validator: Any, model_file: Path, argv: list[str]) -> None:
    data = query(*argv, "--model", str(model_file))
    validator.validate(data)


def test_real_data_outputs_match_the_schema(validator: Any, real_data: Path) -> None:
    placed = ["--placed", "BOWL:-0.75,1.06", "--placed", "SPOON:-0.68,1.21"]
    for argv in (
        ["location", "SPOON", "--storage"],
        ["costmap", "SPOON", *placed, "--raster", "--samples", "5"],
        ["costmap", "SPOON", *placed, "--placed", "BOWLL:0,0"],
        ["costmap", "CUP", "--storage"],
    ):
        validator.validate(query(*argv, "--data", str(real_data)))


def test_the_schema_lists_exactly_the_fields_printed(validator: Any, model_file: Path) -> None:
    defs = validator.schema["$defs"]
    full = query(
        "costmap",
        "KNIFE",
        "--placed",
        "PLATE:-0.65,2.3",
        "--raster",
        "--samples",
        "2",
        *ALICE,
        "--model",
        str(model_file),
    )
    assert set(defs["costmap_answer"]["properties"]) == set(full)
    assert set(defs["component"]["properties"]) == set(full["components"][0])
    assert set(defs["raster"]["properties"]) == set(full["raster"])
    assert set(defs["relation"]["properties"]) == set(full["relations"][0])
    location = query("location", "KNIFE", *ALICE, "--model", str(model_file))
    assert set(defs["location_answer"]["properties"]) == set(location)


def _drop(data: dict[str, Any], key: str) -> dict[str, Any]:
    data.pop(key)
    return data


MUTATIONS = [
    pytest.param(lambda d: _drop(d, "requested_type"), id="no-requested-type"),
    pytest.param(lambda d: {**d, "extra": 1}, id="unknown-field"),
    pytest.param(lambda d: {**d, "step": "guess"}, id="unknown-step"),
    pytest.param(lambda d: {**d, "components": []}, id="no-components"),
    pytest.param(lambda d: {**d, "components": [{**d["components"][0], "mean": [0.0]}]}, id="short-mean"),
    pytest.param(lambda d: {**d, "components": [{**d["components"][0], "weight": 0}]}, id="zero-weight"),
    pytest.param(lambda d: {**d, "group": {**d["group"], "human": ""}}, id="empty-name"),
    pytest.param(lambda d: {**d, "samples": [{"x": 0, "y": 0, "yaw": 4.0}]}, id="yaw-out-of-range"),
]


@pytest.mark.parametrize("mutate", MUTATIONS)
def test_the_schema_refuses_other_shapes(validator: Any, model_file: Path, mutate: Any) -> None:
    data = query("costmap", "SPOON", *ALICE, "--model", str(model_file))
    validator.validate(data)
    assert not validator.is_valid(mutate(copy.deepcopy(data)))
