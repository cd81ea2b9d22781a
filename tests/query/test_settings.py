"""Next-object answers from seats (the place_settings method): started settings, empty seats, shared items."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.generator import (
    SETTING_TYPES,
    GeneratedDemonstrations,
    GeneratorConfig,
    Seat,
    expected_setting,
    generate_demonstrations,
)
from costmap_learning.errors import NoFreePlacementError, QueryError
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.seats import SIDES, SeatEstimator, SeatFrame, kernel_shift
from costmap_learning.query import Placements, Step
from costmap_learning.query.answer import Box, Component, Orientation
from costmap_learning.query.settings import PlacedInSeat, PreparedSeats, settings_answer
from costmap_learning.query.table_setting import set_table


@pytest.fixture(scope="module")
def generated() -> GeneratedDemonstrations:
    return generate_demonstrations(GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), human_shift=0.0))


@pytest.fixture(scope="module")
def placements(generated: GeneratedDemonstrations, tmp_path_factory: pytest.TempPathFactory) -> Placements:
    path = generated.write_csv(tmp_path_factory.mktemp("settings") / "demos.csv")
    demos, _ = load_demonstrations(path)
    model = fit_model(demos, FitConfig(method="place_settings", n_jobs=1))
    assert all(group.seats is not None for group in model.groups.values())
    return Placements(model)


@pytest.fixture(scope="module")
def seats(generated: GeneratedDemonstrations) -> tuple[Seat, ...]:
    ((_key, truth),) = generated.seats.items()
    return truth


def _at(seat: Seat, otype: str) -> tuple[str, float, float]:
    x, y, _ = expected_setting(seat, otype)
    return (otype, x, y)


def _top(answer):  # type: ignore[no-untyped-def]
    return max(answer.components, key=lambda c: c.weight)


def _distance(mean: tuple[float, float], seat: Seat, otype: str) -> float:
    x, y, _ = expected_setting(seat, otype)
    return math.hypot(mean[0] - x, mean[1] - y)


def test_nothing_placed_gives_a_component_at_every_seat(placements: Placements, seats: tuple[Seat, ...]) -> None:
    answer = placements.costmap("CUP")
    assert answer.step is Step.ALL
    assert len(answer.components) == len(seats) == 3
    for seat in seats:
        assert min(_distance(c.mean, seat, "Cup") for c in answer.components) < 0.03
    assert sum(c.weight for c in answer.components) == pytest.approx(1.0)


def test_the_answer_is_for_the_started_setting(placements: Placements, seats: tuple[Seat, ...]) -> None:
    for seat in seats:
        answer = placements.costmap("SPOON", placed=[_at(seat, "PlateClassic28"), _at(seat, "BowlLarge")])
        assert answer.step is Step.RELATIONAL
        assert _distance(_top(answer).mean, seat, "SpoonSoup") < 0.03
        assert {r.base_type for r in answer.relations} == {"PlateClassic28", "BowlLarge"}


def test_placing_more_never_moves_the_answer_away_from_the_started_setting(
    placements: Placements, seats: tuple[Seat, ...]
) -> None:
    seat, other = seats[0], seats[1]
    order = ["PlateClassic28", "BowlLarge", "KnifeTable", "GlassRound"]
    placed: list[tuple[str, float, float]] = [_at(other, "PlateClassic28")]  # another setting, started earlier
    tops = []
    for otype in order:
        placed.append(_at(seat, otype))
        # Shared items on the table too: they start no setting.
        answer = placements.costmap("CUP", placed=[*placed, ("MILK", -0.9, 1.8)])
        tops.append(_top(answer))
        assert answer.step is Step.RELATIONAL
    assert len({c.index for c in tops}) == 1
    assert all(_distance(c.mean, seat, "Cup") < 0.03 for c in tops)
    assert [c.weight for c in tops] == sorted(c.weight for c in tops)


def test_an_empty_seat_only_when_no_started_setting_lacks_the_type(
    placements: Placements, seats: tuple[Seat, ...]
) -> None:
    a, b, c = seats
    # A has a knife, B has a plate and no knife: B, not the empty C.
    answer = placements.costmap("KNIFE", placed=[_at(a, "KnifeTable"), _at(b, "PlateClassic28")])
    assert answer.step is Step.RELATIONAL
    assert len(answer.components) == 1
    assert _distance(answer.components[0].mean, b, "KnifeTable") < 0.03
    # Both started settings have a knife: now the empty seat C.
    answer = placements.costmap("KNIFE", placed=[_at(a, "KnifeTable"), _at(b, "PlateClassic28"), _at(b, "KnifeTable")])
    assert answer.step is Step.FALLBACK
    assert [round(_distance(comp.mean, c, "KnifeTable"), 2) < 0.03 for comp in answer.components] == [True]
    # Only knives placed: the cut.
    answer = placements.costmap("KNIFE", placed=[_at(a, "KnifeTable")])
    assert answer.step is Step.CUT
    assert len(answer.components) == 2
    with pytest.raises(NoFreePlacementError, match="no free placement left for KnifeTable"):
        placements.costmap("KNIFE", placed=[_at(s, "KnifeTable") for s in seats])


def test_the_started_setting_moves_with_its_placed_items(placements: Placements, seats: tuple[Seat, ...]) -> None:
    seat = seats[0]
    plain = _top(placements.costmap("SPOON", placed=[_at(seat, "PlateClassic28")]))
    # The person put the plate 4 cm off along +y: the spoon follows by w / (w + shift_prior) of it.
    otype, x, y = _at(seat, "PlateClassic28")
    moved = _top(placements.costmap("SPOON", placed=[(otype, x, y + 0.04)]))
    assert moved.index == plain.index
    assert moved.mean[0] == pytest.approx(plain.mean[0], abs=1e-9)
    (group,) = placements.model.groups.values()
    assert group.seats is not None
    px, py = group.seats.mean("PlateClassic28", moved.index)
    sx, sy = group.seats.mean("SpoonSoup", moved.index)
    # The group's own shift prior and reach (chosen by the fit's inner cross-validation).
    reach, prior = group.seats.shift_reach, group.seats.shift_prior
    w = 1.0 if math.isinf(reach) else math.exp(-((px - sx) ** 2 + (py - sy) ** 2) / (2 * reach**2))
    expected = w * 0.04 / (w + prior)
    assert 0.0 < expected < 0.02
    assert moved.mean[1] - plain.mean[1] == pytest.approx(expected, abs=1e-9)
    assert moved.box.y - plain.box.y == pytest.approx(expected, abs=1e-9)


def test_a_seat_can_be_asked_for(placements: Placements, seats: tuple[Seat, ...]) -> None:
    a, b, _ = seats
    full = placements.costmap("PLATE")
    index_b = min(full.components, key=lambda comp: _distance(comp.mean, b, "PlateClassic28")).index
    answer = placements.costmap("PLATE", seat=index_b, placed=[_at(a, "BowlLarge")])
    assert [comp.index for comp in answer.components] == [index_b]
    assert answer.components[0].weight == pytest.approx(1.0)
    answer = placements.costmap("PLATE", seat=index_b)
    assert [comp.index for comp in answer.components] == [index_b]
    with pytest.raises(NoFreePlacementError, match="seat"):
        placements.costmap("PLATE", seat=index_b, placed=[_at(b, "PlateClassic28")])
    with pytest.raises(QueryError, match=r"seat must be an integer in 0\.\.2"):
        placements.costmap("PLATE", seat=7)
    # Shared items are placed relative to the table: the seat plays no part.
    assert placements.costmap("MILK", seat=0) == placements.costmap("MILK")


def test_a_model_without_seats_refuses_a_seat() -> None:
    demos, _ = load_demonstrations(None)
    regularised = Placements(fit_model(demos, FitConfig(method="regularised", n_jobs=1)))
    with pytest.raises(QueryError, match="has no seats: fit the model with method place_settings"):
        regularised.costmap("PLATE", human="ALICE", context="BREAKFAST", seat=0)


def test_shared_items_go_beside_what_is_on_the_table(placements: Placements, seats: tuple[Seat, ...]) -> None:
    answer = placements.costmap("MILK", placed=[_at(seats[0], "PlateClassic28")])
    assert answer.step is Step.RELATIONAL
    (milk,) = answer.components
    with pytest.raises(NoFreePlacementError, match="BaerenMarkeFrischeAlpenmilch38"):
        placements.costmap("MILK", placed=[("MILK", *milk.mean)])


def test_unknown_placed_types_are_ignored(placements: Placements, seats: tuple[Seat, ...]) -> None:
    answer = placements.costmap("SPOON", placed=[_at(seats[0], "PlateClassic28"), ("TEAPOT", -0.9, 1.0)])
    assert [i.object_type for i in answer.ignored] == ["TEAPOT"]
    assert _distance(_top(answer).mean, seats[0], "SpoonSoup") < 0.03


def test_the_demo_sets_one_complete_setting_per_seat(placements: Placements, seats: tuple[Seat, ...]) -> None:
    setting = set_table(placements, seed=1)
    # Each setting item placed belongs to the true seat whose place for its type is nearest (within 15 cm: a
    # pose sampled from a 2-3 cm spread about a mean that follows the setting's placed items), one per seat.
    for otype in SETTING_TYPES:
        nearest = []
        for step in (s for s in setting.steps if s.object_type == otype):
            gaps = [_distance((step.x, step.y), seat, otype) for seat in seats]
            assert min(gaps) < 0.15, (step, gaps)
            nearest.append(int(np.argmin(gaps)))
        assert sorted(nearest) == list(range(len(seats))), (otype, nearest)
    counts = {t: sum(1 for s in setting.steps if s.object_type == t) for t in {s.object_type for s in setting.steps}}
    assert counts == {
        **{t: 3 for t in SETTING_TYPES},
        "JaNougatBits": 1,
        "BaerenMarkeFrischeAlpenmilch38": 1,
        "HohesCOrange": 1,
    }
    assert setting.complete


def test_answers_are_the_same_after_save_and_load(placements: Placements, tmp_path: Path) -> None:
    from costmap_learning.model.persistence import load_model, save_model

    path = save_model(placements.model, tmp_path / "seated.model.json", key=None)
    loaded = load_model(path, key=None)
    assert all(g.seats is not None for g in loaded.groups.values())
    assert loaded.same_as(placements.model)
    again = Placements(loaded)
    placed = [("PLATE", -0.65, 2.2), ("KNIFE", -0.64, 2.35)]
    assert again.costmap("CUP", placed=placed) == placements.costmap("CUP", placed=placed)


def test_inspect_shows_the_seats(placements: Placements) -> None:
    from costmap_learning.adapters.text import inspect_lines

    lines = inspect_lines(placements.model)
    seat_lines = [line for line in lines if line.strip().startswith("seat ")]
    assert len(seat_lines) == 3
    assert any("edge x_max" in line and "facing +3.142 rad" in line for line in seat_lines)


def test_a_shared_item_moves_towards_its_demonstrations_beside_the_placed_objects() -> None:
    from costmap_learning.query.answer import Box, Component, Orientation
    from costmap_learning.query.settings import LOCAL_REACH, PlacedInSeat, shared_answer

    component = Component(0, (0.0, 0.0), ((0.01, 0.0), (0.0, 0.01)), 1.0, Box(-0.3, -0.3, 0.6, 0.6), Orientation(0, 1))
    points = np.array([[0.1, 0.0], [-0.1, 0.0]])
    labels = np.array([0, 0])
    placed = [PlacedInSeat("Cup", 0, 0.15, 0.0)]
    answer = shared_answer("Milk", [component], set(), placed, [0], points=points, labels=labels)
    (moved,) = answer.components
    w = np.exp(-0.5 * np.array([0.05, 0.25]) ** 2 / LOCAL_REACH**2)
    local = (w[0] * 0.1 - w[1] * 0.1) / w.sum()
    assert moved.mean == pytest.approx((local * w.sum() / (w.sum() + 1.0), 0.0))
    assert answer.step is Step.RELATIONAL
    assert shared_answer("Milk", [component], set(), [], [], points=points, labels=labels).components[0].mean == (
        0.0,
        0.0,
    )


def test_the_demo_lays_every_setting_type_the_seats_know(placements: Placements) -> None:
    from costmap_learning.query.vocabulary import Vocabulary

    # A vocabulary without CUP: the demo's setting order no longer names cups, the seats still do.
    only = Vocabulary({"PLATE": ("PlateClassic28",), "MILK": ("BaerenMarkeFrischeAlpenmilch38",)})
    setting = set_table(Placements(placements.model, only), seed=2)
    assert sum(1 for s in setting.steps if s.object_type == "Cup") == 3
    assert sum(1 for s in setting.steps if s.object_type == "BaerenMarkeFrischeAlpenmilch38") == 1


def test_the_table_plot_shows_the_seats(placements: Placements) -> None:
    from costmap_learning.plots.learned import plot_table

    fig = plot_table(placements)
    gids = {a.get_gid() for ax in fig.axes for a in ax.get_children() if a.get_gid()}
    assert {f"seat:Cup:{s}" for s in range(3)} <= gids


def test_a_started_setting_follows_the_setting_kernel_when_the_model_chose_it() -> None:
    # Two seats, 24 episodes; a left-handed setting (every third) mirrors the knife and the glass.
    rng = np.random.default_rng(11)
    frames = [
        SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0),
        SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0),
    ]
    xy, yaw, types, episodes = [], [], [], []
    for e in range(24):
        side = -1.0 if e % 3 == 0 else 1.0
        layout = {"PlateClassic28": (0.14, 0.0), "KnifeTable": (0.12, -0.17 * side), "GlassRound": (0.3, 0.2 * side)}
        for frame in frames:
            for otype, (forward, left) in layout.items():
                noise = rng.normal(0.0, 0.004, 2)
                xy.append(frame.to_map(forward + noise[0], left + noise[1]))
                yaw.append(frame.facing)
                types.append(otype)
                episodes.append(f"e{e}")
    model = SeatEstimator().fit(np.array(xy), np.array(yaw), types, table=TableRect(), episodes=episodes).model()
    assert model is not None and model.neighbour_bandwidth is not None
    prepared = PreparedSeats.of(model, list(model.offsets))
    assert set(prepared.kernel) == set(model.offsets)
    components = [
        Component(s, model.mean("GlassRound", s), ((1e-4, 0.0), (0.0, 1e-4)), 0.5, Box(0, 0, 1, 1), Orientation(0, 1))
        for s in range(model.n_seats)
    ]
    s = next(i for i, seat in enumerate(model.seats) if seat.side == "x_max")
    seat = model.seats[s]
    knife_at = frames[0].to_map(0.12, 0.17)  # left-handed, at the x_max seat
    answer = settings_answer(prepared, "GlassRound", components, [PlacedInSeat("KnifeTable", s, *knife_at)])
    assert answer.step is Step.RELATIONAL and [c.index for c in answer.components] == [s]
    # The answer is the seat's glass moved by the kernel's shift, turned into the map frame.
    residual = np.array([seat.to_seat(*knife_at)]) - model.offsets["KnifeTable"].per_seat[s]
    glass, knife = model.offsets["GlassRound"], model.offsets["KnifeTable"]
    assert glass.mates is not None and glass.residuals is not None and knife.residuals is not None
    mates = knife.residuals[glass.mates[:, list(model.offsets).index("KnifeTable")]][:, None, :]
    forward, left = glass.per_seat[s] + kernel_shift(glass.residuals, mates, residual, model.neighbour_bandwidth)
    assert answer.components[0].mean == pytest.approx(seat.to_map(forward, left), abs=1e-12)
    # ... which is the left-handed glass, within 1 cm, where a shift by the knife's residual would go right.
    assert math.dist(answer.components[0].mean, frames[0].to_map(0.3, -0.2)) < 0.01


def test_a_shared_items_mates_are_the_nearest_rows_of_every_other_type_within_reach() -> None:
    from costmap_learning.query.settings import shared_mates

    points = np.array([[0.0, 0.0], [1.0, 0.0]])
    others = {"Cup": np.array([[0.9, 0.5], [0.1, 0.0], [0.3, 0.0]]), "Bowl": np.array([[2.0, 2.0]])}
    types, mates = shared_mates(points, others, radius=0.35)
    assert types == ("Bowl", "Cup")
    assert mates.shape == (2, 2, 2)
    assert np.isnan(mates[:, 0]).all()  # no bowl within 0.35 m of either row
    assert mates[0, 1].tolist() == [0.1, 0.0]  # the nearest of the cups within reach
    assert np.isnan(mates[1, 1]).all()  # (0.9, 0.5) is 0.51 m from (1, 0)


def test_a_shared_item_follows_the_setting_kernel_when_the_group_chose_it() -> None:
    from costmap_learning.query.settings import shared_answer

    def component(j: int, x: float) -> Component:
        return Component(j, (x, 0.0), ((1e-3, 0.0), (0.0, 1e-3)), 0.5, Box(x - 0.1, -0.1, 0.2, 0.2), Orientation(0, 1))

    components = [component(0, 0.0), component(1, 1.0)]
    # Rows 0-1 of component 0 stood beside a cup at x = 0.1 and 0.3; rows 2-3 of component 1 beside cups at
    # x = 0.8 and 1.2; row 3 had no bowl near it, the others one 0.2 m in front.
    points = np.array([[0.0, 0.0], [0.04, 0.0], [1.0, 0.0], [1.02, 0.0]])
    labels = np.array([0, 0, 1, 1])
    nan = math.nan
    mates = np.array(
        [
            [[0.0, 0.2], [0.1, 0.0]],
            [[0.04, 0.2], [0.3, 0.0]],
            [[1.0, 0.2], [0.8, 0.0]],
            [[nan, nan], [1.2, 0.0]],
        ]
    )
    kernel = (("Bowl", "Cup"), mates)
    h = 0.1
    placed = [PlacedInSeat("Cup", 0, 0.25, 0.0), PlacedInSeat("Cup", 1, 0.85, 0.0)]
    answer = shared_answer(
        "Milk", components, set(), placed, [0, 1], points=points, labels=labels, kernel=kernel, bandwidth=h
    )
    # Each row's distance to the nearest placed cup; no bowl placed, so the bowls do not count.
    d = np.array([0.15, 0.05, 0.05, 0.35])
    w = np.exp(-(d**2) / (2 * h * h))
    w /= w.max()
    assert answer.step is Step.RELATIONAL
    first, second = answer.components
    assert first.mean == pytest.approx(((w[0] * 0.0 + w[1] * 0.04) / (w[0] + w[1]), 0.0))
    assert second.mean == pytest.approx(((w[2] * 1.0 + w[3] * 1.02) / (w[2] + w[3]), 0.0))
    assert first.weight == pytest.approx((w[0] + w[1]) / w.sum())
    assert second.weight == pytest.approx((w[2] + w[3]) / w.sum())
    # A placed bowl counts too: a missing mate is charged the mate radius (0.35 m).
    with_bowl = shared_answer(
        "Milk",
        components,
        set(),
        [*placed, PlacedInSeat("Bowl", 1, 1.0, 0.2)],
        [0, 1, 0],
        points=points,
        labels=labels,
        kernel=kernel,
        bandwidth=h,
    )
    bowl = np.array([math.hypot(1.0, 0.0), math.hypot(0.96, 0.0), 0.0, 0.35])
    w2 = np.exp(-(d**2 + bowl**2) / (2 * h * h))
    assert with_bowl.components[1].mean == pytest.approx(((w2[2] * 1.0 + w2[3] * 1.02) / (w2[2] + w2[3]), 0.0))
    assert with_bowl.components[1].weight == pytest.approx((w2[2] + w2[3]) / w2.sum())
    # Without the group's bandwidth (its inner CV chose the shift), the answer is the nearness rule as before.
    plain = shared_answer("Milk", components, set(), placed, [0, 1], points=points, labels=labels)
    assert plain.components[0].mean != first.mean


def test_placements_give_shared_items_their_mates_only_when_the_model_follows_the_kernel() -> None:
    frames = [
        SeatFrame(-0.515, 1.0, SIDES["x_max"], "x_max", 0, 0.0),
        SeatFrame(-1.32, 2.0, SIDES["x_min"], "x_min", 0, 0.0),
    ]
    rng = np.random.default_rng(3)
    xy, yaw, types, episodes = [], [], [], []
    for e in range(24):
        side = -1.0 if e % 3 == 0 else 1.0
        layout = {"PlateClassic28": (0.14, 0.0), "KnifeTable": (0.12, -0.17 * side), "GlassRound": (0.3, 0.2 * side)}
        for frame in frames:
            for otype, (forward, left) in layout.items():
                noise = rng.normal(0.0, 0.004, 2)
                xy.append(frame.to_map(forward + noise[0], left + noise[1]))
                yaw.append(frame.facing)
                types.append(otype)
                episodes.append(f"e{e}")
    model = SeatEstimator().fit(np.array(xy), np.array(yaw), types, table=TableRect(), episodes=episodes).model()
    assert model is not None and model.neighbour_bandwidth is not None
    points = {t: np.array([p for p, u in zip(xy, types, strict=True) if u == t]) for t in model.offsets}
    points["BaerenMarkeFrischeAlpenmilch38"] = np.array([[-0.9, 1.5], [-0.95, 1.45]])
    prepared = PreparedSeats.of(model, [*model.offsets, "BaerenMarkeFrischeAlpenmilch38"], points)
    assert set(prepared.shared) == {"BaerenMarkeFrischeAlpenmilch38"}
    mate_types, mates = prepared.shared["BaerenMarkeFrischeAlpenmilch38"]
    assert mate_types == tuple(sorted(model.offsets)) and mates.shape == (2, 3, 2)

    shifted = dataclasses.replace(model, neighbour_bandwidth=None)
    assert dict(PreparedSeats.of(shifted, [*model.offsets, "BaerenMarkeFrischeAlpenmilch38"], points).shared) == {}
