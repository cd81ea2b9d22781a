"""The table's frame through the command line (issue 11 §2): ``[tables.NAME]`` in the config, data moved with it.

The demonstrations and their table are moved and turned together; a config that says where the table stood
gives answers that move with it in the map (``query costmap``, ``demo``) and stay equal in the table's frame.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from costmap_learning.adapters.cli import main
from costmap_learning.config import Config, TableConfig, load_config
from costmap_learning.demonstrations import DEFAULT_DATA
from costmap_learning.geometry import TablePose
from costmap_learning.model.cache import cache_key

TABLE = "rectangular_table"
HOME = TablePose(-0.9175, 1.7925, 0.0)  # IslandArea's centre: where the bundled data's table stood
MOVE = TablePose(2.5, -1.0, 2.1)  # the whole scene moved and turned
LENGTH, WIDTH = 0.805, 2.455
GROUP = ["--human", "ALICE", "--context", "BREAKFAST"]


def _write_group(path: Path, move: TablePose | None) -> None:
    """One group of the bundled data, every destination moved by ``move`` (storage stays in the map)."""
    with DEFAULT_DATA.open(newline="") as f:
        reader = csv.DictReader(f)
        fields = list(reader.fieldnames or [])
        rows = [r for r in reader if r["human_name"] == "ALICE" and r["context"] == "BREAKFAST"]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fields)
        writer.writeheader()
        for r in rows:
            if move is not None:
                x, y = move.table2map_xy([float(r["to-x"]), float(r["to-y"])])
                r["to-x"], r["to-y"] = repr(float(x)), repr(float(y))
                r["to-orient"] = repr(float(move.table2map_yaw(float(r["to-orient"]))))
            writer.writerow(r)


def _write_config(path: Path, pose: TablePose | None) -> None:
    text = "[fit]\nn_jobs = 1\n"
    if pose is not None:
        text += (
            f"[tables.{TABLE}]\nx = {pose.x!r}\ny = {pose.y!r}\nyaw = {pose.yaw!r}\n"
            f"length = {LENGTH}\nwidth = {WIDTH}\n"
        )
    path.write_text(text, encoding="utf-8")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path, TablePose]]:
    """(csv, config, table pose) of the table at home and of the moved scene; one model cache for both."""
    root = tmp_path_factory.mktemp("frames")
    out: dict[str, tuple[Path, Path, TablePose]] = {}
    for name, move in (("home", None), ("moved", MOVE)):
        data, config = root / f"{name}.csv", root / f"{name}.toml"
        pose = HOME if move is None else move.then(HOME)
        _write_group(data, move)
        _write_config(config, pose)
        out[name] = (data, config, pose)
    return out


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path_factory.getbasetemp() / "frames-cache"))


def _run(*args: str) -> str:
    out = io.StringIO()
    code = main([*args, "-q"], out=out)
    assert code == 0, out.getvalue()
    return out.getvalue()


def _costmap(scene: tuple[Path, Path, TablePose], otype: str, placed: list[tuple[str, float, float]]) -> Any:
    data, config, _ = scene
    args = ["query", "costmap", otype, "--data", str(data), "--config", str(config), *GROUP, "--compact"]
    for t, x, y in placed:
        args += ["--placed", f"{t}:{x!r},{y!r}"]
    return json.loads(_run(*args))


def _moved_xy(x: float, y: float) -> tuple[float, float]:
    mx, my = MOVE.table2map_xy([x, y])
    return float(mx), float(my)


@pytest.mark.parametrize(
    ("otype", "placed"),
    [("BOWL", []), ("SPOON", [("BOWL", -0.75, 1.06)]), ("CUP", [("PLATE", -0.7, 1.2), ("SPOON", -0.68, 1.21)])],
)
def test_query_costmap_moves_with_the_table_and_stays_in_its_frame(
    scenes: dict[str, tuple[Path, Path, TablePose]], otype: str, placed: list[tuple[str, float, float]]
) -> None:
    home = _costmap(scenes["home"], otype, placed)
    moved = _costmap(scenes["moved"], otype, [(t, *_moved_xy(x, y)) for t, x, y in placed])
    assert home["step"] == moved["step"] and len(home["components"]) == len(moved["components"]) > 0
    there = scenes["moved"][2]
    for a, b in zip(home["components"], moved["components"], strict=True):
        # In the map: moved with the table.
        np.testing.assert_allclose(MOVE.table2map_xy(a["mean"]), b["mean"], atol=1e-9)
        np.testing.assert_allclose(MOVE.table2map_covariance(np.array(a["covariance"])), b["covariance"], atol=1e-9)
        yaw_a, yaw_b = a["orientation"]["mean"], b["orientation"]["mean"]
        assert abs(math.remainder(yaw_a + MOVE.yaw - yaw_b, 2 * math.pi)) < 1e-9
        assert a["weight"] == pytest.approx(b["weight"], abs=1e-9)
        # In the table's frame: the same answer.
        np.testing.assert_allclose(HOME.map2table_xy(a["mean"]), there.map2table_xy(b["mean"]), atol=1e-9)
        local_a = HOME.map2table_covariance(np.array(a["covariance"]))
        np.testing.assert_allclose(local_a, there.map2table_covariance(np.array(b["covariance"])), atol=1e-9)


def test_samples_are_in_the_map_on_the_moved_table(scenes: dict[str, tuple[Path, Path, TablePose]]) -> None:
    data, config, there = scenes["moved"]
    answer = json.loads(
        _run("query", "costmap", "PLATE", "--data", str(data), "--config", str(config), *GROUP, "--samples", "50")
    )
    xy = np.array([[s["x"], s["y"]] for s in answer["samples"]])
    local = there.map2table_xy(xy)
    # Every sample lies on the moved table's top (the footprint test keeps the plate's 14 cm radius on it).
    assert (np.abs(local[:, 0]) <= LENGTH / 2).all() and (np.abs(local[:, 1]) <= WIDTH / 2).all()
    # Drawn in the map frame, from the turned components: not the home samples moved, but as many on the top.
    assert len(xy) == 50


def test_the_demo_sets_the_moved_table(scenes: dict[str, tuple[Path, Path, TablePose]]) -> None:
    def poses(scene: tuple[Path, Path, TablePose]) -> list[tuple[str, float, float, float]]:
        text = _run("demo", "--data", str(scene[0]), "--config", str(scene[1]), *GROUP, "--seed", "3")
        found = []
        for line in text.splitlines():
            if " pose x=" in line:
                otype = line.split()[1]
                x, y, yaw = (float(part.split("=")[1]) for part in line.split("pose ")[1].split())
                found.append((otype, x, y, yaw))
        return found

    home, moved = poses(scenes["home"]), poses(scenes["moved"])
    assert len(home) == len(moved) > 5
    for (ta, xa, ya, yawa), (tb, xb, yb, yawb) in zip(home, moved, strict=True):
        assert ta == tb
        # The demo prints 3 decimals: equal to the rounding.
        np.testing.assert_allclose(MOVE.table2map_xy([xa, ya]), [xb, yb], atol=2e-3)
        assert abs(math.remainder(yawa + MOVE.yaw - yawb, 2 * math.pi)) < 2e-3


def test_location_queries_need_no_frame(scenes: dict[str, tuple[Path, Path, TablePose]]) -> None:
    data, config, _ = scenes["moved"]
    answer = json.loads(_run("query", "location", "BOWL", "--data", str(data), "--config", str(config), *GROUP))
    assert answer["location"] == "IslandArea"


def test_the_table_pose_is_part_of_the_cache_key(scenes: dict[str, tuple[Path, Path, TablePose]]) -> None:
    plain = Config()
    at_home = load_config(scenes["home"][1])
    turned = Config(tables=(TableConfig(TABLE, HOME.x, HOME.y, LENGTH, WIDTH, yaw=0.5),))
    keys = {cache_key("d" * 64, c) for c in (plain, at_home, turned)}
    assert len(keys) == 3
    # The size of the top is part of it too: its edges hold the seats (place_settings).
    wider = Config(tables=(TableConfig(TABLE, HOME.x, HOME.y, LENGTH, WIDTH + 1.0, yaw=0.5),))
    assert cache_key("d" * 64, wider) != cache_key("d" * 64, turned)


def test_fit_and_inspect_say_which_tables_are_learned_in_their_frames(
    scenes: dict[str, tuple[Path, Path, TablePose]],
) -> None:
    data, config, there = scenes["moved"]
    line = (
        f"table {TABLE}: destinations learned in its frame (origin the centre of its 0.805 x 2.455 m top), which "
        f"stands at x={there.x:+.4f} y={there.y:+.4f} yaw={there.yaw:+.4f} in the map"
    )
    assert line in _run("fit", str(data), "--config", str(config)).splitlines()
    assert line in _run("inspect", str(data), "--config", str(config)).splitlines()
    assert "learned in its frame" not in _run("inspect", str(data))


# -- a model file records its tables: queried without the config, it answers where the table stood ------------


def _query_args(otype: str, placed: list[tuple[str, float, float]]) -> list[str]:
    args = ["query", "costmap", otype, *GROUP, "--compact"]
    for t, x, y in placed:
        args += ["--placed", f"{t}:{x!r},{y!r}"]
    return args


@pytest.fixture(scope="module")
def moved_model(scenes: dict[str, tuple[Path, Path, TablePose]], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The moved scene fitted with its config (the turned table) and saved by ``fit -o``."""
    data, config, _ = scenes["moved"]
    path = tmp_path_factory.mktemp("model-file") / "moved.json"
    out = io.StringIO()
    assert main(["fit", str(data), "--config", str(config), "-o", str(path), "-q"], out=out) == 0, out.getvalue()
    return path


@pytest.mark.parametrize(
    ("otype", "placed"),
    [("BOWL", []), ("SPOON", [("BOWL", -0.75, 1.06)]), ("CUP", [("PLATE", -0.7, 1.2), ("SPOON", -0.68, 1.21)])],
)
def test_a_model_file_answers_in_the_map_without_the_config_that_named_its_table(
    scenes: dict[str, tuple[Path, Path, TablePose]],
    moved_model: Path,
    tmp_path: Path,
    otype: str,
    placed: list[tuple[str, float, float]],
) -> None:
    data, config, _ = scenes["moved"]
    placed = [(t, *_moved_xy(x, y)) for t, x, y in placed]
    expected = json.loads(_run(*_query_args(otype, placed), "--data", str(data), "--config", str(config)))
    # No config at all, and a config without [tables]: the file's recorded table gives the same answers.
    bare = tmp_path / "bare.toml"
    bare.write_text("[fit]\nn_jobs = 1\n", encoding="utf-8")
    for extra in ([], ["--config", str(bare)]):
        got = json.loads(_run(*_query_args(otype, placed), "--model", str(moved_model), *extra))
        assert got == expected


def test_the_demo_and_inspect_of_a_model_file_use_its_recorded_table(
    scenes: dict[str, tuple[Path, Path, TablePose]], moved_model: Path
) -> None:
    data, config, there = scenes["moved"]
    demo = ["demo", *GROUP, "--seed", "3"]
    assert _run(*demo, "--model", str(moved_model)) == _run(*demo, "--data", str(data), "--config", str(config))
    line = f"stands at x={there.x:+.4f} y={there.y:+.4f} yaw={there.yaw:+.4f} in the map"
    assert any(line in text for text in _run("inspect", str(moved_model)).splitlines())


def test_a_config_that_names_the_table_otherwise_wins_with_a_warning(
    scenes: dict[str, tuple[Path, Path, TablePose]], moved_model: Path, caplog: pytest.LogCaptureFixture
) -> None:
    home_data, home_config, _ = scenes["home"]
    with caplog.at_level("WARNING", logger="costmap_learning.config"):
        got = json.loads(_run(*_query_args("BOWL", []), "--model", str(moved_model), "--config", str(home_config)))
    # The answers of the moved model, put where the home config says the table stands: the home answers.
    expected = json.loads(_run(*_query_args("BOWL", []), "--data", str(home_data), "--config", str(home_config)))
    for a, b in zip(got["components"], expected["components"], strict=True):
        np.testing.assert_allclose(a["mean"], b["mean"], atol=1e-9)
    warnings = [r.getMessage() for r in caplog.records if r.name == "costmap_learning.config"]
    assert len(warnings) == 1
    assert warnings[0].startswith(f"table {TABLE}: the config's [tables.{TABLE}] (x=-0.9175 y=1.7925 yaw=0,")
    assert f"differs from the one model file {moved_model} was fitted with" in warnings[0]
    assert warnings[0].endswith("using the config's")
