"""The served model's version (issue 12 section 2, contract C6) and the live model that swaps it atomically."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from costmap_learning import Placements, load_or_fit
from costmap_learning.errors import ModelFileError
from costmap_learning.model.persistence import load_model, save_model
from costmap_learning.model.records import PlacementModel


@pytest.fixture(scope="module")
def bundled_model(tmp_path_factory: pytest.TempPathFactory) -> PlacementModel:
    model, _ = load_or_fit(None, cache_dir=tmp_path_factory.mktemp("cache"))
    return model


# -- the version field (C6) -----------------------------------------------------------------------------------


def test_a_model_fitted_once_has_version_0(bundled_model: PlacementModel) -> None:
    assert bundled_model.version == 0


def test_the_version_survives_save_and_load(bundled_model: PlacementModel, tmp_path: Path) -> None:
    versioned = dataclasses.replace(bundled_model, version=7)
    loaded = load_model(save_model(versioned, tmp_path / "m.json", key=None), key=None)
    assert loaded.version == 7
    assert loaded.same_as(bundled_model)  # the version labels a model; it is not what was learned


def _rewrite_payload(path: Path, edit: object) -> None:
    import hashlib

    head, payload = path.read_bytes().split(b"\n")[:2]
    data = json.loads(payload)
    if edit is None:
        del data["version"]
    else:
        data["version"] = edit
    body = json.dumps(data, separators=(",", ":")).encode()
    header = json.loads(head)
    header["sha256"] = hashlib.sha256(body).hexdigest()
    path.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")


def test_a_file_written_before_versions_loads_as_version_0(bundled_model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(dataclasses.replace(bundled_model, version=3), tmp_path / "m.json", key=None)
    _rewrite_payload(path, None)
    assert load_model(path, key=None).version == 0


@pytest.mark.parametrize("bad", [-1, 1.5, "2", True])
def test_a_bad_version_is_refused(bundled_model: PlacementModel, tmp_path: Path, bad: object) -> None:
    path = save_model(bundled_model, tmp_path / "m.json", key=None)
    _rewrite_payload(path, bad)
    with pytest.raises(ModelFileError, match="version: expected a non-negative integer"):
        load_model(path, key=None)


def test_answers_carry_the_model_version(bundled_model: PlacementModel) -> None:
    answer = Placements(dataclasses.replace(bundled_model, version=5)).costmap(
        "BOWL", human="ALICE", context="BREAKFAST"
    )
    assert answer.model_version == 5
    assert answer.to_dict()["model_version"] == 5
    assert Placements(bundled_model).costmap("BOWL", human="ALICE", context="BREAKFAST").to_dict()["model_version"] == 0
