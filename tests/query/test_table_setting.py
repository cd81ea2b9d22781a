"""The demo: setting a breakfast table one object at a time."""

from __future__ import annotations

import math

from costmap_learning.circular import circular_difference
from costmap_learning.demonstrations.generator import (
    SETTING_TYPES,
    GeneratorConfig,
    expected_setting,
    generate_demonstrations,
)
from costmap_learning.query import Placements, Step
from costmap_learning.query.table_setting import StopReason, set_table


def test_demo_completes_every_seat_of_the_bundled_data(bundled_placements: Placements) -> None:
    generated = generate_demonstrations(GeneratorConfig())
    assert generated.seats.keys() == bundled_placements.model.groups.keys()
    for key, seats in generated.seats.items():
        setting = set_table(bundled_placements, kitchen=key[0], human=key[1], table=key[2], context=key[3])
        for seat in seats:
            for otype in SETTING_TYPES:
                x, y, yaw = expected_setting(seat, otype)
                near = [s for s in setting.steps if s.object_type == otype and math.hypot(s.x - x, s.y - y) < 0.15]
                assert len(near) == 1, (key, seat, otype)
                assert abs(float(circular_difference(near[0].yaw, yaw))) < 0.6
        assert {s.object_type for s in setting.steps} >= {"JaNougatBits", "BaerenMarkeFrischeAlpenmilch38"}


def test_demo_is_deterministic_and_uses_relations(bundled_placements: Placements) -> None:
    a = set_table(bundled_placements, human="ALICE", context="BREAKFAST", seed=3)
    b = set_table(bundled_placements, human="ALICE", context="BREAKFAST", seed=3)
    assert a == b
    assert a.steps[0].step is Step.ALL
    assert any(s.step is Step.RELATIONAL for s in a.steps)


def test_demo_on_real_data_stops_cleanly(real_placements: Placements) -> None:
    setting = set_table(real_placements, seed=0)
    types = [s.object_type for s in setting.steps]
    assert types.index("PlateClassic28") < types.index("SpoonSoup") < types.index("Cup")
    assert types[-1] not in ("PlateClassic28", "BowlLarge")
    assert setting.complete
    reasons = {stop.object_type: stop.reason for stop in setting.stopped}
    assert reasons["PlateClassic28"] is StopReason.ALL_PLACES_TAKEN
    assert reasons["HohesCOrange"] is StopReason.PLACED_ONCE


def test_demo_says_why_each_type_stopped(bundled_placements: Placements) -> None:
    setting = set_table(bundled_placements, human="BOB", context="BRUNCH", seed=1)
    assert setting.complete
    assert [s.object_type for s in setting.stopped] == list(dict.fromkeys(s.object_type for s in setting.steps))
    for stop in setting.stopped:
        assert stop.placed == sum(1 for s in setting.steps if s.object_type == stop.object_type)
        item = bundled_placements.model.groups[setting.group].items[stop.object_type]
        if stop.reason is StopReason.ALL_PLACES_TAKEN:
            # every learned place taken: one object per component, and the query's own words are kept
            assert stop.placed == item.destination.n_components
            assert stop.detail.startswith("no free placement left for")
        else:
            assert stop.reason is StopReason.PLACED_ONCE
            assert stop.placed == 1 and stop.detail == ""
    assert {s.reason for s in setting.stopped} == {StopReason.ALL_PLACES_TAKEN, StopReason.PLACED_ONCE}
    # the reasons read as plain statements, not as errors
    assert all("no free placement" not in r.value and "error" not in r.value for r in StopReason)


def test_demo_seed_is_validated(bundled_placements: Placements) -> None:
    import pytest

    from costmap_learning.errors import QueryError

    with pytest.raises(QueryError, match="seed must be a non-negative integer"):
        set_table(bundled_placements, human="ALICE", context="BREAKFAST", seed=-1)
