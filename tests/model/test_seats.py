"""Tests of the seat model: seat recovery, seat frames, offsets pooled over seats, borrowing."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from costmap_learning.circular import circular_mean_variance
from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations import parse_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.errors import ModelFileError, NotFittedError, QueryError
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.seats import (
    DEFAULT_SHIFT_PRIOR,
    DEFAULT_SHIFT_REACH,
    NEIGHBOUR_BANDWIDTHS,
    SHIFT_PRIORS,
    SIDES,
    YAW_BACKGROUNDS,
    YAW_SPREAD_FLOORS,
    SeatEstimator,
    SeatFrame,
    _axis_scaled,
    _seat_factors,
    _yaw_cv_totals,
    _yaw_log_pdf,
    _yaw_pools,
    _yaw_under_background,
    kernel_shift,
    nearest_side,
    seat_model_from_dict,
    seat_model_to_dict,
    seat_table,
)
from costmap_learning.query import Placements

TABLE = TableRect()


def _arrays(rows):  # type: ignore[no-untyped-def]
    xy = np.array([(r.to_x, r.to_y) for r in rows])
    yaw = np.array([r.to_yaw for r in rows])
    types = [r.object_type for r in rows]
    episodes = [r.episode for r in rows]
    return xy, yaw, types, episodes


@pytest.mark.parametrize("with_episodes", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_seats_of_generated_groups_are_recovered_within_5_cm(seed: int, with_episodes: bool) -> None:
    demos = generate_demonstrations(
        GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), seats_per_group=4, seed=seed)
    )
    ((_key, truth),) = demos.seats.items()
    xy, yaw, types, episodes = _arrays(demos.rows)
    est = SeatEstimator().fit(xy, yaw, types, table=TABLE, episodes=episodes if with_episodes else None)
    assert len(est.seats_) == len(truth)
    for seat in truth:
        nearest = min(est.seats_, key=lambda s: math.hypot(s.x - seat.x, s.y - seat.y))
        assert math.hypot(nearest.x - seat.x, nearest.y - seat.y) <= 0.05
        assert nearest.facing == pytest.approx(seat.facing)
    # Every setting was recovered: each seat holds one setting per episode.
    assert [s.n_settings for s in est.seats_] == [12] * len(truth)
    assert sum(s.weight for s in est.seats_) == pytest.approx(1.0)


def test_offsets_in_the_seat_frame_are_pooled_over_seats() -> None:
    demos = generate_demonstrations(
        GeneratorConfig(
            humans=("ALICE",), contexts=("BREAKFAST",), human_shift=0.0, position_sigma=0.005, yaw_sigma=0.01
        )
    )
    xy, yaw, types, episodes = _arrays(demos.rows)
    model = SeatEstimator().fit(xy, yaw, types, table=TABLE, episodes=episodes).model()
    assert model is not None
    assert model.anchor == "PlateClassic28"
    # The generator's place setting (SETTING_OFFSETS): plate (0.14, 0), knife (0.12, -0.14), cup yaw -pi/2.
    plate, knife, cup = model.offsets["PlateClassic28"], model.offsets["KnifeTable"], model.offsets["Cup"]
    # (within a centimetre: each type's offset is shrunk a little towards its class's)
    assert (plate.forward, plate.left) == pytest.approx((0.14, 0.0), abs=0.01)
    assert (knife.forward, knife.left) == pytest.approx((0.12, -0.14), abs=0.01)
    assert cup.yaw == pytest.approx(-math.pi / 2.0, abs=0.02)
    assert abs(math.remainder(knife.yaw - math.pi, 2 * math.pi)) < 0.02
    # Shared items are not setting items: no offset, no seat.
    assert "JaNougatBits" not in model.offsets
    # The map-frame component of a type at a seat is the seat frame's offset, rotated.
    for s, seat in enumerate(model.seats):
        x, y = model.mean("KnifeTable", s)
        assert seat.to_seat(x, y) == pytest.approx(tuple(knife.per_seat[s]))
        mean_yaw, _ = model.yaw("KnifeTable", s)
        assert abs(math.remainder(mean_yaw - (seat.facing + math.pi), 2 * math.pi)) < 0.02


def test_seat_frame_axes() -> None:
    near = SeatFrame(x=-0.515, y=1.0, facing=SIDES["x_max"], side="x_max", n_settings=1, weight=1.0)
    # Forward points into the table (-x); the person's left is -y on the near side.
    assert near.to_map(0.1, 0.0) == pytest.approx((-0.615, 1.0))
    assert near.to_map(0.0, 0.1) == pytest.approx((-0.515, 0.9))
    assert near.to_seat(*near.to_map(0.13, -0.2)) == pytest.approx((0.13, -0.2))
    bottom = SeatFrame(x=-0.9, y=0.565, facing=SIDES["y_min"], side="y_min", n_settings=1, weight=1.0)
    assert bottom.to_map(0.1, 0.1) == pytest.approx((-1.0, 0.665))
    assert nearest_side(TABLE, -0.6, 2.0) == "x_max"
    assert nearest_side(TABLE, -1.25, 2.0) == "x_min"
    assert nearest_side(TABLE, -0.9, 0.6) == "y_min"


def _hand_made() -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Two seats, on the near edge at y=1.0 and on the far edge at y=2.0; plate and knife, exact offsets."""
    near = SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0)
    far = SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0)
    xy, types = [], []
    jitter = [(-0.01, 0.0), (0.01, 0.0), (0.0, -0.01), (0.0, 0.01)]
    for seat, n in ((near, 4), (far, 4)):
        for forward, left in jitter[:n]:
            xy.append(seat.to_map(0.14 + forward, 0.0 + left))
            types.append("PlateClassic28")
            xy.append(seat.to_map(0.12 + forward, -0.14 + left))
            types.append("KnifeTable")
    return np.array(xy), np.zeros(len(xy)), types


def test_hand_made_seats_and_offsets_exactly() -> None:
    xy, yaw, types = _hand_made()
    model = SeatEstimator(class_pseudo_count=0.0, min_spread=0.001).fit(xy, yaw, types, table=TABLE).model()
    assert model is not None
    assert [(s.side, round(s.x, 9), round(s.y, 9)) for s in model.seats] == [
        ("x_max", -0.515, 1.0),
        ("x_min", -1.32, 2.0),
    ]
    knife = model.offsets["KnifeTable"]
    assert (knife.forward, knife.left) == pytest.approx((0.12, -0.14))
    assert knife.seat_counts.tolist() == [4, 4]
    # Spread: the jitter is +-1 cm on one axis at a time, so variance 0.5e-4 on each axis.
    assert np.diag(knife.covariance) == pytest.approx([0.5e-4, 0.5e-4])


def test_a_sparse_seat_borrows_its_offset_from_the_pool() -> None:
    xy, _yaw, types = _hand_made()
    far = SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0)
    # One more knife at the far seat, 4 cm further left than the pool: the far seat's own deviation.
    extra = np.array([far.to_map(0.12, -0.10)])
    est = SeatEstimator(class_pseudo_count=0.0, pseudo_count=3.0).fit(
        np.vstack([xy, extra]), np.zeros(len(xy) + 1), [*types, "KnifeTable"], table=TABLE
    )
    model = est.model()
    assert model is not None
    knife = model.offsets["KnifeTable"]
    far_index = [s.side for s in model.seats].index("x_min")
    seat = model.seats[far_index]
    knives = [
        seat.to_seat(x, y)
        for (x, y), t in zip(est_points(xy, extra), [*types, "KnifeTable"], strict=True)
        if t == "KnifeTable"
    ]
    own = [left for forward, left in knives if abs(forward) < 0.3]
    assert len(own) == 5
    # The far seat's offset: its 5 knives and 3 pseudo-knives at the pooled offset.
    assert knife.per_seat[far_index, 1] == pytest.approx((sum(own) + 3 * knife.left) / 8, abs=1e-9)
    assert knife.left < knife.per_seat[far_index, 1] < sum(own) / 5


def est_points(xy: np.ndarray, extra: np.ndarray) -> np.ndarray:
    return np.vstack([xy, extra])


def test_a_type_with_few_rows_borrows_its_spread_from_its_class() -> None:
    xy, _yaw, types = _hand_made()
    near = SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0)
    # Two dessert spoons exactly at their offset: alone, their spread would be the 1 cm floor.
    spoons = np.array([near.to_map(0.12, -0.19), near.to_map(0.12, -0.19)])
    args = (np.vstack([xy, spoons]), np.zeros(len(xy) + 2), [*types, "SpoonDessert", "SpoonDessert"])
    unwidened = {"spread_scales": (1.0,), "seat_spread_pseudo_counts": (math.inf,)}  # the floor alone
    alone = SeatEstimator(class_pseudo_count=0.0, **unwidened).fit(*args, table=TABLE).model()  # type: ignore[arg-type]
    borrowed = SeatEstimator(class_pseudo_count=3.0, **unwidened).fit(*args, table=TABLE).model()  # type: ignore[arg-type]
    assert alone is not None and borrowed is not None
    assert np.diag(alone.offsets["SpoonDessert"].covariance) == pytest.approx([1e-4, 1e-4])
    # Knives (cutlery too) spread 0.5e-4 (above the floor only after pooling with the spoons' zero): the
    # spoons' spread is (2 * 0 + 3 * class) / 5 with the class pooled over 10 cutlery rows, floored.
    class_var = (8 * 0.5e-4 + 2 * 0.0) / 10
    expected = max((3 * class_var) / 5, 1e-4)
    assert np.diag(borrowed.offsets["SpoonDessert"].covariance) == pytest.approx([expected, expected])


def test_no_setting_item_gives_no_seat_model() -> None:
    est = SeatEstimator().fit([[-0.9, 1.5], [-0.9, 1.6]], [0.0, 0.0], ["JaNougatBits", "HohesCOrange"], table=TABLE)
    assert est.seats_ == ()
    assert est.model() is None
    assert est.labels_.tolist() == [-1, -1]


def test_bad_input_and_unfitted_use_raise_the_packages_errors() -> None:
    with pytest.raises(NotFittedError, match="not fitted"):
        SeatEstimator().model()
    with pytest.raises(QueryError, match=r"shape \(n, 2\)"):
        SeatEstimator().fit([1.0, 2.0], [0.0], ["Cup"])
    with pytest.raises(QueryError, match="2 yaws and 2 object types"):
        SeatEstimator().fit([[0.0, 0.0], [1.0, 1.0]], [0.0], ["Cup", "Cup"])
    with pytest.raises(QueryError, match="finite"):
        SeatEstimator().fit([[0.0, math.nan]], [0.0], ["Cup"])


def test_real_data_has_five_seats(real_data) -> None:  # type: ignore[no-untyped-def]
    from costmap_learning.demonstrations.csv_loader import load_demonstrations

    demos, _ = load_demonstrations(real_data)
    model = SeatEstimator().fit(demos.to_xy, demos.to_yaw, demos.object_type, table=TABLE).model()
    assert model is not None
    # SPEC 6: near long side (two seats), far long side (two) and the bottom short side.
    assert sorted(s.side for s in model.seats) == ["x_max", "x_max", "x_min", "x_min", "y_min"]


def test_the_seat_table_is_islandarea_unless_placements_lie_off_it() -> None:
    assert seat_table([[-0.9, 1.0], [-0.52, 3.0]]) == TABLE
    other = seat_table([[1.0, 1.0], [2.0, 1.5]])
    assert (other.x_min, other.x_max, other.y_min, other.y_max) == (1.0, 2.0, 1.0, 1.5)


def test_a_seat_whose_own_offset_is_uncertain_gets_a_wider_spread() -> None:
    xy, _yaw, types = _hand_made()
    # A third seat's knives sit 6 cm to the left of the pool, and there are only two of them.
    third = SeatFrame(-0.515, 2.2, SIDES["x_max"], "x_max", 0, 0.0)
    extra = np.array([third.to_map(0.14, 0.0), third.to_map(0.12, -0.08), third.to_map(0.12, -0.08)])
    est = SeatEstimator(class_pseudo_count=0.0, min_spread=0.001).fit(
        np.vstack([xy, extra]),
        np.zeros(len(xy) + 3),
        [*types, "PlateClassic28", "KnifeTable", "KnifeTable"],
        table=TABLE,
    )
    model = est.model()
    assert model is not None and model.n_seats == 3
    knife = model.offsets["KnifeTable"]
    assert knife.seat_covariances is not None
    n = knife.seat_counts
    for s in range(3):
        floor = knife.covariance * (1 + 1 / (n[s] + 3.0))
        assert np.all(np.linalg.eigvalsh(knife.seat_covariances[s] - floor) >= -1e-15)
    sparse = int(np.argmin(n))
    dense = int(np.argmax(n))
    assert knife.seat_covariances[sparse][1, 1] > knife.seat_covariances[dense][1, 1]
    # The map-frame covariance of a component is the seat's, rotated.
    assert np.allclose(model.covariance("KnifeTable", sparse), knife.seat_covariances[sparse])  # facing pi: R C R^T = C


def _noisy_generated(position_sigma: float) -> tuple:  # type: ignore[type-arg]
    demos = generate_demonstrations(
        GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), human_shift=0.0, position_sigma=position_sigma)
    )
    return _arrays(demos.rows)


def test_the_spread_floor_is_chosen_by_inner_cross_validation() -> None:
    floors = (0.005, 0.02, 0.06)
    chosen = {}
    for sigma in (0.002, 0.05):
        xy, yaw, types, episodes = _noisy_generated(sigma)
        est = SeatEstimator(spread_floors=floors).fit(xy, yaw, types, table=TABLE, episodes=episodes)
        chosen[sigma] = est.min_spread_
        # Every type's spread is at least the chosen floor.
        for offset in est.offsets_.values():
            assert np.linalg.eigvalsh(offset.covariance).min() >= est.min_spread_**2 * (1 - 1e-9)
    # 2 mm placement noise: a floor far above it scores worse on the inner held-out items; 5 cm: the
    # smallest floor leaves the sparse seats' components too narrow.
    assert chosen[0.002] < chosen[0.05]
    assert chosen[0.002] == 0.005
    # A fixed floor is used as given, without the search.
    xy, yaw, types, episodes = _noisy_generated(0.002)
    fixed = SeatEstimator(min_spread=0.04).fit(xy, yaw, types, table=TABLE, episodes=episodes)
    assert fixed.min_spread_ == 0.04
    assert min(np.linalg.eigvalsh(o.covariance).min() for o in fixed.offsets_.values()) >= 0.04**2 * (1 - 1e-9)


def test_a_reversed_spoon_goes_to_the_yaw_background_instead_of_widening_the_yaw_model() -> None:
    xy, _yaw, types = _hand_made()
    seats = [
        SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0),
        SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0),
    ]
    rng = np.random.default_rng(0)
    # Every knife lies at relative yaw 0 +- 0.03 rad, but one of the 8 was laid the other way round.
    yaw = np.zeros(len(types))
    knives = [i for i, t in enumerate(types) if t == "KnifeTable"]
    for n, i in enumerate(knives):
        seat = min(seats, key=lambda s: math.hypot(xy[i, 0] - s.x, xy[i, 1] - s.y))
        yaw[i] = seat.facing + rng.normal(0.0, 0.03) + (math.pi if n == 0 else 0.0)
    est = SeatEstimator(class_pseudo_count=0.0, yaw_floors=(0.02,), yaw_backgrounds=(0.1,)).fit(
        xy, yaw, types, table=TABLE
    )
    knife = est.offsets_["KnifeTable"]
    assert knife.yaw_background == 0.1
    # Fitted under the background, the wrapped normal keeps the 3 cm-rad spread of the other seven.
    assert math.sqrt(knife.yaw_variance) < 0.06
    _, plain = circular_mean_variance(
        [y - min(seats, key=lambda s: abs(s.x - xy[i, 0])).facing for i, y in zip(knives, yaw[knives], strict=True)]
    )
    assert math.sqrt(plain) > 0.5  # what the reversed knife does to a wrapped normal without background


def test_yaw_floor_and_background_are_chosen_per_type_and_reach_the_costmap() -> None:
    demos = generate_demonstrations(
        GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), human_shift=0.0, position_sigma=0.01)
    )
    rows, _report = parse_demonstrations(demos.to_csv_text().encode(), "generated")
    model = fit_model(rows, FitConfig(method="place_settings", n_jobs=1))
    (group,) = model.groups.values()
    assert group.seats is not None
    for otype, offset in group.seats.offsets.items():
        assert offset.yaw_background in YAW_BACKGROUNDS
        assert offset.yaw_variance >= min(YAW_SPREAD_FLOORS) ** 2 * (1 - 1e-9)
        # The costmap scores yaws with the seat model's background, not the type's regularised one.
        assert group.items[otype].destination.yaw_background_weight == offset.yaw_background
    # The saved model keeps the learned background; a bad one is refused with the field named.
    data = seat_model_to_dict(group.seats)
    assert seat_model_from_dict(data).same_as(group.seats)
    data["offsets"]["KnifeTable"]["yaw_background"] = 1.5
    with pytest.raises(ModelFileError, match="yaw_background"):
        seat_model_from_dict(data)


def test_the_vectorised_yaw_cross_validation_equals_fitting_every_fold_and_background_alone() -> None:
    rng = np.random.default_rng(5)
    relative = np.concatenate([math.pi + rng.normal(0.0, 0.08, 20), rng.uniform(-math.pi, math.pi, 3)])
    est = SeatEstimator()
    folds = est._inner_folds(len(relative))
    floors, backgrounds = np.array([0.03, 0.1, 0.3]), np.array([0.0, 0.02, 0.1])
    expected = np.zeros((floors.size, backgrounds.size))
    for held in folds:
        train = np.setdiff1d(np.arange(len(relative)), held)
        for b, background in enumerate(backgrounds):
            mean, variance = _yaw_under_background(relative[train], float(background))
            for f, floor in enumerate(floors):
                expected[f, b] += _yaw_log_pdf(relative[held], mean, max(variance, floor**2), float(background)).sum()
    np.testing.assert_allclose(_yaw_cv_totals(relative, folds, floors, backgrounds), expected, rtol=1e-10)


def test_a_classs_non_symmetric_types_share_one_yaw_floor_and_background_and_symmetric_types_choose_alone() -> None:
    # Two cutlery types' relative yaws: knives tight, spoons tight but one laid the other way round.
    rng = np.random.default_rng(2)
    knives = math.pi + rng.normal(0.0, 0.05, 12)
    spoons = np.concatenate([math.pi + rng.normal(0.0, 0.05, 8), [0.0]])
    names, class_of = ["KnifeTable", "PlateClassic28", "SpoonSoup"], ["cutlery", "dishes", "cutlery"]
    assert _yaw_pools(names, class_of, [False, True, False]) == {"class:cutlery": [0, 2], "type:PlateClassic28": [1]}
    assert _yaw_pools(names, class_of, None) == {"class:cutlery": [0, 2], "class:dishes": [1]}
    est = SeatEstimator()
    floors, backgrounds = np.array(sorted(est.yaw_floors)), np.array(sorted(est.yaw_backgrounds))
    pooled = est._choose_yaw([knives, spoons])
    # By hand: the (floor, background) of the summed inner-CV table of both types, each type its own mean.
    totals = sum(_yaw_cv_totals(x, est._inner_folds(len(x)), floors, backgrounds) for x in (knives, spoons))
    f, b = divmod(int(np.argmax(totals)), backgrounds.size)
    for x, (mean, variance, floor, background) in zip((knives, spoons), pooled, strict=True):
        assert (floor, background) == (floors[f], backgrounds[b])
        own_mean, own_variance = _yaw_under_background(x, float(backgrounds[b]))
        assert mean == own_mean
        assert variance == max(own_variance, floors[f] ** 2)
    # The knives alone (no reversed item among them) would choose a smaller background than the pool.
    ((_, _, _, alone),) = est._choose_yaw([knives])
    assert alone < pooled[0][3]
    # Through the fit: the knives and spoons of a generated group share their background.
    demos = generate_demonstrations(
        GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), human_shift=0.0, position_sigma=0.01)
    )
    rows, _report = parse_demonstrations(demos.to_csv_text().encode(), "generated")
    model = fit_model(rows, FitConfig(method="place_settings", n_jobs=1))
    (group,) = model.groups.values()
    assert group.seats is not None
    cutlery = [o for o in group.seats.offsets.values() if o.object_class == "cutlery"]
    assert len(cutlery) >= 2
    assert len({o.yaw_background for o in cutlery}) == 1


def _settings_with_shifts(setting_shift: float) -> tuple:  # type: ignore[type-arg]
    """Two seats, 16 episodes; each setting (plate, knife, spoon, glass) moved as a whole by N(0, setting_shift)."""
    rng = np.random.default_rng(3)
    seats = [
        SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0),
        SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0),
    ]
    layout = {
        "PlateClassic28": (0.14, 0.0),
        "KnifeTable": (0.12, -0.17),
        "SpoonSoup": (0.12, 0.17),
        "GlassRound": (0.3, -0.2),
    }
    xy, yaw, types, episodes = [], [], [], []
    for e in range(16):
        for seat in seats:
            shift = rng.normal(0.0, setting_shift, 2) if setting_shift > 0 else np.zeros(2)
            for otype, (forward, left) in layout.items():
                noise = rng.normal(0.0, 0.004, 2)
                xy.append(seat.to_map(forward + shift[0] + noise[0], left + shift[1] + noise[1]))
                yaw.append(seat.facing)
                types.append(otype)
                episodes.append(f"e{e}")
    return np.array(xy), np.array(yaw), types, episodes


def test_how_the_next_object_follows_its_setting_is_chosen_by_inner_cross_validation() -> None:
    # The parametric shift alone (the setting kernel competes with it by default; tested below).
    parametric = SeatEstimator(neighbour_bandwidths=())
    still = parametric.fit(*_settings_with_shifts(0.0)[:3], table=TABLE, episodes=_settings_with_shifts(0.0)[3])
    assert still.neighbour_bandwidth_ is None
    still_prior = still.shift_prior_
    moving = parametric.fit(*_settings_with_shifts(0.04)[:3], table=TABLE, episodes=_settings_with_shifts(0.04)[3])
    # Settings that never move as a whole: the placed items' residuals are noise, so they should barely count.
    # Settings moved by 4 cm at 4 mm noise: the next object should follow the placed items nearly all the way.
    # (Each inner fold's seats are fitted on its own items, whose origins along the edge scatter by a few mm, so
    # the still settings' residuals are not pure noise: their prior is large, not necessarily the largest.)
    assert still_prior > moving.shift_prior_
    assert moving.shift_prior_ == min(SHIFT_PRIORS)
    assert still_prior >= 1.0
    model = moving.model()
    assert model is not None and (model.shift_prior, model.shift_reach) == (moving.shift_prior_, moving.shift_reach_)
    # Saved and read back, including an infinite reach (JSON null).
    infinite = dataclasses.replace(model, shift_reach=math.inf)
    data = seat_model_to_dict(infinite)
    assert data["shift_reach"] is None
    assert seat_model_from_dict(json.loads(json.dumps(data))).same_as(infinite)
    # Files written before the choice read with the old constants.
    del data["shift_prior"], data["shift_reach"]
    old = seat_model_from_dict(data)
    assert (old.shift_prior, old.shift_reach) == (DEFAULT_SHIFT_PRIOR, DEFAULT_SHIFT_REACH)
    data["shift_prior"] = -1.0
    with pytest.raises(ModelFileError, match="shift_prior"):
        seat_model_from_dict(data)


def test_heavy_tailed_placements_widen_the_seat_spreads_by_the_inner_cross_validation() -> None:
    xy, yaw, types, episodes = _settings_with_shifts(0.0)
    rng = np.random.default_rng(5)
    heavy = xy.copy()
    # One item in five is put down 3 cm off at random (heavier tails than one Gaussian per seat).
    strays = rng.random(len(xy)) < 0.2
    heavy[strays] += rng.normal(0.0, 0.03, (int(strays.sum()), 2))
    kw = {"spread_floors": (0.001,), "class_pseudo_count": 0.0}
    gaussian = SeatEstimator(**kw).fit(xy, yaw, types, table=TABLE, episodes=episodes)  # type: ignore[arg-type]
    tailed = SeatEstimator(**kw).fit(heavy, yaw, types, table=TABLE, episodes=episodes)  # type: ignore[arg-type]
    # (Gaussian placements may be widened a little too: spreads fitted on the items scatter less than new ones.)
    assert sum(tailed.spread_scales_) > sum(gaussian.spread_scales_)
    assert min(tailed.spread_scales_) >= 1.5
    # The scales are in the fitted spreads: the forward variance times the first, the left one times the second.
    unscaled = SeatEstimator(spread_scales=(1.0,), **kw).fit(heavy, yaw, types, table=TABLE, episodes=episodes)  # type: ignore[arg-type]
    root = np.sqrt(np.array(tailed.spread_scales_))
    for t, offset in tailed.offsets_.items():
        assert np.allclose(offset.covariance, unscaled.offsets_[t].covariance * np.outer(root, root))


def test_the_seat_spread_factor_and_the_axis_scales_by_hand() -> None:
    # Two seats, one type; seat 0's two items lie 1 and 3 sigma off (d^2/2 = 0.5 and 4.5), seat 1's one at 0.
    own = np.array([[0.1, 0.0], [0.0, 0.3], [0.5, 0.5]])
    per_seat = np.array([[[0.0, 0.0], [0.5, 0.5]]])
    seat_cov = np.broadcast_to(np.eye(2) * 0.01, (1, 2, 2, 2))
    factors = _seat_factors(
        own, np.zeros(3, dtype=np.int64), np.array([0, 0, 1]), per_seat, seat_cov, 2, [math.inf, 2.0]
    )
    assert factors[0].tolist() == [1.0, 1.0]
    assert factors[1] == pytest.approx([(0.5 + 4.5 + 2.0) / (2 + 2.0), (0.0 + 2.0) / (1 + 2.0)])
    # The axis scales multiply the forward and the left variance, and the covariance by the root of both.
    cov = np.array([[4.0, 1.0], [1.0, 9.0]])
    np.testing.assert_allclose(_axis_scaled(cov, (2.0, 0.5)), [[8.0, 1.0], [1.0, 4.5]], rtol=1e-12)


def test_placements_spread_along_the_edge_widen_the_left_axis_and_a_scattered_seat_keeps_its_own_factor() -> None:
    xy, yaw, types, episodes = _settings_with_shifts(0.0)
    rng = np.random.default_rng(8)
    frames = [
        SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0),
        SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0),
    ]
    moved = xy.copy()
    for i, (x, y) in enumerate(xy):
        seat = min(frames, key=lambda s: math.hypot(x - s.x, y - s.y))
        forward, left = seat.to_seat(x, y)
        # One item in four is put down up to 12 cm along the edge; seat x_min's twice as far.
        far = 2.0 if seat.side == "x_min" else 1.0
        if rng.random() < 0.25:
            left += far * rng.uniform(-0.12, 0.12)
        moved[i] = seat.to_map(forward, left)
    est = SeatEstimator(class_pseudo_count=0.0).fit(moved, yaw, types, table=TABLE, episodes=episodes)
    forward_scale, left_scale = est.spread_scales_
    assert left_scale > forward_scale
    assert math.isfinite(est.seat_spread_pseudo_count_)
    model = est.model()
    assert model is not None
    wide = next(s for s, seat in enumerate(model.seats) if seat.side == "x_min")
    narrow = next(s for s, seat in enumerate(model.seats) if seat.side == "x_max")
    plate = model.offsets["PlateClassic28"]
    assert plate.seat_covariances is not None
    assert plate.seat_covariances[wide][1, 1] > plate.seat_covariances[narrow][1, 1]
    # A fixed floor keeps the old isotropic spreads: no scales, no seat factors.
    fixed = SeatEstimator(min_spread=0.02).fit(moved, yaw, types, table=TABLE, episodes=episodes)
    assert fixed.spread_scales_ == (1.0, 1.0) and fixed.seat_spread_pseudo_count_ == math.inf


def test_the_setting_kernel_by_hand() -> None:
    # Two training items, one placed type. The placed item's residual equals the second item's mate's: weights
    # exp(-0.1^2 / (2 * 0.05^2)) = e^-2 and 1.
    residuals = np.array([[0.0, 0.0], [0.1, 0.0]])
    mates = np.array([[[0.0, 0.0]], [[0.1, 0.0]]])
    shift = kernel_shift(residuals, mates, np.array([[0.1, 0.0]]), 0.05)
    assert shift == pytest.approx([0.1 / (math.exp(-2.0) + 1.0), 0.0], abs=1e-12)
    # A missing mate (NaN) is charged the radius: weights exp(-0.35^2 / (2 * 0.1^2)) and 1.
    shift = kernel_shift(
        np.array([[0.0, 0.2], [0.0, -0.1]]), np.array([[[np.nan, np.nan]], [[0.0, 0.0]]]), np.zeros((1, 2)), 0.1
    )
    w = math.exp(-(0.35**2) / (2 * 0.1**2))
    assert shift == pytest.approx([0.0, (0.2 * w - 0.1) / (w + 1.0)], abs=1e-12)
    # Several bandwidths give one shift each; a huge one is the plain mean; no training item, no shift.
    both = kernel_shift(residuals, mates, np.array([[0.1, 0.0]]), np.array([0.05, 1e6]))
    assert both.shape == (2, 2) and both[1] == pytest.approx([0.05, 0.0])
    assert kernel_shift(np.zeros((0, 2)), np.zeros((0, 1, 2)), np.zeros((1, 2)), 0.05).tolist() == [0.0, 0.0]


def test_the_setting_kernels_slope_by_hand() -> None:
    # A huge bandwidth weighs both training items alike: the plain answer is their mean residual (0.05, 0); their
    # knives' mean residual is (0.05, 0), the placed knife lies at (0.1, 0), 0.05 beyond: slope b adds b * 0.05.
    residuals = np.array([[0.0, 0.0], [0.1, 0.0]])
    mates = np.array([[[0.0, 0.0]], [[0.1, 0.0]]])
    placed = np.array([[0.1, 0.0]])
    for slope, forward in ((0.0, 0.05), (0.5, 0.075), (1.0, 0.1)):
        assert kernel_shift(residuals, mates, placed, 1e6, slope=slope) == pytest.approx([forward, 0.0], abs=1e-9)
    # Only items with a mate of the placed type make its mean: (0, 0) here, so the gap is the placed (0, 0.05).
    lonely = kernel_shift(
        np.array([[0.0, 0.2], [0.0, -0.1]]), np.array([[[np.nan, np.nan]], [[0.0, 0.0]]]), np.array([[0.0, 0.05]]), 1e6
    )
    sloped = kernel_shift(
        np.array([[0.0, 0.2], [0.0, -0.1]]),
        np.array([[[np.nan, np.nan]], [[0.0, 0.0]]]),
        np.array([[0.0, 0.05]]),
        1e6,
        slope=1.0,
    )
    assert sloped - lonely == pytest.approx([0.0, 0.05], abs=1e-9)
    # Two placed types: the gaps (0.02, 0) and (0, 0.04) are averaged.
    two = kernel_shift(np.zeros((1, 2)), np.zeros((1, 2, 2)), np.array([[0.02, 0.0], [0.0, 0.04]]), 0.05, slope=1.0)
    assert two == pytest.approx([0.01, 0.02], abs=1e-12)
    # A placed item far from every setting moves the answer by at most one bandwidth: the nearest item (0.1, 0)
    # takes all the weight, its knife is 9.9 m short of the placed one, and the gap is cut to 0.05.
    far = kernel_shift(residuals, mates, np.array([[10.0, 0.0]]), 0.05, slope=1.0)
    assert far == pytest.approx([0.1 + 0.05, 0.0], abs=1e-12)
    # Settings moved as a whole (every item of a setting has the same residual): at slope 1 the answer is the
    # placed item's residual, whatever the bandwidth weighs.
    rng = np.random.default_rng(4)
    moved = rng.normal(0.0, 0.03, (20, 2))
    query = np.array([[0.013, -0.021]])
    rigid = kernel_shift(moved, moved[:, None, :], query, np.array([0.01, 0.03, 0.1]), slope=1.0)
    np.testing.assert_allclose(rigid, np.repeat(query, 3, axis=0), atol=1e-12)


def test_the_kernel_slope_is_chosen_by_inner_cross_validation_where_settings_also_move_as_a_whole() -> None:
    # Mirrored settings need the kernel (which side the glass goes); settings moved by 3 cm as a whole need its
    # slope: the kernel's neighbours are other settings, moved differently.
    xy, yaw, types, episodes, _frames = _mirrored_settings(0.03)
    est = SeatEstimator().fit(xy, yaw, types, table=TABLE, episodes=episodes)
    assert est.neighbour_bandwidth_ is not None
    assert est.neighbour_slope_ >= 0.5
    flat = SeatEstimator(neighbour_slopes=(0.0,)).fit(xy, yaw, types, table=TABLE, episodes=episodes)
    assert flat.neighbour_slope_ == 0.0
    # Without the kernel's neighbours to move from, the slope is 0.
    parametric = SeatEstimator(neighbour_bandwidths=()).fit(xy, yaw, types, table=TABLE, episodes=episodes)
    assert parametric.neighbour_bandwidth_ is None and parametric.neighbour_slope_ == 0.0
    # Saved and read back; a file without it reads as 0; a slope outside [0, 1] is refused, naming the field.
    model = est.model()
    assert model is not None and model.neighbour_slope == est.neighbour_slope_
    data = json.loads(json.dumps(seat_model_to_dict(model)))
    assert data["neighbour_slope"] == est.neighbour_slope_
    assert seat_model_from_dict(data).same_as(model)
    assert not seat_model_from_dict(data).same_as(dataclasses.replace(model, neighbour_slope=0.0))
    del data["neighbour_slope"]
    assert seat_model_from_dict(data).neighbour_slope == 0.0
    data["neighbour_slope"] = 1.5
    with pytest.raises(ModelFileError, match="neighbour_slope"):
        seat_model_from_dict(data)
    # Settings that do not move as a whole keep the kernel's plain answer.
    xy, yaw, types, episodes, _frames = _mirrored_settings(0.0)
    assert SeatEstimator().fit(xy, yaw, types, table=TABLE, episodes=episodes).neighbour_slope_ == 0.0


def test_the_next_object_answer_follows_the_kernel_slope() -> None:
    xy, yaw, types, episodes, _frames = _mirrored_settings(0.03)
    header = "kitchen_name,human_name,context,object-type,from-location,from-x,from-y,from-orient,to-location,"
    header += "to-x,to-y,to-orient,arm,table_name,episode"
    lines = [header] + [
        f"K,H,C,{t},Drawer,0,0,0,IslandArea,{float(x)!r},{float(y)!r},{float(a)!r},RIGHT,rectangular_table,{e}"
        for (x, y), a, t, e in zip(xy, yaw, types, episodes, strict=True)
    ]
    rows, _report = parse_demonstrations(("\n".join(lines) + "\n").encode(), "mirrored")
    model = fit_model(rows, FitConfig(method="place_settings", n_jobs=1))
    (key,) = model.groups
    seats = model.groups[key].seats
    assert seats is not None and seats.neighbour_slope > 0.0
    s = next(i for i, seat in enumerate(seats.seats) if seat.side == "x_max")
    frame = seats.seats[s]
    # A right-handed setting moved 4 cm into the table and 3 cm to the left: the glass follows it.
    knife = frame.to_map(0.12 + 0.04, -0.17 + 0.03)
    plate = frame.to_map(0.14 + 0.04, 0.0 + 0.03)
    truth = frame.to_map(0.3 + 0.04, 0.2 + 0.03)

    def error(placements: Placements) -> float:
        answer = placements.costmap(
            "GlassRound",
            kitchen="K",
            human="H",
            table="rectangular_table",
            context="C",
            placed=[("KnifeTable", *knife), ("PlateClassic28", *plate)],
        )
        best = max(answer.components, key=lambda c: c.weight)
        return math.hypot(best.mean[0] - truth[0], best.mean[1] - truth[1])

    sloped = error(Placements(model))
    group = dataclasses.replace(model.groups[key], seats=dataclasses.replace(seats, neighbour_slope=0.0))
    flat = error(Placements(dataclasses.replace(model, groups={**model.groups, key: group})))
    assert sloped < 0.015 < flat


def _mirrored_settings(setting_shift: float = 0.0) -> tuple:  # type: ignore[type-arg]
    """Two seats, 24 episodes; a left-handed setting (every third) mirrors the knife and the glass.

    Where the knife lies says which side the glass goes: the opposite of where a shift of the setting by the
    knife's residual would put it. With ``setting_shift``, each setting is also moved as a whole by
    N(0, setting_shift) along both axes.
    """
    rng = np.random.default_rng(11)
    seats = [
        SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0),
        SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0),
    ]
    xy, yaw, types, episodes = [], [], [], []
    for e in range(24):
        side = -1.0 if e % 3 == 0 else 1.0
        layout = {"PlateClassic28": (0.14, 0.0), "KnifeTable": (0.12, -0.17 * side), "GlassRound": (0.3, 0.2 * side)}
        for seat in seats:
            moved = rng.normal(0.0, setting_shift, 2) if setting_shift > 0 else np.zeros(2)
            for otype, (forward, left) in layout.items():
                noise = rng.normal(0.0, 0.004, 2)
                xy.append(seat.to_map(forward + moved[0] + noise[0], left + moved[1] + noise[1]))
                yaw.append(seat.facing)
                types.append(otype)
                episodes.append(f"e{e}")
    return np.array(xy), np.array(yaw), types, episodes, seats


def test_the_setting_kernel_is_chosen_where_the_layout_is_no_shift_and_survives_saving() -> None:
    xy, yaw, types, episodes, _frames = _mirrored_settings()
    est = SeatEstimator().fit(xy, yaw, types, table=TABLE, episodes=episodes)
    assert est.neighbour_bandwidth_ in NEIGHBOUR_BANDWIDTHS
    model = est.model()
    assert model is not None and model.neighbour_bandwidth == est.neighbour_bandwidth_
    glass = model.offsets["GlassRound"]
    assert glass.residuals is not None and glass.mates is not None
    assert glass.residuals.shape == (48, 2) and glass.mates.shape == (48, 3)
    names = list(model.offsets)
    # Every glass has its episode's knife and plate as mates, none of its own type.
    assert (glass.mates[:, names.index("GlassRound")] == -1).all()
    assert (glass.mates[:, names.index("KnifeTable")] >= 0).all()
    # A left-handed knife placed: the kernel puts the glass on the left-handed side, within 1 cm.
    knife = model.offsets["KnifeTable"]
    assert knife.residuals is not None
    s = next(i for i, seat in enumerate(model.seats) if seat.side == "x_max")
    left_knife = np.array([[0.12, 0.17]]) - knife.per_seat[s]
    own = glass.mates[:, names.index("KnifeTable")]
    shift = kernel_shift(
        glass.residuals,
        knife.residuals[own][:, None, :],
        left_knife,
        model.neighbour_bandwidth,
        slope=model.neighbour_slope,
    )
    forward, left = glass.per_seat[s] + shift
    assert math.hypot(forward - 0.3, left - (-0.2)) < 0.01
    # Saved and read back exactly; a mate that is no training item is refused, naming the field.
    data = json.loads(json.dumps(seat_model_to_dict(model)))
    assert seat_model_from_dict(data).same_as(model)
    data["offsets"]["GlassRound"]["mates"][0][0] = 999
    with pytest.raises(ModelFileError, match="mate"):
        seat_model_from_dict(data)
    # A file written before the kernel reads with the parametric shift.
    old = json.loads(json.dumps(seat_model_to_dict(model)))
    del old["neighbour_bandwidth"]
    for o in old["offsets"].values():
        del o["residuals"], o["mates"]
    legacy = seat_model_from_dict(old)
    assert legacy.neighbour_bandwidth is None and legacy.offsets["GlassRound"].residuals is None


def test_an_inner_fold_does_not_see_its_held_out_items() -> None:
    xy, yaw, types, episodes = _settings_with_shifts(0.02)
    est = SeatEstimator()
    est.fit(xy, yaw, types, table=TABLE, episodes=episodes)
    pts = xy
    names = sorted(set(types))
    t_idx = np.array([names.index(t) for t in types])
    class_of = [est.offsets_[t].object_class for t in names]
    anchor = names.index(est.anchor_)
    eps = np.asarray(episodes)
    best = est._fit_k(pts, t_idx, class_of, anchor, 2, [], TABLE)
    assert best is not None
    folds = est._fold_states(best, pts, t_idx, class_of, anchor, eps, TABLE)
    assert len(folds) == 3
    # Move the items the first fold holds out far away: that fold's seats stay exactly as they were.
    moved = pts.copy()
    moved[folds[0].held] += 0.3
    again = est._fold_states(best, moved, t_idx, class_of, anchor, eps, TABLE)
    assert np.array_equal(again[0].state.origins, folds[0].state.origins)
    assert np.array_equal(again[0].state.labels, folds[0].state.labels)
    assert not np.array_equal(again[1].state.origins, folds[1].state.origins)  # the others did use them
