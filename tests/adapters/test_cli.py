"""The command line, called directly through ``main`` and as a subprocess: output, JSON and exit codes."""

from __future__ import annotations

import io
import json
import math
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import pytest

from costmap_learning.adapters.cli import main
from costmap_learning.adapters.cli_common import parse_placed_arg as parse_placed
from costmap_learning.demonstrations import DEFAULT_DATA, load_demonstrations
from costmap_learning.errors import QueryError
from costmap_learning.model.persistence import load_model, save_model
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements

SRC = Path(__file__).resolve().parents[2] / "src"
PLACED = ["--placed", "BOWL:-0.75,1.06", "--placed", "SPOON:-0.68,1.21"]


class Result(NamedTuple):
    code: int
    out: str
    err: str


Run = Callable[..., Result]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One model cache for the module, so each data file is fitted once, not once per command."""
    return tmp_path_factory.mktemp("cli-cache")


@pytest.fixture(params=["direct", "subprocess"])
def run(
    request: pytest.FixtureRequest,
    cache_dir: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> Run:
    """Run the CLI with arguments, either through ``main`` or ``python -m``; returns code, stdout, stderr."""
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(cache_dir))

    def direct(*args: str) -> Result:
        out = io.StringIO()
        capsys.readouterr()
        try:
            code = main(list(args), out=out)
        except SystemExit as exc:  # argparse's own usage errors
            code = int(exc.code or 0)
        captured = capsys.readouterr()  # argparse writes --version and usage to sys.stdout/stderr
        return Result(code, out.getvalue() + captured.out, captured.err)

    def in_subprocess(*args: str) -> Result:
        path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
        env = {**os.environ, "PYTHONPATH": path, "COSTMAP_LEARNING_CACHE": str(cache_dir)}
        done = subprocess.run(
            [sys.executable, "-m", "costmap_learning.adapters.cli", *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
            check=False,
        )
        return Result(done.returncode, done.stdout, done.stderr)

    return direct if request.param == "direct" else in_subprocess


def ok(result: Result) -> Result:
    assert result.code == 0, result.err
    assert "Traceback" not in result.err
    return result


def group_args(key: tuple[str, str, str, str]) -> list[str]:
    return ["--kitchen", key[0], "--human", key[1], "--table", key[2], "--context", key[3]]


# -- fit ------------------------------------------------------------------------------------------------


def test_fit_bundled(run: Run) -> None:
    n_rows = load_demonstrations(None)[1].rows_read
    result = ok(run("fit"))
    assert re.search(rf"read {n_rows} rows from .*default_demonstrations\.csv: kept {n_rows}, dropped 0", result.out)
    assert "rows per object type: " in result.out
    assert "fitted 4 group(s) (k = 2..9 by silhouette" in result.out
    for human in ("ALICE", "BOB"):
        assert f"KITCHEN / {human} / rectangular_table / BREAKFAST: " in result.out
    assert "fitting groups" in result.err  # the progress bar over the groups
    assert "saved model" not in result.out


@pytest.fixture
def two_group_csv(tmp_path: Path) -> Path:
    """ALICE's two contexts of the bundled data, bowls and spoons only: quick to fit."""
    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    kept = [r for r in lines[1:] if ",ALICE," in r and (",BowlLarge," in r or ",SpoonSoup," in r)]
    path = tmp_path / "two-groups.csv"
    path.write_text("\n".join([lines[0], *kept]) + "\n", encoding="utf-8")
    return path


def test_fit_quiet_has_no_progress_bar(run: Run, two_group_csv: Path) -> None:
    loud = ok(run("fit", str(two_group_csv)))
    assert "fitting groups" in loud.err
    assert "fitted 2 group(s)" in loud.out
    quiet = ok(run("fit", "-q", str(two_group_csv)))
    assert "fitting groups" not in quiet.err
    assert quiet.out == loud.out


def test_fit_real_saves_the_model(run: Run, real_data: Path, real_model: PlacementModel, tmp_path: Path) -> None:
    output = tmp_path / "models" / "real.json"
    result = ok(run("fit", str(real_data), "-o", str(output)))
    assert f"read 357 rows from {real_data}: kept 357, dropped 0" in result.out
    assert "SpoonSoup 53" in result.out and "HohesCOrange 12" in result.out
    assert "fitted 1 group(s)" in result.out
    assert "KITCHEN / THOMAS / rectangular_table / TABLE-SETTING: " in result.out
    assert re.search(r"SpoonSoup k=[2-9]\b", result.out)
    assert f"saved model to {output}" in result.out
    assert "fitting groups" not in result.err  # one group: no bar
    assert load_model(output).same_as(real_model)


@pytest.mark.parametrize("run", ["direct"], indirect=True)  # the subprocess path is covered above
def test_fit_minimum_sample_size_reports_left_out(run: Run, real_data: Path) -> None:
    result = ok(run("fit", str(real_data), "--minimum-sample-size", "20"))
    assert "left out SpoonDessert in KITCHEN/THOMAS/rectangular_table/TABLE-SETTING: 18 row(s)" in result.out
    assert "left out HohesCOrange: 12 row(s) < 20" in result.out


# -- inspect --------------------------------------------------------------------------------------------


def check_inspect(text: str, model: PlacementModel) -> None:
    lines = text.splitlines()
    sections = [i for i, line in enumerate(lines) if line.startswith("== kitchen ")]
    assert len(sections) == len(model.groups)
    for start, (key, group) in zip(sections, model.groups.items(), strict=True):
        assert lines[start] == f"== kitchen {key[0]} / human {key[1]} / table {key[2]} / context {key[3]} =="
        header = lines[start + 1].split()
        assert header[:3] == ["object", "type", "samples"]
        assert "k" in header and "relations" in header and "destination" in header
        assert "storage" in header and "location" in header
        end = next((s for s in sections if s > start), len(lines))
        rows = {line.split()[0]: line.split() for line in lines[start + 2 : end] if line and line[0] != " "}
        assert set(rows) == set(group.items)
        for otype, item in group.items.items():
            samples, k, storage, destination, relations = rows[otype][1:]
            assert int(samples) == item.n_samples
            assert int(k) == item.destination.n_components
            assert storage == item.storage_location
            assert destination == item.destination_location
            assert int(relations) == len(group.items) - 1
        components = [line for line in lines[start + 2 : end] if line.startswith("    #")]
        assert len(components) == sum(it.destination.n_components for it in group.items.values())
        assert all("weight" in c and "yaw mean" in c and "variance" in c for c in components)


def test_inspect_model_file(run: Run, bundled_model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(bundled_model, tmp_path / "bundled.json")
    result = ok(run("inspect", str(path)))
    assert result.out.startswith(f"model of {DEFAULT_DATA} (data sha256 {bundled_model.data_sha256[:12]})")
    check_inspect(result.out, bundled_model)


def test_inspect_csv(run: Run, bundled_model: PlacementModel, tmp_path: Path) -> None:
    result = ok(run("inspect", str(DEFAULT_DATA)))
    check_inspect(result.out, bundled_model)
    assert result.out.count("== kitchen ") == 4
    # a CSV and the model fitted from it print the same tables
    model_file = save_model(bundled_model, tmp_path / "bundled.json")
    assert ok(run("inspect", str(model_file))).out == result.out


def test_inspect_default_is_the_bundled_data(run: Run, bundled_model: PlacementModel) -> None:
    check_inspect(ok(run("inspect")).out, bundled_model)


def test_inspect_real_csv(run: Run, real_data: Path, real_model: PlacementModel) -> None:
    result = ok(run("inspect", str(real_data)))
    check_inspect(result.out, real_model)
    assert "IslandDrawerBottomLeft_nhwy" in result.out


# -- queries --------------------------------------------------------------------------------------------


def test_query_location_storage(run: Run, real_data: Path, real_placements: Placements) -> None:
    result = ok(run("query", "location", "SPOON", "--storage", "--data", str(real_data)))
    data = json.loads(result.out)
    assert data == {
        "object_type": "SPOON",
        "storage": True,
        "location": real_placements.symbolic_location("SPOON", storage=True),
    }
    assert data["location"].startswith("SinkDrawerLeftTop")


def test_query_location_destination(run: Run, real_data: Path) -> None:
    data = json.loads(ok(run("query", "location", "SpoonSoup", "--data", str(real_data))).out)
    assert data == {"object_type": "SpoonSoup", "storage": False, "location": "IslandArea"}


def test_query_costmap_json(run: Run, real_data: Path, real_placements: Placements) -> None:
    result = ok(run("query", "costmap", "SPOON", *PLACED, "--data", str(real_data)))
    data = json.loads(result.out)
    expected = real_placements.costmap("SPOON", placed=[("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21)])
    assert data == json.loads(json.dumps(expected.to_dict()))
    assert data["object_type"] == "SpoonSoup"
    assert data["step"] in {"all", "cut", "relational", "fallback"}
    assert data["components"]
    assert math.isclose(sum(c["weight"] for c in data["components"]), 1.0)
    for c in data["components"]:
        assert set(c) >= {"index", "mean", "covariance", "weight", "box", "orientation"}
        assert len(c["mean"]) == 2 and len(c["covariance"]) == 2
    assert "raster" not in data and "samples" not in data


def test_query_costmap_equal_weights(run: Run, real_data: Path) -> None:
    data = json.loads(ok(run("query", "costmap", "SPOON", "--equal-weights", "--data", str(real_data))).out)
    weights = [c["weight"] for c in data["components"]]
    assert len(weights) >= 2
    assert all(math.isclose(w, 1.0 / len(weights)) for w in weights)


def test_query_costmap_storage(run: Run, real_data: Path) -> None:
    data = json.loads(ok(run("query", "costmap", "SPOON", "--storage", "--data", str(real_data))).out)
    assert data["step"] == "storage"
    assert len(data["components"]) == 1


def test_query_costmap_raster(run: Run, real_data: Path, real_placements: Placements) -> None:
    result = ok(run("query", "costmap", "SPOON", *PLACED, "--raster", "--data", str(real_data)))
    raster = json.loads(result.out)["raster"]
    assert raster["resolution"] == 0.01
    assert raster["rows"] > 0 and raster["columns"] > 0
    assert len(raster["values"]) == raster["rows"] * raster["columns"]
    assert max(raster["values"]) == 1.0
    assert min(raster["values"]) >= 0.0
    answer = real_placements.costmap("SPOON", placed=[("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21)])
    assert raster == json.loads(json.dumps(answer.raster(0.01).to_dict()))


def test_query_costmap_samples_reproducible(run: Run, real_data: Path, real_placements: Placements) -> None:
    args = ["query", "costmap", "SPOON", *PLACED, "--samples", "5", "--seed", "1", "--data", str(real_data)]
    first = json.loads(ok(run(*args)).out)["samples"]
    second = json.loads(ok(run(*args)).out)["samples"]
    assert len(first) == 5
    assert first == second
    for pose in first:
        assert set(pose) == {"x", "y", "yaw"}
        assert -math.pi < pose["yaw"] <= math.pi
    answer = real_placements.costmap("SPOON", placed=[("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21)])
    assert [[p["x"], p["y"], p["yaw"]] for p in first] == answer.sample(5, 1).tolist()
    other = json.loads(ok(run(*args[:-4], "--seed", "2", "--data", str(real_data))).out)["samples"]
    assert other != first


def test_query_bundled_with_group(run: Run, bundled_placements: Placements) -> None:
    key = ("KITCHEN", "BOB", "rectangular_table", "BRUNCH")
    data = json.loads(ok(run("query", "costmap", "CUP", *group_args(key))).out)
    assert data["group"] == dict(zip(("kitchen", "human", "table", "context"), key, strict=True))
    assert data == json.loads(json.dumps(bundled_placements.costmap("CUP", human="BOB", context="BRUNCH").to_dict()))


# -- demo and generate ----------------------------------------------------------------------------------


def test_demo_bundled(run: Run, bundled_model: PlacementModel) -> None:
    result = ok(run("demo", "--seed", "3"))
    assert result.out.count("setting the table for ") == len(bundled_model.groups) == 4
    assert result.out.count("finished table:") == 4
    for key in bundled_model.groups:
        assert f"setting the table for {' / '.join(key)}" in result.out
    steps = re.findall(r"^\s*\d+\. (\S+)\s+step (\S+)", result.out, flags=re.MULTILINE)
    assert steps
    assert {step for _, step in steps} <= {"all", "cut", "relational", "fallback"}
    assert "BowlLarge" in {otype for otype, _ in steps}
    assert ok(run("demo", "--seed", "3")).out == result.out


def test_demo_one_group(run: Run) -> None:
    result = ok(run("demo", "--human", "ALICE", "--context", "BREAKFAST"))
    assert result.out.count("setting the table for ") == 1
    assert "setting the table for KITCHEN / ALICE / rectangular_table / BREAKFAST" in result.out


def test_generate(run: Run, tmp_path: Path) -> None:
    output = tmp_path / "generated.csv"
    result = ok(run("generate", "-o", str(output), "--seed", "5"))
    match = re.fullmatch(rf"wrote (\d+) rows in (\d+) groups to {re.escape(str(output))}\n", result.out)
    assert match is not None
    demos, report = load_demonstrations(output)
    assert report.rows_kept == report.rows_read == int(match.group(1))
    assert len(demos.group_keys()) == int(match.group(2))
    assert demos.episode is not None
    again = tmp_path / "again.csv"
    ok(run("generate", "-o", str(again), "--seed", "5"))
    assert again.read_bytes() == output.read_bytes()


# -- bad input: exit code 2, one message, no traceback ---------------------------------------------------


@pytest.fixture
def tampered_model(bundled_model: PlacementModel, tmp_path: Path) -> Path:
    path = save_model(bundled_model, tmp_path / "tampered.json")
    text = path.read_text(encoding="utf-8")
    match = re.search(r'"weights":\[(\d)\.(\d)', text)
    assert match is not None
    pos = match.start(2)
    path.write_text(text[:pos] + str((int(text[pos]) + 1) % 10) + text[pos + 1 :], encoding="utf-8")
    return path


BAD_INPUT = [
    pytest.param(["fit", "{TMP}/absent.csv"], r"absent\.csv does not exist", id="fit-missing-csv"),
    pytest.param(
        ["query", "location", "SPOON", "--data", "{TMP}/absent.csv"], "does not exist", id="query-missing-csv"
    ),
    pytest.param(["inspect", "{TMP}/absent.csv"], r"cannot read .*absent\.csv", id="inspect-missing"),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL-0.75,1.06"],
        r"--placed 'BOWL-0.75,1.06': expected TYPE:x,y",
        id="placed-no-colon",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL:1"],
        r"--placed 'BOWL:1': expected TYPE:x,y",
        id="placed-one-coordinate",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL:a,b"],
        r"x and y must be numbers",
        id="placed-not-numbers",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL:nan,1"],
        r"placed\[0\] \(BOWL\) x must be a finite number .* got nan",
        id="placed-nan",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL:1,-inf"],
        r"placed\[0\] \(BOWL\) y must be a finite number .* got -inf",
        id="placed-inf",
    ),
    pytest.param(
        ["query", "location", "FORK", "--data", "{REAL}"],
        r"unknown object type 'FORK' .* known are \[.*'SPOON'.*\] \(planner vocabulary\)",
        id="unknown-type",
    ),
    pytest.param(
        ["query", "costmap", "FORK", "--data", "{REAL}"],
        r"unknown object type 'FORK'",
        id="unknown-type-costmap",
    ),
    pytest.param(
        ["query", "location", "SPOON", "--human", "NOBODY"],
        r"unknown human 'NOBODY'; the model has several, choose one of \['ALICE', 'BOB'\]",
        id="unknown-human",
    ),
    pytest.param(
        ["demo", "--human", "ALICE", "--context", "DINNER"],
        r"unknown context 'DINNER'.*\['BREAKFAST', 'BRUNCH'\]",
        id="demo-context",
    ),
    pytest.param(["query", "location", "SPOON", "--model", "{TAMPERED}"], "checksum", id="tampered-model"),
    pytest.param(["inspect", "{TAMPERED}"], "checksum", id="inspect-tampered-model"),
    pytest.param(
        ["query", "location", "SPOON", "--data", "{REAL}", "--model", "{TAMPERED}"],
        "give either --data or --model, not both",
        id="data-and-model",
    ),
    pytest.param(
        ["query", "location", "SPOON", "--model", "{REAL}"],
        "is not a costmap_learning model file",
        id="csv-as-model",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--samples", "-1"],
        "number of samples must be an integer in 0..1000000, got -1",
        id="negative-samples",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--raster", "--resolution", "0"],
        "raster resolution must be a positive number",
        id="zero-resolution",
    ),
    pytest.param(["fit", "--config", "{TMP}/absent.toml"], "cannot read config file", id="missing-config"),
    pytest.param(["fit", "--minimum-sample-size", "0"], "minimum_sample_size must be >= 1", id="bad-minimum"),
    pytest.param(["generate", "-o", "{TMP}/no/such/dir/x.csv"], "cannot write demonstrations", id="generate-bad-dir"),
]


@pytest.mark.parametrize(("argv", "pattern"), BAD_INPUT)
def test_bad_input(run: Run, request: pytest.FixtureRequest, tmp_path: Path, argv: list[str], pattern: str) -> None:
    values = {"{TMP}": str(tmp_path)}
    if any("{REAL}" in a for a in argv):
        values["{REAL}"] = str(request.getfixturevalue("real_data"))
    if any("{TAMPERED}" in a for a in argv):
        values["{TAMPERED}"] = str(request.getfixturevalue("tampered_model"))
    args = list(argv)
    for placeholder, value in values.items():
        args = [a.replace(placeholder, value) for a in args]
    result = run(*args)
    assert result.code == 2
    assert "Traceback" not in result.err
    assert result.out == ""
    assert result.err.startswith("costmap-learning: error: ")
    assert len(result.err.strip().splitlines()) == 1
    assert re.search(pattern, result.err), result.err


def test_usage_error_is_exit_code_2(run: Run) -> None:
    result = run("query", "costmap")
    assert result.code == 2
    assert "usage:" in result.err and "Traceback" not in result.err


def test_version(run: Run) -> None:
    from costmap_learning import __version__

    result = run("--version")
    assert result.code == 0
    assert f"costmap-learning {__version__}" in result.out + result.err


# -- the --placed parser --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("BOWL:-0.75,1.06", ("BOWL", -0.75, 1.06)),
        ("SpoonSoup:1,2", ("SpoonSoup", 1.0, 2.0)),
        ("BREAKFAST-CEREAL:0.5e0,-1", ("BREAKFAST-CEREAL", 0.5, -1.0)),
    ],
)
def test_parse_placed(text: str, expected: tuple[str, float, float]) -> None:
    assert parse_placed(text) == expected


@pytest.mark.parametrize("text", ["BOWL", "BOWL:", ":1,2", "BOWL:1,2,3", "BOWL:1;2"])
def test_parse_placed_rejects(text: str) -> None:
    with pytest.raises(QueryError, match=r"expected TYPE:x,y, e\.g\. BOWL:-0\.75,1\.06"):
        parse_placed(text)
