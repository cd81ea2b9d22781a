"""The query's fast paths give, bit for bit, the answers of the plain one-array forms they replace.

``shared_answer``'s setting kernel runs over rows prepared once (:class:`SharedRows`), in plain floats for
few rows; ``exclude_blocked`` tries a few core points in floats before the vectorised core test. The
references below are the earlier forms, kept here only to compare against.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence

import numpy as np
import numpy.typing as npt
import pytest

import costmap_learning.query.footprints as footprints_module
import costmap_learning.query.settings as settings_module
from costmap_learning.errors import CostmapLearningError
from costmap_learning.geometry import TableFrame
from costmap_learning.model.records import PlacementModel
from costmap_learning.objects import ObjectCatalogue
from costmap_learning.query import Placements
from costmap_learning.query.answer import Box, Component, CostmapAnswer, Orientation, Step
from costmap_learning.query.footprints import FootprintExclusion, PlacedFootprint, exclude_blocked
from costmap_learning.query.settings import PlacedInSeat, SharedRows, _shared_kernel

CATALOGUE = ObjectCatalogue()


def _reference_kernel(
    kernel: tuple[tuple[str, ...], npt.NDArray[np.float64]],
    placed: Sequence[PlacedInSeat],
    bandwidth: float,
    radius: float = settings_module.NEIGHBOUR_RADIUS,
) -> npt.NDArray[np.float64] | None:
    """The setting kernel's row weights in one array (n, placed), as before the prepared rows."""
    types, mates = kernel
    index = {t: u for u, t in enumerate(types)}
    found = [(index[p.object_type], p.x, p.y) for p in placed if p.object_type in index]
    if not found or mates.shape[0] == 0:
        return None
    found.sort()
    u = np.array([f[0] for f in found], dtype=np.intp)
    xy = np.array([(f[1], f[2]) for f in found], dtype=np.float64)
    d2 = ((mates[:, u, :] - xy[None, :, :]) ** 2).sum(axis=2)
    d2 = np.where(np.isnan(d2), radius * radius, d2)
    starts = np.flatnonzero(np.r_[True, u[1:] != u[:-1]])
    total = np.minimum.reduceat(d2, starts, axis=1).sum(axis=1)
    logs = -total / (2.0 * bandwidth * bandwidth)
    return np.asarray(np.exp(logs - logs.max()), dtype=np.float64)


def _mates_of(rows: SharedRows) -> npt.NDArray[np.float64]:
    """The (n, U, 2) mates array that ``rows`` was prepared from."""
    return np.stack([np.stack(rows.mate_x, axis=1), np.stack(rows.mate_y, axis=1)], axis=2)


def _random_kernel(
    rng: np.random.Generator, n: int, n_types: int
) -> tuple[tuple[str, ...], npt.NDArray[np.float64], list[PlacedInSeat]]:
    types = tuple(f"T{u}" for u in range(n_types))
    mates = rng.normal(0.0, 0.2, (n, n_types, 2))
    mates[rng.random((n, n_types)) < 0.3] = np.nan
    placed = [
        PlacedInSeat(str(rng.choice([*types, "Other"])), 0, float(rng.normal(0, 0.2)), float(rng.normal(0, 0.2)))
        for _ in range(int(rng.integers(1, 12)))
    ]
    return types, mates, placed


@pytest.mark.parametrize("n", [1, 7, 28, settings_module.FEW_ROWS, settings_module.FEW_ROWS + 1, 150])
def test_the_shared_kernel_over_prepared_rows_equals_the_one_array_form_bit_for_bit(
    n: int, rng: np.random.Generator
) -> None:
    # Few and many rows (floats or numpy), one to nine placed types (the sum over eight or more is
    # numpy's pairwise one), several placed objects of one type (the nearest counts), missing mates.
    for _ in range(60):
        types, mates, placed = _random_kernel(rng, n, int(rng.integers(1, 10)))
        rows = SharedRows.of(np.zeros((n, 2)), np.zeros(n, dtype=np.int64), (types, mates))
        bandwidth = float(rng.uniform(0.02, 0.3))
        expected = _reference_kernel((types, mates), placed, bandwidth)
        got = _shared_kernel(rows, placed, bandwidth)
        if expected is None:
            assert got is None
        else:
            assert got is not None and got.tobytes() == expected.tobytes()


@pytest.mark.parametrize("n_types", [1, 2, 3, 4, 5, 6, 7])
def test_the_kernel_over_distinct_placed_types_sums_them_as_the_one_array_form(
    n_types: int, rng: np.random.Generator
) -> None:
    # One placed object of each of 1 to 7 types: summed up to three types a pass over the rows (chunks of
    # 3, 2 and 1), rows without a mate of a chunk's type redone one term at a time.
    for _ in range(40):
        n = int(rng.integers(1, settings_module.FEW_ROWS + 1))
        types, mates, _ = _random_kernel(rng, n, 7)
        chosen = rng.permutation(7)[:n_types]
        placed = [
            PlacedInSeat(types[u], 0, float(rng.normal(0, 0.2)), float(rng.normal(0, 0.2))) for u in chosen.tolist()
        ]
        rows = SharedRows.of(np.zeros((n, 2)), np.zeros(n, dtype=np.int64), (types, mates))
        bandwidth = float(rng.uniform(0.02, 0.3))
        expected = _reference_kernel((types, mates), placed, bandwidth)
        got = _shared_kernel(rows, placed, bandwidth)
        assert expected is not None and got is not None and got.tobytes() == expected.tobytes()
        found = sorted((rows.index[p.object_type], p.x, p.y) for p in placed)
        r2 = settings_module.NEIGHBOUR_RADIUS**2
        by_type = settings_module._nearest_totals(rows.mate_columns, found, r2)
        assert settings_module._distinct_totals(rows.mate_columns, found, r2) == by_type


def _reference_exclude_blocked(answer: CostmapAnswer, exclusion: FootprintExclusion) -> CostmapAnswer:
    """``exclude_blocked`` with every blocked mean's whole core tested at once, as before the probes."""
    original = footprints_module._core_has_a_free_probe
    footprints_module._core_has_a_free_probe = lambda component, exclusion: False  # type: ignore[assignment]
    try:
        return exclude_blocked(answer, exclusion)
    finally:
        footprints_module._core_has_a_free_probe = original


def _outcome(fn: object, *args: object) -> object:
    try:
        answer = fn(*args)  # type: ignore[operator]
    except CostmapLearningError as error:
        return f"{type(error).__name__}: {error}"
    assert isinstance(answer, CostmapAnswer)
    return (answer.components, answer.dropped)


def test_probing_a_few_core_points_first_drops_the_same_components(rng: np.random.Generator) -> None:
    # Placed plates, cups and milk around components of every size, so that means are covered and cores
    # are free, partly blocked or wholly blocked; with and without a table edge nearby.
    types = ["PlateClassic28", "Cup", "BaerenMarkeFrischeAlpenmilch38", "KnifeTable"]
    outcomes = set()
    for trial in range(300):
        requested = str(rng.choice(types))
        components = []
        for j in range(int(rng.integers(1, 4))):
            mean = (float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.3, 0.3)))
            a = rng.normal(0.0, float(rng.choice([0.005, 0.02, 0.05])), (2, 2))
            cov = a @ a.T + 1e-6 * np.eye(2)
            covariance = ((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1])))
            box = Box(mean[0] - 0.1, mean[1] - 0.1, 0.2, 0.2)
            yaw = Orientation(float(rng.uniform(-3, 3)), 0.1)
            components.append(Component(j, mean, covariance, 1.0 / 3, box, yaw))
        placed = []
        for c in components:
            for _ in range(int(rng.integers(0, 4))):
                t = str(rng.choice(types))
                x, y = (float(v) for v in np.asarray(c.mean) + rng.normal(0.0, 0.04, 2))
                placed.append(PlacedFootprint(t, CATALOGUE.get(t).footprint, x, y, float(rng.uniform(-3, 3))))
        answer = CostmapAnswer(requested, ("K", "H", "T", "C"), Step.ALL, tuple(components))
        table = None
        if trial % 2:
            table = TableFrame.from_bounds("t", -0.35, 0.35, -0.35, 0.35)
        exclusion = FootprintExclusion(requested, CATALOGUE.get(requested).footprint, tuple(placed), table)
        got = _outcome(exclude_blocked, answer, exclusion)
        assert got == _outcome(_reference_exclude_blocked, answer, exclusion)
        outcomes.add("error" if isinstance(got, str) else len(got[1]) > 0)  # type: ignore[index]
    assert outcomes == {"error", True, False}  # every kind of outcome was compared


def _queries(model: PlacementModel, rng: np.random.Generator, n: int) -> Iterator[tuple[dict[str, object], str]]:
    """Random requests: some placed objects near components, some on the requested type's means."""
    for key in sorted(model.groups):
        group = model.groups[key]
        types = sorted(group.items)
        for _ in range(n):
            requested = str(rng.choice(types))
            placed = []
            for _ in range(int(rng.choice([0, 1, 2, 3, 3, 4, 5, 7]))):
                t = str(rng.choice(types))
                means = group.items[t].destination.means
                x, y = (float(v) for v in means[rng.integers(len(means))] + rng.normal(0.0, 0.03, 2))
                placed.append((t, x, y))
            if rng.random() < 0.4:
                means = group.items[requested].destination.means
                x, y = (float(v) for v in means[rng.integers(len(means))])
                placed.append((str(rng.choice(types)), x, y))
            names = dict(zip(("kitchen", "human", "table", "context"), key, strict=True))
            yield {**names, "placed": placed, "equal_weights": bool(rng.random() < 0.2)}, requested


@pytest.mark.parametrize("data", ["real", "bundled"])
def test_placements_answer_as_with_the_one_array_forms(
    data: str, request: pytest.FixtureRequest, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    model = request.getfixturevalue(f"{data}_model")
    queries = list(_queries(model, rng, 150))
    probed = []
    probe = footprints_module._core_has_a_free_probe

    def counted(component: Component, exclusion: FootprintExclusion) -> bool:
        probed.append(probe(component, exclusion))
        return probed[-1]

    monkeypatch.setattr(footprints_module, "_core_has_a_free_probe", counted)
    fast = Placements(model)
    answers = [_outcome(lambda r, q: fast.costmap(r, **q), requested, q) for q, requested in queries]
    assert True in probed  # blocked means whose cores had a free point: the probes' shortcut was taken

    def reference_kernel(
        rows: SharedRows, placed: Sequence[PlacedInSeat], bandwidth: float, radius: float = 0.35
    ) -> npt.NDArray[np.float64] | None:
        return _reference_kernel((rows.types, _mates_of(rows)), placed, bandwidth, radius)

    monkeypatch.setattr(settings_module, "_shared_kernel", reference_kernel)
    monkeypatch.setattr(footprints_module, "_core_has_a_free_probe", lambda component, exclusion: False)
    slow = Placements(model)
    expected = [_outcome(lambda r, q: slow.costmap(r, **q), requested, q) for q, requested in queries]
    assert answers == expected


def test_prepared_rows_hold_the_mates_they_were_made_from(rng: np.random.Generator) -> None:
    types, mates, _ = _random_kernel(rng, 9, 3)
    rows = SharedRows.of(rng.normal(size=(9, 2)), np.arange(9) % 2, (types, mates))
    np.testing.assert_array_equal(_mates_of(rows), mates)
    assert rows.size == 2 and [m.tolist() for m in rows.masks] == [[j % 2 == k for j in range(9)] for k in (0, 1)]
    for u in range(3):
        assert [pair is None for pair in rows.mate_pairs[u]] == np.isnan(mates[:, u]).any(axis=1).tolist()
    assert dataclasses.replace(rows, types=()).has_mates is False
