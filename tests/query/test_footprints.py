"""Footprints in answers: rasters, samples and the demo keep clear of placed objects and the table's edge."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from costmap_learning.errors import NoFreePlacementError
from costmap_learning.geometry import TableFrame, TablePose, footprints_overlap, hangs_off
from costmap_learning.model.records import PlacementModel
from costmap_learning.objects import Footprint, ObjectCatalogue
from costmap_learning.query import Placements
from costmap_learning.query.answer import Box, Component, CostmapAnswer, Orientation, Step
from costmap_learning.query.footprints import (
    FootprintExclusion,
    PlacedFootprint,
    core_poses,
    exclude_blocked,
    may_stack,
)
from costmap_learning.query.table_setting import TableSetting, set_table

SCHEMA = json.loads((Path(__file__).resolve().parents[2] / "docs" / "query.schema.json").read_text())
PLATE = Footprint.disc(0.28)
CATALOGUE = ObjectCatalogue()


def _component(index: int, mean: tuple[float, float], sigma: float, weight: float) -> Component:
    box = Box(mean[0] - 3 * sigma, mean[1] - 3 * sigma, 6 * sigma, 6 * sigma)
    return Component(index, mean, ((sigma**2, 0.0), (0.0, sigma**2)), weight, box, Orientation(0.0, 0.01))


def _answer() -> CostmapAnswer:
    return CostmapAnswer(
        "PlateClassic28",
        ("K", "H", "T", "C"),
        Step.ALL,
        (_component(0, (0.0, 0.0), 0.02, 0.5), _component(1, (1.0, 0.0), 0.02, 0.5)),
    )


def _plate_at(x: float, y: float) -> PlacedFootprint:
    return PlacedFootprint("PlateClassic28", PLATE, x, y, 0.0)


def test_a_component_whose_core_is_under_a_placed_plate_is_dropped_and_the_answer_says_so() -> None:
    exclusion = FootprintExclusion("PlateClassic28", PLATE, (_plate_at(0.0, 0.0),))
    answer = exclude_blocked(_answer(), exclusion)
    assert answer.indices == (1,)
    assert answer.components[0].weight == pytest.approx(1.0)
    assert [d.component for d in answer.dropped] == [0]
    assert "overlaps the PlateClassic28 placed at (0.000, 0.000)" in answer.dropped[0].reason
    data = answer.to_dict()
    assert data["dropped"] == [{"index": 0, "reason": answer.dropped[0].reason}]
    jsonschema.validate({"requested_type": "PLATE", **data}, SCHEMA)


def test_a_partly_blocked_component_stays_and_its_blocked_poses_are_left_out() -> None:
    # The placed plate 0.3 m away covers the near side of component 0's core only.
    exclusion = FootprintExclusion("PlateClassic28", PLATE, (_plate_at(0.3, 0.0),))
    answer = exclude_blocked(_answer(), exclusion)
    assert answer.indices == (0, 1) and answer.dropped == ()
    assert exclusion.blocked(core_poses(answer.components[0])).any()
    poses = answer.sample(500, seed=3)
    # Every sampled plate stays 28 cm (two radii) from the placed one.
    assert np.hypot(poses[:, 0] - 0.3, poses[:, 1]).min() >= 0.28 - 1e-6
    # Same seed, same poses.
    np.testing.assert_array_equal(poses, answer.sample(500, seed=3))
    raster = answer.raster(0.01)
    rows, cols = np.nonzero(raster.values > 0)
    centres_x = raster.bottom_left[0] + (cols + 0.5) * raster.resolution
    centres_y = raster.bottom_left[1] + (rows + 0.5) * raster.resolution
    assert np.hypot(centres_x - 0.3, centres_y).min() >= 0.28 - 1e-6
    assert raster.values.max() == 1.0
    # Without the exclusion, cells near the placed plate are hot.
    free = _answer().raster(0.01)
    assert (free.values > 0).sum() > (raster.values > 0).sum()


def test_every_component_blocked_is_no_free_placement() -> None:
    exclusion = FootprintExclusion("PlateClassic28", PLATE, (_plate_at(0.0, 0.0), _plate_at(1.0, 0.0)))
    with pytest.raises(NoFreePlacementError, match="every component's 3-sigma core is blocked"):
        exclude_blocked(_answer(), exclusion)


def test_off_the_table_poses_are_left_out() -> None:
    table = TableFrame("T", TablePose(0.0, 0.0, 0.0), 0.4, 0.4)
    answer = exclude_blocked(_answer(), FootprintExclusion("PlateClassic28", PLATE, (), table))
    assert answer.indices == (0,)
    assert "hangs off the table T" in answer.dropped[0].reason
    poses = answer.sample(200, seed=1)
    assert not hangs_off(PLATE, poses, table).any()
    assert np.abs(poses[:, :2]).max() <= 0.2 - 0.14 + 1e-6


def test_stacking_rules() -> None:
    get = CATALOGUE.get
    assert may_stack(get("BowlLarge"), get("PlateClassic28"))
    assert may_stack(get("SpoonSoup"), get("BowlLarge"))
    assert may_stack(get("PlateClassic28"), get("Cup"))
    assert not may_stack(get("PlateClassic28"), get("PlateClassic28"))
    assert not may_stack(get("KnifeTable"), get("SpoonSoup"))
    assert not may_stack(get("JaNougatBits"), get("PlateClassic28"))
    assert not may_stack(get("Cup"), get("GlassRound"))


def test_placements_drop_a_plate_on_a_plate_and_keep_a_bowl_on_it(real_placements: Placements) -> None:
    plate = real_placements.costmap("PLATE")
    first = plate.components[0]
    answer = real_placements.costmap("PLATE", placed=[("PLATE", *first.mean)])
    assert first.index not in answer.indices
    # A cereal box on the plate's place: the plate's samples keep clear of it, whatever the algorithm chose.
    boxed = real_placements.costmap("PLATE", placed=[("BREAKFAST-CEREAL", *first.mean)])
    assert boxed.exclusion is not None
    box = boxed.exclusion.placed[0]
    assert not footprints_overlap(PLATE, boxed.sample(200, seed=0), box.footprint, (box.x, box.y, box.yaw)).any()
    bowl = real_placements.costmap("BOWL", placed=[("PLATE", *first.mean)])
    assert bowl.dropped == ()  # a bowl may rest on the plate


def test_placements_rasters_and_samples_avoid_a_placed_cereal_box(real_placements: Placements) -> None:
    milk = real_placements.costmap("MILK")
    m = milk.components[0].mean
    answer = real_placements.costmap("MILK", placed=[("BREAKFAST-CEREAL", m[0], m[1])])
    assert answer.exclusion is not None
    poses = answer.sample(300, seed=2)
    box = answer.exclusion.placed[0]
    milk_fp = CATALOGUE.get("BaerenMarkeFrischeAlpenmilch38").footprint
    assert not footprints_overlap(milk_fp, poses, box.footprint, (box.x, box.y, box.yaw)).any()
    seed_behaviour = Placements(real_placements.model, footprints=False)
    plain = seed_behaviour.costmap("MILK", placed=[("BREAKFAST-CEREAL", m[0], m[1])])
    assert plain.exclusion is None and plain.dropped == ()


def test_the_default_table_holds_every_demonstrated_footprint(real_placements: Placements) -> None:
    key = next(iter(real_placements.model.groups))
    table = real_placements.table_of(key)
    for t, item in real_placements.model.groups[key].items.items():
        poses = np.column_stack([item.destination.points, item.destination.yaws])
        assert not hangs_off(CATALOGUE.get(t).footprint, poses, table).any(), t
    given = TableFrame.from_bounds("rectangular_table", -1.32, -0.515, 0.565, 3.02)
    assert Placements(real_placements.model, tables={"rectangular_table": given}).table_of(key) is given


def _overlaps_and_off(placements: Placements, setting: TableSetting) -> tuple[int, int]:
    table = placements.table_of(setting.group)
    overlaps = off = 0
    for i, a in enumerate(setting.steps):
        ia = CATALOGUE.get(a.object_type)
        off += int(hangs_off(ia.footprint, [[a.x, a.y, a.yaw]], table)[0])
        for b in setting.steps[:i]:
            ib = CATALOGUE.get(b.object_type)
            if not may_stack(ia, ib):
                overlaps += int(
                    footprints_overlap(ia.footprint, [[a.x, a.y, a.yaw]], ib.footprint, (b.x, b.y, b.yaw))[0]
                )
    return overlaps, off


def test_the_demo_on_the_bundled_data_has_no_overlap_and_stays_on_the_table(bundled_model: PlacementModel) -> None:
    placements = Placements(bundled_model)
    for key in bundled_model.groups:
        setting = set_table(placements, kitchen=key[0], human=key[1], table=key[2], context=key[3], seed=0)
        assert setting.complete
        assert _overlaps_and_off(placements, setting) == (0, 0), key
    # The seed behaviour does overlap: the test can fail.
    plain = Placements(bundled_model, footprints=False)
    total = 0
    for seed in range(3):
        for key in bundled_model.groups:
            setting = set_table(plain, kitchen=key[0], human=key[1], table=key[2], context=key[3], seed=seed)
            total += sum(_overlaps_and_off(placements, setting))
    assert total > 0


def test_the_demo_on_the_real_data_has_no_overlap_and_stays_on_the_table(real_placements: Placements) -> None:
    for seed in (0, 1):
        setting = set_table(real_placements, seed=seed)
        assert setting.complete
        assert _overlaps_and_off(real_placements, setting) == (0, 0)
        assert math.isfinite(sum(s.x + s.y for s in setting.steps))


# --- The vectorised exclusion against a simple per-pose, per-object reference ----------------------------------


def _reference_blocked(exclusion: FootprintExclusion, pose: tuple[float, float, float]) -> bool:
    """One pose, one placed object at a time: overlaps a placed object it may not rest on, or hangs off."""
    for other in exclusion.placed:
        if (
            not other.stacks
            and footprints_overlap(exclusion.footprint, [pose], other.footprint, (other.x, other.y, other.yaw))[0]
        ):
            return True
    return exclusion.table is not None and bool(hangs_off(exclusion.footprint, [pose], exclusion.table)[0])


def _reference_dropped(answer: CostmapAnswer, exclusion: FootprintExclusion) -> list[int]:
    """The components whose mean and every core pose are blocked, one pose at a time."""
    return [
        c.index
        for c in answer.components
        if all(_reference_blocked(exclusion, (float(x), float(y), float(yaw))) for x, y, yaw in core_poses(c))
    ]


TYPES = ["PlateClassic28", "BowlLarge", "Cup", "SpoonSoup", "KnifeTable", "JaNougatBits", "Unknown"]


@settings(max_examples=60, deadline=None)
@given(
    requested=st.sampled_from(TYPES),
    placed=st.lists(
        st.tuples(st.sampled_from(TYPES), st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-math.pi, math.pi)),
        max_size=8,
    ),
    means=st.lists(st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)), min_size=1, max_size=5),
    sigma=st.floats(0.002, 0.08),
    table=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_the_exclusion_agrees_with_the_per_pose_reference(
    requested: str,
    placed: list[tuple[str, float, float, float]],
    means: list[tuple[float, float]],
    sigma: float,
    table: bool,
    seed: int,
) -> None:
    info = CATALOGUE.get(requested)
    objects = tuple(
        PlacedFootprint(t, CATALOGUE.get(t).footprint, x, y, yaw, may_stack(info, CATALOGUE.get(t)))
        for t, x, y, yaw in placed
    )
    top = TableFrame("T", TablePose(0.02, -0.01, 0.2), 0.8, 0.7) if table else None
    exclusion = FootprintExclusion(requested, info.footprint, objects, top)
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-0.45, 0.45, (120, 2)), rng.uniform(-math.pi, math.pi, 120)])
    expected = [_reference_blocked(exclusion, (float(x), float(y), float(yaw))) for x, y, yaw in poses]
    assert exclusion.blocked(poses).tolist() == expected
    assert exclusion.blocked_few([(x, y, yaw) for x, y, yaw in poses.tolist()]) == expected
    components = tuple(
        Component(
            j,
            m,
            ((sigma**2, 0.0), (0.0, (1.5 * sigma) ** 2)),
            1.0 / len(means),
            Box(0, 0, 1, 1),
            Orientation(float(rng.uniform(-3, 3)), 0.01),
        )
        for j, m in enumerate(means)
    )
    answer = CostmapAnswer(requested, ("K", "H", "T", "C"), Step.ALL, components)
    dropped = _reference_dropped(answer, exclusion)
    if len(dropped) == len(components):
        with pytest.raises(NoFreePlacementError, match="every component's 3-sigma core is blocked"):
            exclude_blocked(answer, exclusion)
        return
    out = exclude_blocked(answer, exclusion)
    assert [d.component for d in out.dropped] == dropped
    assert out.indices == tuple(c.index for c in components if c.index not in dropped)
    assert sum(c.weight for c in out.components) == pytest.approx(1.0)
    for d in out.dropped:
        # The reason names the first placed object (in the given order) that the mean overlaps, else the edge.
        c = components[d.component]
        mean = (c.mean[0], c.mean[1], c.orientation.mean)
        first = next(
            (
                o
                for o in objects
                if not o.stacks and footprints_overlap(info.footprint, [mean], o.footprint, (o.x, o.y, o.yaw))[0]
            ),
            None,
        )
        if first is not None:
            assert f"overlaps the {first.object_type} placed at ({first.x:.3f}, {first.y:.3f})" in d.reason
        else:
            assert "hangs off the table T" in d.reason


def test_a_component_is_kept_when_one_core_pose_is_free() -> None:
    # A plate's component of sigma 1 cm centred on a placed plate: its core reaches 3 cm out, all under the
    # placed plate (28 cm). Moved 26 cm away, its mean is blocked but its outer ring is not: it stays.
    comp = _component(0, (0.0, 0.0), 0.01, 1.0)
    answer = CostmapAnswer(
        "PlateClassic28", ("K", "H", "T", "C"), Step.ALL, (comp, _component(1, (1.0, 0.0), 0.01, 1.0))
    )
    under = FootprintExclusion("PlateClassic28", PLATE, (_plate_at(0.0, 0.0),))
    assert exclude_blocked(answer, under).indices == (1,)
    beside = FootprintExclusion("PlateClassic28", PLATE, (_plate_at(0.26, 0.0),))
    assert beside.blocked(np.array([[0.0, 0.0, 0.0]]))[0]
    assert not beside.blocked(core_poses(comp)).all()
    assert exclude_blocked(answer, beside).indices == (0, 1)


class _Opaque:
    """An exclusion that does not say whether yaw matters: rasters score the components for each cell's yaw."""

    def __init__(self, inner: FootprintExclusion) -> None:
        self.inner = inner

    def blocked(self, poses: np.ndarray) -> np.ndarray:
        return self.inner.blocked(poses)


class _AtYaw(_Opaque):
    """The exclusion asked at one yaw, whatever the poses' yaws."""

    def __init__(self, inner: FootprintExclusion, yaw: float) -> None:
        super().__init__(inner)
        self.yaw = yaw

    def blocked(self, poses: np.ndarray) -> np.ndarray:
        return self.inner.blocked(np.column_stack([poses[:, :2], np.full(len(poses), self.yaw)]))


@pytest.mark.parametrize("requested", ["PlateClassic28", "Cup", "KnifeTable", "JaNougatBits"])
def test_rasters_skip_the_yaw_scores_only_where_yaw_cannot_matter(requested: str) -> None:
    info = CATALOGUE.get(requested)
    placed = (PlacedFootprint("KnifeTable", CATALOGUE.get("KnifeTable").footprint, 0.12, 0.0, 1.2),)
    exclusion = FootprintExclusion(requested, info.footprint, placed)
    assert exclusion.yaw_matters == (info.footprint is not None and info.footprint.shape == "rectangle")
    components = (
        Component(0, (0.0, 0.0), ((0.01, 0.0), (0.0, 0.01)), 0.5, Box(-0.3, -0.3, 0.6, 0.6), Orientation(0.0, 0.01)),
        Component(1, (0.2, 0.0), ((0.01, 0.0), (0.0, 0.01)), 0.5, Box(-0.1, -0.3, 0.6, 0.6), Orientation(1.5, 0.01)),
    )
    answer = CostmapAnswer(requested, ("K", "H", "T", "C"), Step.ALL, components, exclusion=exclusion)
    scored = CostmapAnswer(requested, ("K", "H", "T", "C"), Step.ALL, components, exclusion=_Opaque(exclusion))
    np.testing.assert_array_equal(answer.raster(0.01).values, scored.raster(0.01).values)
    assert (answer.raster(0.01).values == 0).any()
    # Every cell at the first component's yaw: the same raster for a disc, another for a rectangle (so the
    # cells near the second component are tested at its yaw, 1.5 rad).
    constant = CostmapAnswer(requested, ("K", "H", "T", "C"), Step.ALL, components, exclusion=_AtYaw(exclusion, 0.0))
    same = np.array_equal(answer.raster(0.01).values, constant.raster(0.01).values)
    assert same != exclusion.yaw_matters
