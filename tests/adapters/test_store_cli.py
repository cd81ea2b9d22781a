"""The store commands (import, export, add) and ``--store`` on the commands that answer from data."""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import pytest

from costmap_learning.adapters.cli import build_parser, main
from costmap_learning.adapters.ros.arguments import node_argument_parser, split_arguments
from costmap_learning.demonstrations import DEFAULT_DATA
from costmap_learning.store import open_store

SRC = Path(__file__).resolve().parents[2] / "src"


class Result(NamedTuple):
    code: int
    out: str
    err: str


@pytest.fixture(autouse=True)
def _cache(monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path_factory.getbasetemp() / "store-cli-cache"))


def cli(capsys: pytest.CaptureFixture[str], *args: str | Path) -> Result:
    out = io.StringIO()
    capsys.readouterr()
    try:
        code = main([str(a) for a in args], out=out)
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return Result(code, out.getvalue() + captured.out, captured.err)


@pytest.fixture
def small_csv(tmp_path: Path) -> Path:
    """One group of the bundled data (ALICE, BREAKFAST), quick to fit."""
    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    first = lines[1].split(",")
    kept = [r for r in lines[1:] if r.split(",")[1:3] == first[1:3]]
    path = tmp_path / "small.csv"
    path.write_text("\n".join([lines[0], *kept]) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def store_path(tmp_path: Path, small_csv: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    path = tmp_path / "store.db"
    assert cli(capsys, "import", small_csv, "--store", path).code == 0
    return path


def _parsers(
    parser: argparse.ArgumentParser, name: str = "costmap-learning"
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def test_every_command_that_takes_data_takes_store() -> None:
    with_data = [
        (name, p)
        for name, p in _parsers(build_parser())
        if "--data" in p._option_string_actions or name.endswith(("fit", "inspect"))
    ]
    assert len(with_data) >= 8
    missing = [name for name, p in with_data if "--store" not in p._option_string_actions]
    assert not missing, f"no --store on {missing}"
    flags, _ = split_arguments(node_argument_parser().parse_args(["--store", "s.db"]))
    assert flags["store"] == "s.db"


def test_import_is_idempotent_and_export_round_trips(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, real_data: Path
) -> None:
    store = tmp_path / "real.db"
    first = cli(capsys, "import", real_data, "--store", store)
    assert first.code == 0, first.err
    assert f"imported {real_data}: 357 rows added, 0 already in the store" in first.out
    assert "revision 1, 357 rows" in first.out
    again = cli(capsys, "import", real_data, "--store", f"sqlite:///{store}")
    assert "0 rows added, 357 already in the store" in again.out and "revision 1, 357 rows" in again.out
    exported = tmp_path / "out.csv"
    result = cli(capsys, "export", "--store", store, "-o", exported)
    assert result.code == 0 and f"exported 357 rows of store {store} to {exported}" in result.out
    assert exported.read_bytes() == real_data.read_bytes()


def test_add_adds_rows_each_time_and_a_bad_row_adds_nothing(
    capsys: pytest.CaptureFixture[str], store_path: Path, small_csv: Path, tmp_path: Path
) -> None:
    lines = small_csv.read_text().splitlines()
    rows = tmp_path / "rows.csv"
    rows.write_text("\n".join(lines[:3]) + "\n")
    result = cli(capsys, "add", "--store", store_path, rows, "--episode", "ALICE-BREAKFAST-001")
    assert result.code == 0, result.err
    assert "added 2 rows of" in result.out and "revision 2" in result.out
    assert "revision 3" in cli(capsys, "add", "--store", store_path, rows).out
    bad = tmp_path / "bad.csv"
    fields = lines[2].split(",")
    fields[9] = "north"  # to-x
    bad.write_text("\n".join([lines[0], lines[1], ",".join(fields)]) + "\n")
    result = cli(capsys, "add", "--store", store_path, bad)
    assert result.code == 2
    assert f"costmap-learning: error: {bad}, line 3, column 'to-x': expected a finite number, got 'north'" in result.err
    result = cli(capsys, "add", "--store", store_path, rows, "--episode", "OTHER")
    assert result.code == 2 and "differs from the episode 'OTHER'" in result.err
    with open_store(store_path) as store:
        assert (store.count(), store.revision()) == (len(lines) - 1 + 4, 3)


def test_queries_fit_inspect_and_demo_answer_from_a_store(
    capsys: pytest.CaptureFixture[str], store_path: Path, small_csv: Path
) -> None:
    fitted = cli(capsys, "fit", "--store", store_path)
    assert fitted.code == 0, fitted.err
    assert f"from store {store_path}: kept" in fitted.out
    from_store = cli(capsys, "query", "costmap", "SPOON", "--store", store_path, "--compact")
    from_csv = cli(capsys, "query", "costmap", "SPOON", "--data", small_csv, "--compact")
    assert from_store.code == 0, from_store.err
    assert json.loads(from_store.out) == json.loads(from_csv.out)
    assert f"store {store_path}: kept" in from_store.err  # the load summary, from the cache entry
    location = cli(capsys, "query", "location", "SPOON", "--storage", "--store", store_path)
    assert location.code == 0 and json.loads(location.out)["location"]
    assert "== kitchen KITCHEN / human ALICE" in cli(capsys, "inspect", "--store", store_path).out
    assert "The table is complete" in cli(capsys, "demo", "--store", store_path).out


def test_the_config_names_the_store(capsys: pytest.CaptureFixture[str], store_path: Path, tmp_path: Path) -> None:
    config = tmp_path / "settings.toml"
    config.write_text(f'[store]\nurl = "{store_path.name}"\n')  # relative to the config file
    result = cli(capsys, "query", "location", "SPOON", "--config", config)
    assert result.code == 0, result.err
    assert json.loads(result.out)["group"]["human"] == "ALICE"
    assert cli(capsys, "export", "--config", config, "-o", tmp_path / "e.csv").code == 0
    # --data wins over the config's store; the bundled data has two humans, so the name is needed there.
    assert "ALICE" in cli(capsys, "query", "location", "SPOON", "--config", config, "--data", DEFAULT_DATA).err


def test_store_mistakes_are_one_line_errors(
    capsys: pytest.CaptureFixture[str], store_path: Path, small_csv: Path, tmp_path: Path
) -> None:
    cases = [
        (
            ["query", "location", "SPOON", "--store", store_path, "--data", small_csv],
            "give either --data or --store, not both",
        ),
        (["fit", small_csv, "--store", store_path], "give either a CSV or --store, not both"),
        (
            ["demo", "--store", store_path, "--data", small_csv, "--model", small_csv],
            "give one of --data, --model and --store, not all three",
        ),
        (["demo", "--store", small_csv], "file is not a database; is it a CSV?"),
        (["demo", "--store", tmp_path / "no" / "x.db"], "does not exist; create it first"),
        (["demo", "--store", "mysql://u:secret@h/db"], "unsupported kind 'mysql'"),
        (["demo", "--store", tmp_path / "empty.db"], "holds no demonstrations yet"),
        (["export", "--store", tmp_path / "nothere.db", "-o", tmp_path / "x.csv"], "no store at"),
        (["query", "location", "SPOON", "--store", tmp_path / "typo.db"], "create one with `costmap-learning import"),
        (["fit", "--store", tmp_path / "typo.db", "-o", tmp_path / "m.json"], "no store at"),
        (["export", "-o", tmp_path / "x.csv"], "no store given: pass --store URL or set [store] url"),
        (["import", tmp_path / "missing.csv", "--store", store_path], "does not exist"),
    ]
    open_store(tmp_path / "empty.db").close()  # an empty store (as a library caller may make one)
    for args, message in cases:
        result = cli(capsys, *args)
        assert result.code == 2, (args, result)
        assert message in result.err, (args, result.err)
        assert "secret" not in result.err
        assert len(result.err.strip().splitlines()) == 1, result.err
    # A read-only command never leaves a store behind where there was none.
    assert not (tmp_path / "nothere.db").exists() and not (tmp_path / "typo.db").exists()


def test_import_and_export_as_a_subprocess(tmp_path: Path, small_csv: Path) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)}
    store = tmp_path / "sub.db"
    for args in (["import", small_csv, "--store", store], ["export", "--store", store, "-o", tmp_path / "o.csv"]):
        done = subprocess.run(
            [sys.executable, "-m", "costmap_learning", *map(str, args)],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
            check=False,
        )
        assert done.returncode == 0, done.stderr
    assert (tmp_path / "o.csv").read_bytes() == small_csv.read_bytes()
