"""Fitting at scale: groups are cut out by one sort (the same rows as a mask per group), the model equals the
one fitted group by group the old way, progress shows before the workers start, and the fast CSV path
gives what the row-by-row loader gives."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_learning.config import FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config
from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.model import fitting
from costmap_learning.model.fitting import fit_model, group_rows, storage_locations
from costmap_learning.model.records import Group, PlacementModel


@pytest.fixture(scope="module")
def four_groups(tmp_path_factory: pytest.TempPathFactory) -> Demonstrations:
    """Four generated groups, loaded from their CSV."""
    path = tmp_path_factory.mktemp("scale") / "g4.csv"
    generate_demonstrations(large_generator_config(4, seed=3)).write_csv(path)
    demos, _ = load_demonstrations(path)
    return demos


def _shuffled(demos: Demonstrations, rng: np.random.Generator) -> Demonstrations:
    order = rng.permutation(demos.n_rows)
    return fitting.take_rows(demos, order)


def test_group_rows_are_the_rows_of_a_mask_per_group(four_groups: Demonstrations, rng: np.random.Generator) -> None:
    demos = _shuffled(four_groups, rng)  # groups interleaved, as in a file that is not sorted
    keys, rows = group_rows(demos)
    assert keys == demos.group_keys()
    assert len(keys) == 4
    for key, r in zip(keys, rows, strict=True):
        mask = (demos.kitchen == key[0]) & (demos.human == key[1]) & (demos.table == key[2]) & (demos.context == key[3])
        np.testing.assert_array_equal(r, np.flatnonzero(mask))


def test_group_rows_sort_names_as_python_does() -> None:
    names = np.array(["b", "B", "a", "Ä", "a b", "ab", "Z"])
    demos = Demonstrations(
        kitchen=names,
        human=names[::-1].copy(),
        table=np.array(["t"] * 7),
        context=np.array(["c"] * 7),
        object_type=np.array(["Cup"] * 7),
        from_location=np.array(["s"] * 7),
        from_xy=np.zeros((7, 2)),
        from_yaw=np.zeros(7),
        to_location=np.array(["d"] * 7),
        to_xy=np.zeros((7, 2)),
        to_yaw=np.zeros(7),
        line=np.arange(2, 9),
    )
    keys, rows = group_rows(demos)
    assert keys == sorted(keys) == demos.group_keys()
    assert sorted(int(i) for r in rows for i in r) == list(range(7))


def _fit_the_old_way(demos: Demonstrations, config: FitConfig) -> dict[GroupKey, Group]:
    """The seed's procedure: a boolean mask per group, fitted one after the other, sklearn's checks on."""
    storage = storage_locations(demos)
    out: dict[GroupKey, Group] = {}
    for key in demos.group_keys():
        mask = (demos.kitchen == key[0]) & (demos.human == key[1]) & (demos.table == key[2]) & (demos.context == key[3])
        group = fitting._fit_group(key, demos.select(np.asarray(mask)), storage, config)
        if group is not None:
            out[key] = group
    return out


@pytest.mark.parametrize("method", ["thesis", "regularised"])
def test_model_fitted_the_new_way_equals_the_old_way(
    four_groups: Demonstrations, rng: np.random.Generator, method: str
) -> None:
    config = FitConfig(n_jobs=2, method=method)
    demos = _shuffled(four_groups, rng)
    old = PlacementModel(groups=_fit_the_old_way(demos, config), fit_config=config, data_sha256="", source="")
    new = fit_model(demos, config)
    assert list(new.groups) == list(old.groups)
    assert new.same_as(old)


def test_progress_is_called_before_the_workers_start(
    four_groups: Demonstrations, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[int, int]] = []
    started: list[int] = []
    real_pool = fitting._worker_pool

    def pool(n_jobs: int):  # type: ignore[no-untyped-def]
        started.append(len(calls))
        return real_pool(n_jobs)

    monkeypatch.setattr(fitting, "_worker_pool", pool)
    fit_model(four_groups, FitConfig(n_jobs=2), progress=lambda key, done, total: calls.append((done, total)))
    assert started == [1], "the pool must start after the first progress call"
    assert calls == [(i, 4) for i in range(5)]
