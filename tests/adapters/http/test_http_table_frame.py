"""The table's frame through the HTTP app (issue 11 §2): ``[tables.NAME]`` poses, answers in the map frame.

The bundled group is moved and turned with its table; the config says where the table stood. The HTTP
answers (``/api/costmap``, ``/api/model``, ``/api/demo``) must move with the table in the map, as the CLI's
do, whether the model is fitted from a CSV or served live from a store.
"""

from __future__ import annotations

import contextlib
import csv
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from costmap_learning.adapters.http import ModelSource, create_app
from costmap_learning.config import Config, FitConfig, TableConfig
from costmap_learning.demonstrations import DEFAULT_DATA
from costmap_learning.geometry import TablePose
from costmap_learning.query.table_frame import TableFramePlacements

TABLE = "rectangular_table"
HOME = TablePose(-0.9175, 1.7925, 0.0)  # IslandArea's centre: where the bundled data's table stood
MOVE = TablePose(2.5, -1.0, 2.1)  # the whole scene moved and turned
LENGTH, WIDTH = 0.805, 2.455
ISLAND = (-1.32, -0.515, 0.565, 3.02)  # the bundled data's table top in the map: x_min, x_max, y_min, y_max
ALICE = {"human": "ALICE", "context": "BREAKFAST"}
SPOON_AFTER_BOWL: dict[str, Any] = {"object_type": "SPOON", "placed": [{"object_type": "BOWL", "x": -0.65, "y": 2.22}]}


def _rows(move: TablePose | None) -> list[dict[str, str]]:
    """ALICE's breakfast of the bundled data, every destination moved by ``move`` (storage stays in the map)."""
    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["human_name"] == "ALICE" and r["context"] == "BREAKFAST"]
    if move is not None:
        for r in rows:
            x, y = move.table2map_xy([float(r["to-x"]), float(r["to-y"])])
            r["to-x"], r["to-y"] = repr(float(x)), repr(float(y))
            r["to-orient"] = repr(float(move.table2map_yaw(float(r["to-orient"]))))
    return rows


def _config(pose: TablePose, method: str) -> Config:
    table = TableConfig(TABLE, pose.x, pose.y, LENGTH, WIDTH, yaw=pose.yaw)
    return Config(fit=FitConfig(method=method, n_jobs=1), tables=(table,))


def _moved(x: float, y: float) -> tuple[float, float]:
    mx, my = MOVE.table2map_xy([x, y])
    return float(mx), float(my)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path_factory.getbasetemp() / "http-frames-cache"))


@pytest.fixture(scope="module", params=["place_settings", "regularised"])
def method(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The group at home and moved with its table, as CSV files."""
    root = tmp_path_factory.mktemp("http-frames")
    out = {}
    for name, move in (("home", None), ("moved", MOVE)):
        rows = _rows(move)
        path = root / f"{name}.csv"
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        out[name] = path
    return out


@contextlib.contextmanager
def _client(source: ModelSource) -> Iterator[TestClient]:
    with contextlib.closing(source), TestClient(create_app(source)) as c:
        yield c


def _answers(c: TestClient, move: TablePose | None) -> dict[str, Any]:
    """The costmap, model and demo answers of one app, the placed bowl moved by ``move``."""
    body: dict[str, Any] = {**SPOON_AFTER_BOWL, **ALICE}
    if move is not None:
        bowl = body["placed"][0]
        x, y = _moved(bowl["x"], bowl["y"])
        body = {**body, "placed": [{**bowl, "x": x, "y": y}]}
    responses = {
        "costmap": c.post("/api/costmap", json=body),
        "model": c.get("/api/model", params=ALICE),
        "demo": c.get("/api/demo", params={**ALICE, "seed": 3}),
    }
    for name, response in responses.items():
        assert response.status_code == 200, (name, response.text)
    return {name: response.json() for name, response in responses.items()}


def _check_moved(home: dict[str, Any], moved: dict[str, Any]) -> None:
    def same_component(a: dict[str, Any], b: dict[str, Any], yaw_key: tuple[str, ...]) -> None:
        np.testing.assert_allclose(MOVE.table2map_xy(a["mean"]), b["mean"], atol=1e-7)
        np.testing.assert_allclose(MOVE.table2map_covariance(np.array(a["covariance"])), b["covariance"], atol=1e-9)
        yaw_a: Any = a
        yaw_b: Any = b
        for k in yaw_key:
            yaw_a, yaw_b = yaw_a[k], yaw_b[k]
        assert abs(math.remainder(float(yaw_a) + MOVE.yaw - float(yaw_b), 2 * math.pi)) < 1e-7
        assert a["weight"] == pytest.approx(b["weight"], abs=1e-9)

    a, b = home["costmap"], moved["costmap"]
    assert a["step"] == b["step"] and len(a["components"]) == len(b["components"]) > 0
    # at home the answers are in the map, on the island the bundled table stands at (not around the origin
    # of the table's frame, where the model has them)
    for component in a["components"]:
        x, y = component["mean"]
        assert ISLAND[0] <= x <= ISLAND[1] and ISLAND[2] <= y <= ISLAND[3], component["mean"]
    for ca, cb in zip(a["components"], b["components"], strict=True):
        same_component(ca, cb, ("orientation", "mean"))
        # the 3-sigma box is the turned covariance's, in the map: it holds the moved mean
        box = cb["box"]
        assert box["bottom_left"][0] < cb["mean"][0] < box["bottom_left"][0] + box["width"]
        assert box["bottom_left"][1] < cb["mean"][1] < box["bottom_left"][1] + box["height"]

    a, b = home["model"], moved["model"]
    assert set(a["items"]) == set(b["items"])
    for otype, item in a["items"].items():
        for ca, cb in zip(item["components"], b["items"][otype]["components"], strict=True):
            same_component(ca, cb, ("orientation_mean",))
    assert len(a["seats"]) == len(b["seats"])
    for sa, sb in zip(a["seats"], b["seats"], strict=True):
        np.testing.assert_allclose(MOVE.table2map_xy([sa["x"], sa["y"]]), [sb["x"], sb["y"]], atol=1e-7)
        assert abs(math.remainder(sa["facing"] + MOVE.yaw - sb["facing"], 2 * math.pi)) < 1e-7

    a, b = home["demo"], moved["demo"]
    assert len(a["steps"]) == len(b["steps"]) > 5 and a["complete"] == b["complete"]
    for sa, sb in zip(a["steps"], b["steps"], strict=True):
        assert sa["object_type"] == sb["object_type"]
        np.testing.assert_allclose(MOVE.table2map_xy([sa["x"], sa["y"]]), [sb["x"], sb["y"]], atol=1e-6)
        assert abs(math.remainder(sa["yaw"] + MOVE.yaw - sb["yaw"], 2 * math.pi)) < 1e-6


def test_csv_answers_move_with_the_configured_table(scenes: dict[str, Path], method: str) -> None:
    with _client(ModelSource.from_csv(scenes["home"], _config(HOME, method))) as c:
        home = _answers(c, None)
    source = ModelSource.from_csv(scenes["moved"], _config(MOVE.then(HOME), method))
    assert isinstance(source.placements(), TableFramePlacements)
    with _client(source) as c:
        moved = _answers(c, MOVE)
    _check_moved(home, moved)


def test_store_answers_move_with_the_configured_table(tmp_path: Path, scenes: dict[str, Path], method: str) -> None:
    from costmap_learning.store import open_store

    with _client(ModelSource.from_csv(scenes["home"], _config(HOME, method))) as c:
        home = _answers(c, None)
    with open_store(f"sqlite:///{tmp_path / 'moved.db'}") as store:
        store.import_csv(scenes["moved"])
        with _client(ModelSource.from_store(store, _config(MOVE.then(HOME), method), use_cache=False)) as c:
            moved = _answers(c, MOVE)
    _check_moved(home, moved)


def test_a_model_file_is_served_where_its_recorded_table_stood(
    tmp_path: Path, scenes: dict[str, Path], method: str
) -> None:
    import argparse

    from costmap_learning.adapters.serve_cli import source_from_args
    from costmap_learning.model.cache import fit_from_file
    from costmap_learning.model.persistence import fitted_tables, save_model

    config = _config(MOVE.then(HOME), method)
    model, _ = fit_from_file(scenes["moved"], config)
    path = save_model(model, tmp_path / "moved.json", tables=fitted_tables(model, config.tables))
    with _client(ModelSource.from_csv(scenes["moved"], config)) as c:
        expected = _answers(c, MOVE)
    # `serve --model FILE`, without a config: the file's table puts the answers in the map.
    args = argparse.Namespace(model=path, data=None, store=None, config=None, lenient_names=False, no_cache=True)
    source = source_from_args(args)
    assert isinstance(source.placements(), TableFramePlacements)
    with _client(source) as c:
        assert _answers(c, MOVE) == expected


def test_a_non_default_table_rectangle_is_part_of_the_live_state_key(
    tmp_path: Path, scenes: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from costmap_learning.config import TableRect
    from costmap_learning.store import open_store

    # The [table] rectangle holds the seats of a table learned in the map: another one is another model.
    wide = TableRect("IslandArea", -1.4, -0.4, 0.5, 3.1)
    plain = Config(fit=FitConfig(n_jobs=1))
    widened = Config(fit=FitConfig(n_jobs=1), table=wide)
    assert plain.tables_fingerprint() == "" and widened.tables_fingerprint() != ""
    turned = _config(MOVE.then(HOME), "place_settings")
    assert turned.tables_fingerprint() == turned.frames_fingerprint()  # the keys of [tables] stay as they were
    cache = tmp_path / "cache"
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(cache))
    states = []
    with open_store(f"sqlite:///{tmp_path / 'home.db'}") as store:
        store.import_csv(scenes["home"])
        for config in (plain, widened):
            with contextlib.closing(ModelSource.from_store(store, config)) as source:
                source.placements()
            states.append({p.name for p in (cache / "live").iterdir()})
    first, both = states
    assert len(first) == 1 and len(both) == 2  # the widened table did not resume the plain one's state
    (added,) = both - first
    assert "-" not in next(iter(first)) and added.endswith(widened.tables_fingerprint()[:8])
