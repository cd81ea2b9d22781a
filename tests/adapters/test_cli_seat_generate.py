"""``query costmap --seat N`` and the generator options of ``generate`` (issue 11 fix-ups).

The CLI is called through ``main``; its answers are compared with the Python API's and the generator's own
output for the same settings.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from costmap_learning.adapters.cli import main
from costmap_learning.demonstrations import load_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.model.persistence import save_model
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements

GROUP = ["--human", "ALICE", "--context", "BREAKFAST"]


def _run(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    out = io.StringIO()
    capsys.readouterr()
    try:
        code = main(list(args), out=out)
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, out.getvalue() + captured.out, captured.err


@pytest.fixture(scope="module")
def model_file(bundled_model: PlacementModel, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("seat") / "bundled.model.json"
    save_model(bundled_model, path, key=None)
    return path


# -- query costmap --seat --------------------------------------------------------------------------------


@pytest.mark.parametrize("seat", [0, 1, 2])
def test_query_costmap_seat_is_the_apis_answer_for_that_seat(
    seat: int, model_file: Path, bundled_placements: Placements, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _run(
        "query", "costmap", "CUP", "--model", str(model_file), *GROUP, "--seat", str(seat), capsys=capsys
    )
    assert code == 0, err
    data = json.loads(out)
    expected = bundled_placements.costmap("CUP", human="ALICE", context="BREAKFAST", seat=seat).to_dict()
    assert data == {"requested_type": "CUP", **json.loads(json.dumps(expected))}
    unseated = bundled_placements.costmap("CUP", human="ALICE", context="BREAKFAST")
    # The seat's answer is one of the seats' components, not the whole destination costmap.
    assert len(data["components"]) < len(unseated.components)
    assert {c["index"] for c in data["components"]} <= set(unseated.indices)


def test_query_costmap_seat_out_of_range_is_exit_2_naming_the_seats(
    model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _run("query", "costmap", "CUP", "--model", str(model_file), *GROUP, "--seat", "9", capsys=capsys)
    assert code == 2 and out == ""
    assert "seat must be an integer in 0..2 (the group has 3 seats), got 9" in err
    assert "Traceback" not in err
    code, _, err = _run("query", "costmap", "CUP", "--model", str(model_file), "--seat", "-1", capsys=capsys)
    assert code == 2 and "argument --seat: expected an integer in 0..1000, got -1" in err


# -- generate with the generator's options ---------------------------------------------------------------


def test_generate_options_write_what_the_generator_writes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "moved.csv"
    code, _, err = _run(
        "generate",
        "-o",
        str(output),
        "--seed",
        "4",
        "--table-pose=-1.5,2.0,0.5",
        "--skip-probability",
        "0.25",
        "--skip-type",
        "GlassRound",
        "--seat-use",
        "1,0.5",
        capsys=capsys,
    )
    assert code == 0, err
    config = GeneratorConfig(
        seed=4, table_pose=(-1.5, 2.0, 0.5), skip_probability=0.25, skipped_types=("GlassRound",), seat_use=(1.0, 0.5)
    )
    expected = tmp_path / "expected.csv"
    generate_demonstrations(config).write_csv(expected)
    assert output.read_bytes() == expected.read_bytes()
    demos, _ = load_demonstrations(output)
    assert "GlassRound" not in set(demos.object_type)
    plain = tmp_path / "plain.csv"
    generate_demonstrations(GeneratorConfig(seed=4)).write_csv(plain)
    unmoved, _ = load_demonstrations(plain)
    # The table moved: the destinations' centre moved by more than a metre (the pose is 2.5 m from the origin).
    shift = demos.to_xy.mean(axis=0) - unmoved.to_xy.mean(axis=0)
    assert float((shift**2).sum()) ** 0.5 > 1.0


def test_generate_without_options_is_unchanged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "plain.csv"
    code, _, err = _run("generate", "-o", str(output), "--seed", "4", capsys=capsys)
    assert code == 0, err
    expected = tmp_path / "expected.csv"
    generate_demonstrations(GeneratorConfig(seed=4)).write_csv(expected)
    assert output.read_bytes() == expected.read_bytes()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--table-pose", "1,2"], "argument --table-pose: expected 3 comma-separated numbers, got 2 in '1,2'"),
        (["--table-pose", "1,2,nan"], "argument --table-pose: number 3 must be a finite number, got 'nan'"),
        (["--skip-probability", "1"], "generate: --skip-probability must be a number in [0, 1), got 1.0"),
        (["--skip-type", "Cupp"], "invalid choice: 'Cupp'; did you mean 'Cup'?"),
        (["--seat-use", "0.5,x"], "argument --seat-use: number 2 must be a finite number, got 'x'"),
        (["--seat-use", "0,1"], "generate: --seat-use must be a tuple of chances in (0, 1], got (0.0, 1.0)"),
        (["--seat-use", "1,1,1,1"], "generate: --seat-use has 4 entries for seats_per_group=3 seats"),
    ],
)
def test_generate_bad_options_are_exit_2_naming_the_option(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    output = tmp_path / "bad.csv"
    code, _, err = _run("generate", "-o", str(output), *argv, capsys=capsys)
    assert code == 2
    assert message in err
    assert "Traceback" not in err
    assert not output.exists()
