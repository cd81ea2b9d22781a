"""The vocabulary file's object catalogue reaches the queries of the CLI and the ROS node, not only the fit."""

from __future__ import annotations

from pathlib import Path

import pytest

from costmap_learning.adapters.cli import build_parser
from costmap_learning.adapters.cli_common import placements_from_args
from costmap_learning.adapters.ros.parameters import build_config, params_from_mapping

VOCABULARY = """
[types]
BOWL = ["BowlLarge"]

[objects.BowlLarge]
class = "dishes"
symmetric = true
footprint = {shape = "disc", diameter = 0.31}
"""


@pytest.fixture()
def vocabulary(tmp_path: Path) -> Path:
    path = tmp_path / "vocabulary.toml"
    path.write_text(VOCABULARY, encoding="utf-8")
    return path


def _diameter(catalogue: object) -> float:
    footprint = catalogue.get("BowlLarge").footprint  # type: ignore[attr-defined]
    assert footprint is not None
    return float(footprint.length)  # a disc: its diameter


def test_the_node_parameter_vocabulary_sets_the_catalogue(vocabulary: Path) -> None:
    config = build_config(params_from_mapping({"vocabulary": str(vocabulary)}))
    assert config.vocabulary == vocabulary
    assert _diameter(config.catalogue()) == pytest.approx(0.31)


def test_without_the_parameter_the_default_footprint_stays(vocabulary: Path) -> None:
    assert _diameter(build_config(params_from_mapping({})).catalogue()) != pytest.approx(0.31)


def test_cli_queries_use_the_config_vocabularys_footprints(vocabulary: Path, tmp_path: Path) -> None:
    config = tmp_path / "config.toml"
    config.write_text(f'vocabulary = "{vocabulary}"\n', encoding="utf-8")
    args = build_parser().parse_args(["query", "costmap", "BOWL", "--config", str(config)])
    placements = placements_from_args(args)
    assert _diameter(placements.catalogue) == pytest.approx(0.31)
