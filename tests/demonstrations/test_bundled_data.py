"""The bundled default data is exactly what the generator makes with its default configuration."""

from __future__ import annotations

from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, load_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations


def test_bundled_data_is_the_default_generated_data() -> None:
    expected = generate_demonstrations(GeneratorConfig()).to_csv_text()
    assert DEFAULT_DATA.read_text(encoding="utf-8") == expected


def test_bundled_data_has_two_humans_two_contexts_three_seats() -> None:
    demos, report = load_demonstrations()
    assert report.rows_dropped == 0
    assert len(set(demos.human)) >= 2 and len(set(demos.context)) >= 2
    assert demos.episode is not None
    generated = generate_demonstrations(GeneratorConfig())
    assert all(len(seats) >= 3 for seats in generated.seats.values())
