"""Arbitrary command lines: the CLI answers (0 or 3, "no free placement"), or exits 2 with a message, and never
shows a traceback."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_learning.adapters.cli import main
from costmap_learning.model.persistence import save_model
from costmap_learning.model.records import PlacementModel

TOKENS = [
    "query",
    "location",
    "costmap",
    "demo",
    "inspect",
    "SPOON",
    "BOWL",
    "Teapot",
    "",
    "--placed",
    "BOWL:-0.7,1.1",
    "BOWL:nan,1",
    "CUP:1",
    ":1,2",
    "--samples",
    "--seed",
    "--resolution",
    "--raster",
    "--storage",
    "--location",
    "--human",
    "--context",
    "--kitchen",
    "--table",
    "ALICE",
    "BREAKFAST",
    "--equal-weights",
    "-1",
    "0",
    "3",
    "1e300",
    "nan",
    "inf",
    "2.5",
    "--no-cache",
    "--bogus",
    "--placd",
    "qeury",
    "-v",
    "-q",
    "--compact",
    "--help",
    "SPOON:-0.63,2.45",
    "SPOON:-1.23,2.2",
    "SPOON:-0.68,0.67",
    "BOWLL:0,0",
    "x" * 300,
]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory, bundled_model: PlacementModel) -> Path:
    return save_model(bundled_model, tmp_path_factory.mktemp("fuzz") / "bundled.model.json")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=st.lists(st.sampled_from(TOKENS), max_size=9))
def test_arbitrary_command_lines(model_file: Path, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    out = io.StringIO()
    try:
        code = main([*argv, "--model", str(model_file)] if argv[:1] in (["query"], ["demo"]) else argv, out=out)
    except SystemExit as exc:  # argparse: usage errors exit 2, --help exits 0
        code = exc.code if isinstance(exc.code, int) else 2
    err = capsys.readouterr().err
    assert code in (0, 2, 3), (argv, err)
    assert "Traceback" not in err
    if code == 2 and err:
        assert err.strip().splitlines()[-1].startswith(("costmap-learning: error:", "costmap-learning ")), err
    if code == 3:
        assert err.strip().splitlines()[-1].startswith("costmap-learning: no free placement left for "), err
    for line in err.splitlines():
        assert len(line) < 1000, line  # echoed input is clipped
