"""The command line, called directly through ``main`` and as a subprocess: output, JSON and exit codes."""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import re
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import pytest

from costmap_learning.adapters.cli import build_parser, main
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
        env = {**os.environ, "PYTHONPATH": path}  # the cache dir as monkeypatched (by the test, too)
        done = subprocess.run(
            [sys.executable, "-m", "costmap_learning", *args],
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
    assert "fitted 4 group(s) (method place_settings, minimum_sample_size 10, random_state 0)" in result.out
    assert re.search(r"BREAKFAST: .*PlateClassic28 k=3, SpoonSoup k=3$", result.out, flags=re.MULTILINE)  # 3 seats
    for human in ("ALICE", "BOB"):
        assert f"KITCHEN / {human} / rectangular_table / BREAKFAST: " in result.out
    # stderr is not a terminal here: progress is logged as lines instead of a bar
    assert re.search(r"^costmap-learning: fitted 4 of 4 group\(s\) in ", result.err, flags=re.MULTILINE), result.err
    assert "saved model" not in result.out


@pytest.mark.parametrize("run", ["direct"], indirect=True)  # the subprocess path is covered above
def test_fit_bundled_regularised_reports_its_k_search(run: Run) -> None:
    result = ok(run("fit", "--method", "regularised"))
    assert "fitted 4 group(s) (method regularised, k = 1..9 by BIC" in result.out
    for human in ("ALICE", "BOB"):
        assert f"KITCHEN / {human} / rectangular_table / BREAKFAST: " in result.out


@pytest.fixture
def two_group_csv(tmp_path: Path) -> Path:
    """ALICE's two contexts of the bundled data, bowls and spoons only: quick to fit."""
    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    kept = [r for r in lines[1:] if ",ALICE," in r and (",BowlLarge," in r or ",SpoonSoup," in r)]
    path = tmp_path / "two-groups.csv"
    path.write_text("\n".join([lines[0], *kept]) + "\n", encoding="utf-8")
    return path


def test_fit_says_what_it_fits_before_fitting(run: Run, two_group_csv: Path) -> None:
    # Issue 12: a line at once (before scikit-learn is imported), not only when the fit is done.
    lines = ok(run("fit", "--no-cache", str(two_group_csv))).err.splitlines()
    assert lines[0] == f"costmap-learning: fitting {two_group_csv} ...", lines
    assert any("fitted 2 of 2 group(s)" in line for line in lines[1:]), lines


def test_fit_quiet_has_no_progress(run: Run, two_group_csv: Path) -> None:
    loud = ok(run("fit", str(two_group_csv)))
    assert "fitted 2 of 2 group(s)" in loud.err
    assert "fitted 2 group(s)" in loud.out
    quiet = ok(run("fit", "-q", str(two_group_csv)))
    assert quiet.err == ""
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
        body = lines[start + 2 : end]
        seat_lines = [line for line in body if line.startswith("    seat ")]
        if group.seats is None:
            assert not seat_lines and not any(line.startswith("seats ") for line in body)
        else:  # place_settings: the seats after the object types, one line each
            (title,) = [i for i, line in enumerate(body) if line.startswith("seats ")]
            assert body[title] == (
                f"seats (place_settings; component #s of a setting type is seat s; anchor {group.seats.anchor}):"
            )
            assert body[title + 1 : title + 1 + len(group.seats.seats)] == seat_lines
            assert [line.split()[1] for line in seat_lines] == [str(s) for s in range(len(group.seats.seats))]
            body = body[:title]
        rows = {line.split()[0]: line.split() for line in body if line and line[0] != " "}
        assert set(rows) == set(group.items)
        for otype, item in group.items.items():
            samples, k, storage, destination, relations = rows[otype][1:]
            assert int(samples) == item.n_samples
            assert int(k) == item.destination.n_components
            assert storage == item.storage_location
            assert destination == item.destination_location
            assert int(relations) == len(group.items) - 1
        components = [line for line in body if line.startswith("    #")]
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


@pytest.mark.parametrize("run", ["direct"], indirect=True)
def test_inspect_regularised_has_no_seats(run: Run, tmp_path: Path) -> None:
    from costmap_learning.config import Config, FitConfig
    from costmap_learning.model.cache import fit_from_file

    model, _ = fit_from_file(None, Config(fit=FitConfig(method="regularised")))
    assert all(g.seats is None for g in model.groups.values())
    check_inspect(ok(run("inspect", str(save_model(model, tmp_path / "regularised.json")))).out, model)


def test_inspect_real_csv(run: Run, real_data: Path, real_model: PlacementModel) -> None:
    result = ok(run("inspect", str(real_data)))
    check_inspect(result.out, real_model)
    assert "IslandDrawerBottomLeft_nhwy" in result.out


# -- queries --------------------------------------------------------------------------------------------


def test_query_location_storage(run: Run, real_data: Path, real_placements: Placements) -> None:
    result = ok(run("query", "location", "SPOON", "--storage", "--data", str(real_data)))
    data = json.loads(result.out)
    assert data == {
        "requested_type": "SPOON",
        "object_type": "SpoonSoup",
        "group": {"kitchen": "KITCHEN", "human": "THOMAS", "table": "rectangular_table", "context": "TABLE-SETTING"},
        "storage": True,
        "location": real_placements.symbolic_location("SPOON", storage=True),
    }
    assert data["location"].startswith("SinkDrawerLeftTop")


def test_query_location_destination(run: Run, real_data: Path) -> None:
    data = json.loads(ok(run("query", "location", "spoonsoup", "--data", str(real_data))).out)
    assert data["requested_type"] == "spoonsoup"  # as given
    assert data["object_type"] == "SpoonSoup"  # as resolved
    assert (data["storage"], data["location"]) == (False, "IslandArea")


def test_query_costmap_json(run: Run, real_data: Path, real_placements: Placements) -> None:
    result = ok(run("query", "costmap", "SPOON", *PLACED, "--data", str(real_data)))
    data = json.loads(result.out)
    expected = real_placements.costmap("SPOON", placed=[("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21)])
    assert data == {"requested_type": "SPOON", **json.loads(json.dumps(expected.to_dict()))}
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
    expected = bundled_placements.costmap("CUP", human="BOB", context="BRUNCH").to_dict()
    assert data == {"requested_type": "CUP", **json.loads(json.dumps(expected))}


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
        r"--placed 'BOWL:nan,1': x must be a finite number of metres, got nan",
        id="placed-nan",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL:1,-inf"],
        r"--placed 'BOWL:1,-inf': y must be a finite number of metres, got -inf",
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
        r"unknown human 'NOBODY': the model's humans are \['ALICE', 'BOB'\]$",
        id="unknown-human",
    ),
    pytest.param(
        ["demo", "--human", "ALICE", "--context", "DINNER"],
        r"unknown context 'DINNER'.*\['BREAKFAST', 'BRUNCH'\]",
        id="demo-context",
    ),
    # Groups are decoded (and their checksums checked) on first use: the query must reach the tampered group.
    pytest.param(
        ["query", "location", "SPOON", "--human", "ALICE", "--context", "BREAKFAST", "--model", "{TAMPERED}"],
        "checksum",
        id="tampered-model",
    ),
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
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--placed", "BOWL:1e300,1"],
        r"--placed 'BOWL:1e300,1': x = 1e\+300 m is not a physical position; .* at most 10000 in absolute value",
        id="placed-huge",
    ),
    pytest.param(
        ["query", "location", "SPOON", "--human", "ALIC", "--context", "BREAKFAST"],
        r"unknown human 'ALIC': the model's humans are \['ALICE', 'BOB'\]; did you mean 'ALICE'\?",
        id="near-miss-human",
    ),
    pytest.param(
        ["query", "location", "SPOON", "--data", "{REAL}", "--human", "BOB"],
        r"unknown human 'BOB': the model's humans are \['THOMAS'\]",
        id="unknown-human-one-member",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--data", "{REAL}", "--context", "BREKFAST"],
        r"unknown context 'BREKFAST': .*\['TABLE-SETTING'\]",
        id="unknown-context-one-member",
    ),
    pytest.param(
        ["demo", "--data", "{REAL}", "--kitchen", "KITCHN"],
        r"unknown kitchen 'KITCHN': .*\['KITCHEN'\]; did you mean 'KITCHEN'\?",
        id="demo-unknown-kitchen-one-member",
    ),
    pytest.param(["fit", "--config", "{TMP}/absent.toml"], "cannot read config file", id="missing-config"),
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
    *before, last = result.err.strip().splitlines()
    assert last.startswith("costmap-learning: error: ")
    # before the one error line, at most what loading said (progress, the load summary)
    assert all(re.match(r"costmap-learning: (fitt|\S+\.csv: kept )", line) for line in before), result.err
    assert re.search(pattern, last), result.err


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


# -- conventions: help, -v/-q, usage errors, exit codes -------------------------------------------------


def all_parsers(parser: argparse.ArgumentParser | None = None) -> list[argparse.ArgumentParser]:
    """The top-level parser and every (sub)command's, plot's and ros's included."""
    parser = parser or build_parser()
    found = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                found.extend(all_parsers(sub))
    return found


COMMANDS = {p.prog: p for p in all_parsers()}


def test_every_command_is_walked() -> None:
    names = {prog.removeprefix("costmap-learning").strip() for prog in COMMANDS}
    assert {"", "fit", "inspect", "query", "query location", "query costmap", "demo", "generate", "ros"} <= names
    assert {"plot costmap", "plot orientations", "plot demo"} <= names


@pytest.mark.parametrize("prog", sorted(COMMANDS))
def test_help_says_what_every_option_does_and_its_default(prog: str) -> None:
    parser = COMMANDS[prog]
    formatter = parser._get_formatter()
    text = parser.format_help()
    assert text.startswith(f"usage: {prog}")
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
            continue
        name = "/".join(action.option_strings) or action.dest
        assert action.help and action.help is not argparse.SUPPRESS, f"{prog} {name}: no help"
        shown = formatter._expand_help(action)
        assert shown in " ".join(text.split()) or shown.split()[0] in text
        if action.option_strings and not action.required:
            assert "default" in shown, f"{prog} {name}: the help does not show the default: {shown!r}"
        if action.option_strings:
            assert "None" not in shown, f"{prog} {name}: 'None' tells a user nothing: {shown!r}"


def test_top_level_help_documents_the_exit_codes(run: Run) -> None:
    result = ok(run("--help"))
    assert "exit codes:" in result.out
    for code, meaning in (("0", "an answer"), ("2", "bad input"), ("3", "no free placement"), ("130", "Ctrl-C")):
        assert re.search(rf"^\s+{code}\s+.*{meaning}", result.out, flags=re.MULTILINE), (code, result.out)


@pytest.mark.parametrize(
    "argv",
    [
        ["-q", "query", "location", "SPOON"],
        ["query", "-q", "location", "SPOON"],
        ["query", "location", "SPOON", "-q"],
        ["query", "location", "--quiet", "SPOON"],
    ],
)
def test_quiet_before_or_after_the_subcommand(argv: list[str]) -> None:
    args = build_parser().parse_args(argv)
    assert args.quiet is True and args.verbose is False


@pytest.mark.parametrize(
    "argv",
    [
        ["-v", "fit"],
        ["fit", "-v"],
        ["--verbose", "plot", "table", "-o", "t.png"],
        ["plot", "table", "-v", "-o", "t.png"],
    ],
)
def test_verbose_before_or_after_the_subcommand(argv: list[str]) -> None:
    args = build_parser().parse_args(argv)
    assert args.verbose is True and args.quiet is False


def test_a_subcommand_flag_does_not_undo_the_top_level_one() -> None:
    assert build_parser().parse_args(["-q", "demo"]).quiet is True
    assert build_parser().parse_args(["demo"]).quiet is False


def test_verbose_and_quiet_together_is_bad_input(run: Run) -> None:
    result = run("-v", "inspect", "-q")
    assert result.code == 2
    assert result.err.strip() == "costmap-learning: error: give -v or -q, not both"


def test_quiet_after_the_subcommand_silences_progress(run: Run, two_group_csv: Path) -> None:
    loud = ok(run("fit", "--no-cache", str(two_group_csv)))
    quiet = ok(run("fit", str(two_group_csv), "-q"))
    quiet_first = ok(run("-q", "fit", str(two_group_csv)))
    assert loud.err
    assert quiet.err == quiet_first.err == ""
    assert quiet.out == quiet_first.out == loud.out


USAGE_ERRORS = [
    pytest.param(
        ["query", "costmap", "SPOON", "--placd", "BOWL:1,2"],
        "costmap-learning query costmap",
        r"unrecognized arguments: --placd BOWL:1,2; did you mean '--placed'\?",
        id="mistyped-option",
    ),
    pytest.param(
        ["demo", "--sed", "3"],
        "costmap-learning demo",
        r"unrecognized arguments: --sed 3; did you mean '--seed'\?",
        id="mistyped-demo-option",
    ),
    pytest.param(
        ["query", "location", "SPOON", "--storag"],
        "costmap-learning query location",
        r"unrecognized arguments: --storag; did you mean '--storage'\?",
        id="no-abbreviations",
    ),
    pytest.param(
        ["query", "location", "SPOON", "--strage"],
        "costmap-learning query location",
        r"did you mean '--storage'\?",
        id="mistyped-flag",
    ),
    pytest.param(
        ["plot", "table", "-o", "t.png", "--humna", "ALICE"],
        "costmap-learning plot table",
        r"did you mean '--human'\?",
        id="mistyped-plot-option",
    ),
    pytest.param(
        ["query", "--bogus", "location", "SPOON"],
        "costmap-learning query",
        r"unrecognized arguments: --bogus$",
        id="option-of-the-wrong-level",
    ),
    pytest.param(
        ["qeury", "location", "SPOON"],
        "costmap-learning",
        r"invalid choice: 'qeury'; did you mean 'query'\? \(choose from fit, inspect, query,",
        id="mistyped-command",
    ),
    pytest.param(
        ["query", "costmpa", "SPOON"],
        "costmap-learning query",
        r"invalid choice: 'costmpa'; did you mean 'costmap'\?",
        id="mistyped-query",
    ),
    pytest.param(
        ["query", "location", "SPOON", "BOWL"],
        "costmap-learning query location",
        r"unrecognized arguments: BOWL$",
        id="extra-argument",
    ),
    pytest.param(
        ["query", "costmap"],
        "costmap-learning query costmap",
        r"the following arguments are required: TYPE$",
        id="missing-type",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--samples", "-1"],
        "costmap-learning query costmap",
        r"argument --samples: expected an integer in 0\.\.1000000, got -1$",
        id="negative-samples",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--samples", "many"],
        "costmap-learning query costmap",
        r"argument --samples: expected an integer in 0\.\.1000000, got 'many'$",
        id="samples-not-a-number",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--raster", "--resolution", "0"],
        "costmap-learning query costmap",
        r"argument --resolution: expected a number in \(0, 1\], got '0'$",
        id="zero-resolution",
    ),
    pytest.param(
        ["query", "costmap", "SPOON", "--resolution", "nan"],
        "costmap-learning query costmap",
        r"argument --resolution: expected a number in \(0, 1\], got 'nan'$",
        id="nan-resolution",
    ),
    pytest.param(
        ["demo", "--seed", "-3"],
        "costmap-learning demo",
        r"argument --seed: expected an integer in 0\.\.9223372036854775807, got -3$",
        id="negative-seed",
    ),
    pytest.param(
        ["fit", "--minimum-sample-size", "1"],
        "costmap-learning fit",
        r"argument --minimum-sample-size: expected an integer >= 2, got 1$",
        id="minimum-sample-size-1",
    ),
    pytest.param(
        ["generate", "-o", "x.csv", "--groups", "0"],
        "costmap-learning generate",
        r"argument --groups: expected an integer in 1\.\.100000, got 0$",
        id="generate-zero-groups",
    ),
    pytest.param(
        ["generate", "-o", "x.csv", "--groups", "1000000000"],
        "costmap-learning generate",
        r"argument --groups: expected an integer in 1\.\.100000, got 1000000000$",
        id="generate-too-many-groups",
    ),
]


@pytest.mark.parametrize(("argv", "prog", "pattern"), USAGE_ERRORS)
def test_usage_errors_show_that_commands_usage(run: Run, argv: list[str], prog: str, pattern: str) -> None:
    result = run(*argv)
    assert result.code == 2
    assert result.out == ""
    assert "Traceback" not in result.err
    assert result.err.startswith(f"usage: {prog} "), result.err
    last = result.err.strip().splitlines()[-1]
    assert last.startswith(f"{prog}: error: "), result.err
    assert re.search(pattern, last), last
    assert "n_groups" not in result.err and "object_type" not in result.err


def test_generate_groups(run: Run, tmp_path: Path) -> None:
    output = tmp_path / "one.csv"
    result = ok(run("generate", "-o", str(output), "--groups", "1"))
    assert re.fullmatch(rf"wrote \d+ rows in 1 group to {re.escape(str(output))}\n", result.out)


def full_spoon_placed(model: PlacementModel) -> list[str]:
    """``--placed`` arguments that put one SPOON at every SpoonSoup component mean of ALICE's breakfast."""
    means = model.groups[ALICE_BREAKFAST].items["SpoonSoup"].destination.means
    return [a for x, y in means.tolist() for a in ("--placed", f"SPOON:{x!r},{y!r}")]


ALICE_BREAKFAST = ("KITCHEN", "ALICE", "rectangular_table", "BREAKFAST")


def test_no_free_placement_is_exit_code_3(run: Run, bundled_model: PlacementModel) -> None:
    placed = full_spoon_placed(bundled_model)
    result = run("query", "costmap", "SPOON", *group_args(ALICE_BREAKFAST), *placed)
    assert result.code == 3, result.err
    assert result.out == ""
    assert "Traceback" not in result.err
    last = result.err.strip().splitlines()[-1]
    # place_settings: one spoon per seat, and every seat has one
    n_seats = len(bundled_model.groups[ALICE_BREAKFAST].items["SpoonSoup"].destination.means)
    assert last == (
        f"costmap-learning: no free placement left for SpoonSoup in {'/'.join(ALICE_BREAKFAST)}: all {n_seats} "
        "seats already have a setting with SpoonSoup or no place learned for it"
    )
    assert "error" not in result.err
    # one placement fewer still answers
    ok(run("query", "costmap", "SPOON", *group_args(ALICE_BREAKFAST), *placed[:-2]))


@pytest.mark.parametrize("run", ["direct"], indirect=True)
def test_no_free_placement_regularised_names_the_group(run: Run) -> None:
    from costmap_learning.config import Config, FitConfig
    from costmap_learning.model.cache import fit_from_file

    model, _ = fit_from_file(None, Config(fit=FitConfig(method="regularised")))
    placed = full_spoon_placed(model)
    result = run("query", "costmap", "SPOON", "--method", "regularised", *group_args(ALICE_BREAKFAST), *placed)
    assert result.code == 3, result.err
    last = result.err.strip().splitlines()[-1]
    assert re.fullmatch(r"costmap-learning: no free placement left for SpoonSoup in KITCHEN/ALICE/\S+ .*", last)
    ok(run("query", "costmap", "SPOON", "--method", "regularised", *group_args(ALICE_BREAKFAST), *placed[:-2]))


def test_ctrl_c_is_exit_code_130_without_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from costmap_learning.adapters import cli

    def interrupted(args: argparse.Namespace, out: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_inspect", interrupted)
    assert main(["inspect"], out=io.StringIO()) == 130
    err = capsys.readouterr().err
    assert err.strip() == "costmap-learning: interrupted"


def test_ctrl_c_in_a_real_process(cache_dir: Path) -> None:
    """SIGINT to a running command: exit 130, one line, no traceback."""
    script = (
        "import sys, time\n"
        "from costmap_learning.adapters import cli\n"
        "def slow(args, out):\n"
        "    print('started', file=sys.stderr, flush=True)\n"
        "    time.sleep(120)\n"
        "    return 0\n"
        "cli.cmd_demo = slow\n"
        "sys.exit(cli.main(['demo']))\n"
    )
    path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path, "COSTMAP_LEARNING_CACHE": str(cache_dir)}
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert proc.stderr is not None
        assert proc.stderr.readline() == "started\n"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in err
    assert err.strip() == "costmap-learning: interrupted"


def test_python_dash_m_costmap_learning() -> None:
    from costmap_learning import __version__

    path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
    done = subprocess.run(
        [sys.executable, "-m", "costmap_learning", "--version"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": path},
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"costmap-learning {__version__}"


# -- query output ---------------------------------------------------------------------------------------


def test_compact_is_one_line_of_the_same_json(run: Run) -> None:
    args = ["query", "costmap", "SPOON", *group_args(ALICE_BREAKFAST), "--placed", "BOWL:-0.65,2.22", "--samples", "3"]
    pretty = ok(run(*args))
    compact = ok(run(*args, "--compact"))
    assert len(compact.out.splitlines()) == 1 and compact.out.endswith("\n")
    assert len(pretty.out.splitlines()) > 10
    assert json.loads(compact.out) == json.loads(pretty.out)
    location = ok(run("query", "location", "BOWL", "--compact", *group_args(ALICE_BREAKFAST)))
    assert location.out.count("\n") == 1
    assert json.loads(location.out)["requested_type"] == "BOWL"


def test_requested_type_is_echoed_as_given(run: Run) -> None:
    data = json.loads(ok(run("query", "costmap", "bowl", *group_args(ALICE_BREAKFAST))).out)
    assert (data["requested_type"], data["object_type"]) == ("bowl", "BowlLarge")


def test_unknown_placed_type_warns_once_per_type(run: Run) -> None:
    args = ["query", "costmap", "SPOON", *group_args(ALICE_BREAKFAST)]
    placed = ["--placed", "BOWLL:-0.65,2.22", "--placed", "BOWLL:-1.2,2.2", "--placed", "TEAPOT:0,0"]
    result = ok(run(*args, *placed))
    data = json.loads(result.out)
    assert [i["object_type"] for i in data["ignored"]] == ["BOWLL", "BOWLL", "TEAPOT"]
    warnings = [line for line in result.err.splitlines() if "warning" in line]
    assert warnings == [
        "costmap-learning: warning: placed object type 'BOWLL' was ignored: object type not known in this group; "
        "did you mean 'BOWL'?",
        "costmap-learning: warning: placed object type 'TEAPOT' was ignored: object type not known in this group",
    ]
    # the answer is the one without the unknown objects
    assert data["components"] == json.loads(ok(run(*args)).out)["components"]
    # the warning is shown even with -q
    assert warnings == [line for line in ok(run(*args, *placed, "-q")).err.splitlines() if "warning" in line]


# -- loading: one summary line, the cache, progress -----------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["query", "location", "SPOON", "--data", "{CSV}", "--human", "ALICE", "--context", "BREAKFAST"],
        ["query", "costmap", "SPOON", "--data", "{CSV}", "--human", "ALICE", "--context", "BREAKFAST"],
        ["inspect", "{CSV}"],
        ["demo", "--data", "{CSV}", "--human", "ALICE", "--context", "BREAKFAST"],
    ],
    ids=["location", "costmap", "inspect", "demo"],
)
def test_every_command_that_loads_a_csv_says_what_was_kept(run: Run, two_group_csv: Path, argv: list[str]) -> None:
    # one row with a missing value, so something is dropped
    lines = two_group_csv.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    broken = lines[1].split(",")
    broken[header.index("to-x")] = "NIL"
    two_group_csv.write_text("\n".join([lines[0], ",".join(broken), *lines[2:]]) + "\n", encoding="utf-8")
    args = [a.replace("{CSV}", str(two_group_csv)) for a in argv]
    for attempt in ("fitted", "cached"):
        result = ok(run(*args))
        summary = [line for line in result.err.splitlines() if "kept" in line]
        assert len(summary) == 1, (attempt, result.err)
        assert re.search(rf"kept {len(lines) - 2}\b.*dropped 1\b.*to-x", summary[0]), summary
        assert ok(run(*args, "-q")).err == ""


def test_fit_stores_the_model_in_the_cache(
    run: Run, two_group_csv: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from costmap_learning.config import Config
    from costmap_learning.model.cache import load_or_fit

    cache = tmp_path / "fresh-cache"
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(cache))
    ok(run("fit", str(two_group_csv)))
    entries = list(cache.glob("*.model.json"))
    assert len(entries) == 1
    _, info = load_or_fit(two_group_csv, Config(), cache_dir=cache)
    assert info.hit


# -- demo -------------------------------------------------------------------------------------------------


def test_demo_ends_saying_the_table_is_complete_and_why_each_type_stopped(run: Run) -> None:
    result = ok(run("demo", *group_args(ALICE_BREAKFAST), "--seed", "2"))
    lines = result.out.rstrip("\n").splitlines()
    assert re.fullmatch(r"The table is complete: \d+ objects placed\.", lines[-1])
    start = lines.index("why each object type stopped:")
    reasons = lines[start + 1 : -1]
    assert reasons
    placed_types = {m.group(1) for m in re.finditer(r"^\s*\d+\. (\S+)", result.out, flags=re.MULTILINE)}
    assert {r.split()[0] for r in reasons} == placed_types
    for line in reasons:
        assert re.fullmatch(
            r"  \S+\s+\d+ placed: (every place learned for it is taken|shared items are placed once)", line
        ), line
    assert "no free placement" not in result.out
    assert "stopped " not in result.out.replace("why each object type stopped:", "")


@pytest.mark.parametrize(
    "argv",
    [
        ["query", "location", "SPOON", "--data", "{CSV}", "--context", "BREAKFAST", "--no-cache"],
        ["query", "costmap", "BOWL", "--data", "{CSV}", "--context", "BRUNCH", "--no-cache"],
        ["demo", "--data", "{CSV}", "--no-cache"],
        ["fit", "{CSV}"],
    ],
    ids=["location", "costmap", "demo", "fit"],
)
def test_every_fit_shows_progress(run: Run, two_group_csv: Path, argv: list[str]) -> None:
    result = ok(run(*[a.replace("{CSV}", str(two_group_csv)) for a in argv]))
    # not a terminal here: a line every few seconds and one at the end, instead of a bar
    assert re.search(r"^costmap-learning: fitted 2 of 2 group\(s\) in ", result.err, flags=re.MULTILINE), result.err
    quiet = ok(run(*[a.replace("{CSV}", str(two_group_csv)) for a in argv], "-q"))
    assert "fitted" not in quiet.err
