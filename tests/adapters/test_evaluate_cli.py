"""``costmap-learning evaluate``: the table, --json, and clear errors for bad methods and folds."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from costmap_learning.adapters.cli import main
from costmap_learning.adapters.evaluate_cli import _bundled_truth
from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, read_data_file
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.evaluation import known_methods


@pytest.fixture(scope="module")
def small_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One generated group of 10 episodes (210 rows)."""
    path = tmp_path_factory.mktemp("evaluate") / "small.csv"
    config = GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), episodes_per_group=10, seed=5)
    generate_demonstrations(config).write_csv(path)
    return path


def _run(*argv: str) -> tuple[int, str]:
    out = io.StringIO()
    code = main(list(argv), out=out)
    return code, out.getvalue()


def test_evaluate_prints_one_table_row_per_method(small_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run("evaluate", "--data", str(small_csv), "--folds", "2")
    assert code == 0
    lines = out.splitlines()
    methods = known_methods()  # the default: every method the model code knows
    assert lines[0] == f"evaluate: {small_csv} (210 rows)"
    assert lines[1].split()[:5] == ["method", "n", "ll", "mean", "ll"]
    assert [line.split()[0] for line in lines[3 : 3 + len(methods)]] == list(methods)
    assert {"thesis", "regularised"} <= set(methods)
    assert lines[3].split()[-1] == "n/a"  # k recovery: a file that is not the bundled data has no truth
    assert any("the other objects of the left-out row's episode are placed" in line for line in lines)
    err = capsys.readouterr().err
    assert "kept 210 of 210 rows" in err and "evaluate thesis: fold 1 of 2" in err


def test_evaluate_json_and_one_method(small_csv: Path) -> None:
    code, out = _run("evaluate", "--data", str(small_csv), "--method", "thesis", "--folds", "2", "--json", "-q")
    assert code == 0
    data = json.loads(out)
    assert [m["method"] for m in data["methods"]] == ["thesis"]
    assert data["folds"] == 2 and data["n_rows"] == 210 and data["next_object_protocol"] == "episode"
    assert set(data["methods"][0]) >= {"log_likelihood", "coverage", "yaw_log_likelihood", "next_object", "k_recovery"}
    assert "SpoonSoup" in data["methods"][0]["per_type"]


def test_k_recovery_is_measured_only_on_the_bundled_data() -> None:
    bundled = read_data_file(DEFAULT_DATA)[1]
    truth = _bundled_truth(bundled, bundled)  # the same bytes as the generator's default output
    assert truth == generate_demonstrations().true_components() and len(truth) == 36
    assert _bundled_truth("0" * 64, bundled) is None


def test_bad_method_exits_2_with_a_clear_message(small_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run("evaluate", "--data", str(small_csv), "--method", "thesis", "regularized")
    assert (code, out) == (2, "")
    err = capsys.readouterr().err
    assert "unknown method 'regularized'; known methods are thesis, regularised" in err
    assert "did you mean 'regularised'?" in err and "Traceback" not in err


@pytest.mark.parametrize("folds", ["1", "0", "-3", "x"])
def test_folds_below_2_exit_2(small_csv: Path, folds: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _run("evaluate", "--data", str(small_csv), "--folds", folds)
    assert exc.value.code == 2
    assert "argument --folds: expected an integer in 2..1000" in capsys.readouterr().err


def test_more_folds_than_rows_exits_2(small_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _ = _run("evaluate", "--data", str(small_csv), "--folds", "500", "-q")
    assert code == 2
    err = capsys.readouterr().err
    assert "folds=500 is more than the rows of any object type in any group (at most 30)" in err


def test_a_missing_data_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _ = _run("evaluate", "--data", str(tmp_path / "none.csv"))
    assert code == 2
    assert "does not exist" in capsys.readouterr().err


def test_evaluate_reads_a_store(small_csv: Path, tmp_path: Path) -> None:
    from costmap_learning.store import open_store

    url = str(tmp_path / "demos.db")
    store = open_store(url)
    try:
        store.import_csv(small_csv)
    finally:
        store.close()
    code, out = _run("evaluate", "--store", url, "--method", "thesis", "--folds", "2", "--json", "-q")
    assert code == 0
    data = json.loads(out)
    assert (data["source"], data["n_rows"]) == (url, 210)
    assert data["methods"][0]["k_recovery"] is None


def test_data_and_store_together_exit_2(small_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _ = _run("evaluate", "--data", str(small_csv), "--store", str(tmp_path / "s.db"))
    assert code == 2
    assert "give either --data or --store, not both" in capsys.readouterr().err
