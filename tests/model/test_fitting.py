"""The fitted model on the real data (SPEC 3) and invariants of every fit."""

from __future__ import annotations

import itertools
import logging
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.circular import circular_difference, circular_mean_variance, wrap_angle
from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.errors import DataFileError, NotFittedError
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.costmap import CostmapEstimator
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.records import PlacementModel

ISLAND = (-1.32, -0.515, 0.565, 3.02)


def _only_group(model: PlacementModel):  # type: ignore[no-untyped-def]
    assert len(model.groups) == 1
    return next(iter(model.groups.values()))


def test_storage_location_is_the_only_from_location(real_data: Path, real_model: PlacementModel) -> None:
    demos, _ = load_demonstrations(real_data)
    group = _only_group(real_model)
    for otype, item in group.items.items():
        locations = set(demos.from_location[demos.object_type == otype])
        assert locations == {item.storage_location}


def test_every_destination_is_island_area(real_model: PlacementModel) -> None:
    for item in _only_group(real_model).items.values():
        assert item.destination_location == "IslandArea"


@pytest.fixture(scope="module")
def thesis_model(real_data: Path) -> PlacementModel:
    """The real data fitted by the seed procedure (``method="thesis"``), whose k comes from the silhouette."""
    model, _ = fit_from_file(real_data, Config(fit=FitConfig(method="thesis")))
    return model


def test_destination_component_counts_in_range(thesis_model: PlacementModel) -> None:
    for item in _only_group(thesis_model).items.values():
        assert 2 <= item.destination.n_components <= 9
        scores = item.destination.silhouette
        assert item.destination.n_components == max(scores, key=lambda k: (scores[k], -k))
        assert item.storage.n_components == 1


def test_spoon_yaw_wraps_on_far_side(real_model: PlacementModel) -> None:
    spoon = _only_group(real_model).items["SpoonSoup"].destination
    far = [j for j in range(spoon.n_components) if spoon.means[j, 0] < -1.0]
    near = [j for j in range(spoon.n_components) if spoon.means[j, 0] > -0.8 and spoon.means[j, 1] > 0.9]
    assert far and near
    for j in far:
        assert abs(abs(spoon.orientation_means[j]) - math.pi) < 0.3
        assert spoon.orientation_variances[j] < 0.1
    for j in near:
        assert abs(spoon.orientation_means[j]) < 0.3


def test_relations_complete_and_not_reflexive(real_model: PlacementModel) -> None:
    group = _only_group(real_model)
    types = list(group.items)
    assert set(group.relations) == {(a, b) for a in types for b in types if a != b}
    for (a, b), links in group.relations.items():
        means_a = group.items[a].destination.means
        means_b = group.items[b].destination.means
        assert len(links) == len(means_a)
        for i, j in enumerate(links):
            d = np.linalg.norm(means_b - means_a[i], axis=1)
            assert d[j] == d.min()
    assert any(b == "BaerenMarkeFrischeAlpenmilch38" for _, b in group.relations)


def test_mixture_invariants(real_model: PlacementModel) -> None:
    for item in _only_group(real_model).items.values():
        for params in (item.storage, item.destination):
            assert math.isclose(float(params.weights.sum()), 1.0, rel_tol=1e-9)
            assert np.all(np.linalg.eigvalsh(params.covariances) > 0)
            assert np.all((params.orientation_means > -math.pi) & (params.orientation_means <= math.pi))
            assert np.all(params.orientation_variances > 0)
            assert params.labels.shape == (params.points.shape[0],)


def test_orientation_is_circular_mean_of_assigned_yaws(thesis_model: PlacementModel) -> None:
    spoon = _only_group(thesis_model).items["SpoonSoup"].destination
    for j in range(spoon.n_components):
        mine = spoon.yaws[spoon.labels == j]
        mean, var = circular_mean_variance(mine)
        assert spoon.orientation_means[j] == mean and spoon.orientation_variances[j] == var


def test_same_random_state_same_model(real_data: Path, real_model: PlacementModel) -> None:
    again, _ = fit_from_file(real_data, Config())
    assert again.same_as(real_model)


def test_parallel_fit_equals_serial(bundled_model: PlacementModel) -> None:
    demos, _ = load_demonstrations(None)
    serial = fit_model(demos, FitConfig(n_jobs=1), data_sha256=bundled_model.data_sha256, source=bundled_model.source)
    parallel = fit_model(demos, FitConfig(n_jobs=2), data_sha256=bundled_model.data_sha256, source=bundled_model.source)
    assert serial.groups.keys() == parallel.groups.keys()
    assert all(serial.groups[k].same_as(parallel.groups[k]) for k in serial.groups)


def test_bundled_data_shape(bundled_model: PlacementModel) -> None:
    keys = list(bundled_model.groups)
    assert len({k[1] for k in keys}) >= 2 and len({k[3] for k in keys}) >= 2
    for group in bundled_model.groups.values():
        assert group.items["BowlLarge"].destination.n_components == 3


def test_minimum_sample_size_leaves_types_out(real_data: Path) -> None:
    model, report = fit_from_file(real_data, Config(fit=FitConfig(minimum_sample_size=20, method="regularised")))
    group = _only_group(model)
    assert set(group.left_out) == {"HohesCOrange", "SpoonDessert"}
    assert not set(group.left_out) & set(group.items)
    assert {t for _, t, _ in report.below_minimum} == {"HohesCOrange", "SpoonDessert"}
    # place_settings keeps the sparse setting type (cutlery): it borrows from its class in the seat model.
    model, _ = fit_from_file(real_data, Config(fit=FitConfig(minimum_sample_size=20, method="place_settings")))
    group = _only_group(model)
    assert set(group.left_out) == {"HohesCOrange"}
    assert group.seats is not None and "SpoonDessert" in group.items and "SpoonDessert" in group.seats.offsets


def test_nothing_fittable_is_a_clear_error(real_data: Path) -> None:
    with pytest.raises(DataFileError, match="minimum_sample_size"):
        fit_from_file(real_data, Config(fit=FitConfig(minimum_sample_size=1000)))


def test_unfitted_estimator_raises() -> None:
    with pytest.raises(NotFittedError, match="not fitted"):
        CostmapEstimator().params()


def test_estimator_recovers_clusters(rng: np.random.Generator) -> None:
    centres = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    xy = np.concatenate([c + 0.03 * rng.standard_normal((30, 2)) for c in centres])
    yaw = np.concatenate([np.full(30, a) + 0.05 * rng.standard_normal(30) for a in (0.0, math.pi, -1.5)])
    yaw = np.array([wrap_angle(a) for a in yaw])
    est = CostmapEstimator(random_state=0).fit(xy, yaw)
    assert est.n_components_ == 3
    for centre, expected in zip(centres, (0.0, math.pi, -1.5), strict=True):
        j = int(np.argmin(np.linalg.norm(est.means_ - centre, axis=1)))
        assert np.linalg.norm(est.means_[j] - centre) < 0.05
        assert abs(float(circular_difference(est.orientation_means_[j], expected))) < 0.1
        assert est.orientation_variances_[j] < 0.02


def test_circular_statistics() -> None:
    mean, var = circular_mean_variance([3.1, -3.1])
    assert abs(abs(mean) - math.pi) < 1e-9
    assert var < 0.01
    assert circular_mean_variance([1.0])[1] > 0
    assert wrap_angle(-math.pi) == math.pi
    assert Counter(round(wrap_angle(a), 9) for a in (math.pi, 3 * math.pi, -math.pi)) == {round(math.pi, 9): 3}


def test_groups_without_a_fittable_type_are_left_out(caplog: pytest.LogCaptureFixture) -> None:
    demos, _ = load_demonstrations(None)
    keys = demos.group_keys()
    sparse = keys[0]
    in_sparse = (demos.human == sparse[1]) & (demos.context == sparse[3])
    keep = ~in_sparse | (np.cumsum(in_sparse) <= 5)  # five rows of the first group, of at most five types
    with caplog.at_level(logging.WARNING, logger="costmap_learning.model.fitting"):
        model = fit_model(demos.select(np.asarray(keep)), FitConfig(minimum_sample_size=6, n_jobs=1))
    assert sparse not in model.groups
    assert set(model.groups) == set(keys[1:])
    assert any(f"group {'/'.join(sparse)} left out of the model" in r.getMessage() for r in caplog.records)


def test_huge_coordinate_refused_before_fitting(tmp_path: Path) -> None:
    # Issue 9: to-x = 1e160 on one row crashed fitting with a scikit-learn traceback.
    from costmap_learning.demonstrations import DEFAULT_DATA
    from costmap_learning.errors import DataRowError

    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    column = lines[0].split(",").index("to-x")
    cells = lines[7].split(",")
    cells[column] = "1e160"
    lines[7] = ",".join(cells)
    path = tmp_path / "huge.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(DataRowError, match=r"line 8, column 'to-x': '1e160' is not a physical value"):
        fit_from_file(path)


def test_minimum_sample_size_one_is_refused_before_fitting() -> None:
    from costmap_learning.errors import ConfigError

    with pytest.raises(ConfigError, match="minimum_sample_size must be >= 2"):
        fit_from_file(None, Config(fit=FitConfig(minimum_sample_size=1)))


@pytest.fixture(scope="module")
def many_groups_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """150 generated groups: about 6 s of fitting on 2 idle cores (85 ms a group), so that even the longest
    delay below lands while the groups are fitted (with 40 groups the fit was over before 3 s)."""
    from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config

    path = tmp_path_factory.mktemp("ctrl_c") / "many.csv"
    generate_demonstrations(large_generator_config(150)).write_csv(path)
    return path


@pytest.mark.parametrize("delay", [0.05, 0.3, 0.8, 1.5, 3.0])
def test_ctrl_c_during_a_parallel_fit_exits_quietly(tmp_path: Path, many_groups_csv: Path, delay: float) -> None:
    """SIGINT to the whole process group (as Ctrl-C in a terminal) while groups are fitted in workers.

    Whenever it lands, while the worker pool starts (the forkserver imports scikit-learn then) or while it
    fits: exit 130, no traceback from the parent or any worker, no worker left behind. (The delays count
    from the first child, the forkserver: in the milliseconds its spawn takes, SIGINT is ignored.)
    """
    import os
    import signal
    import subprocess
    import sys
    import time

    command = [sys.executable, "-m", "costmap_learning", "fit", str(many_groups_csv), "--no-cache", "-q"]
    env = {**os.environ, "COSTMAP_LEARNING_CACHE": str(tmp_path / "cache")}
    err_path = tmp_path / "err.txt"
    with err_path.open("wb") as err:
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=err, env=env, start_new_session=True)
        try:
            deadline = time.monotonic() + 60
            # Wait until the workers exist (the fit proper), then a little longer.
            while not _children(proc.pid) and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.02)
            time.sleep(delay)
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        time.sleep(1.0)  # a worker left behind would print after the parent has gone
    text = err_path.read_text(errors="replace")
    assert proc.returncode == 130, text
    assert "Traceback" not in text, text
    assert text.strip().endswith("costmap-learning: interrupted"), text
    # The forkserver leaves when it sees its parent gone, which on a loaded machine can take seconds (it may
    # still be importing scikit-learn); a worker left behind would stay for good.
    deadline = time.monotonic() + 20
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(proc.pid), _group_members(proc.pid)


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _group_members(pgid: int) -> list[str]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid:
                out.append((stat.parent / "cmdline").read_text().replace("\0", " ")[:120] + " state " + fields[0])
        except (OSError, IndexError, ValueError):
            continue
    return out


def _group_alive(pgid: int) -> bool:
    """Whether a live (not zombie) process is left in the group."""
    return any(not member.endswith(" state Z") for member in _group_members(pgid))


@pytest.mark.parametrize("crlf", [False, True])
def test_fast_csv_reads_the_file_in_pieces_as_it_reads_it_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, crlf: bool
) -> None:
    # The column-wise path decodes the file a piece at a time (fast_csv._CHUNK_BYTES), so a large file is
    # never held as one text and a string per line: cut into pieces of a few lines, it gives the same rows,
    # line numbers (dropped rows name their line) and report as in one piece.
    from costmap_learning.config import LoaderConfig
    from costmap_learning.demonstrations import fast_csv
    from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations

    path = tmp_path / "d.csv"
    generate_demonstrations(GeneratorConfig()).write_csv(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    broken = lines[500].split(",")
    broken[header.index(LoaderConfig().columns.to_x)] = ""  # a row with a missing value, dropped with its line
    lines[500] = ",".join(broken)
    lines.insert(700, "")  # a blank line, skipped
    raw = ("\r\n" if crlf else "\n").join(lines).encode("utf-8")
    whole = fast_csv.parse_fast(raw, "d.csv", LoaderConfig())
    monkeypatch.setattr(fast_csv, "_CHUNK_BYTES", 1000)
    pieces = fast_csv.parse_fast(raw, "d.csv", LoaderConfig())
    assert whole is not None and pieces is not None
    assert pieces[1] == whole[1] and pieces[1].dropped_lines == (501,) and pieces[1].rows_kept == len(lines) - 3
    for name, value in vars(whole[0]).items():
        other = getattr(pieces[0], name)
        assert (other is None) if value is None else (np.array_equal(other, value) and other.dtype == value.dtype)
    # a lone carriage return, or a byte that is not UTF-8, in a later piece still sends the file to the slow path
    assert fast_csv.parse_fast(raw + b"\nab\rc", "d.csv", LoaderConfig()) is None
    assert fast_csv.parse_fast(raw + b"\n\xff", "d.csv", LoaderConfig()) is None


def test_place_settings_fits_no_mixture_that_the_seats_replace(monkeypatch: pytest.MonkeyPatch) -> None:
    """Setting types get their costmap from the seats alone; only the other types are fitted type by type."""
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model import fitting
    from costmap_learning.model.seats import is_setting_class
    from costmap_learning.objects import ObjectCatalogue

    demos, _ = load_demonstrations(DEFAULT_DATA)
    fitted: list[str] = []
    original = fitting.fit_destination

    def counting(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        fitted.append(str(kwargs["object_type"]))
        return original(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(fitting, "fit_destination", counting)
    model = fit_model(demos, FitConfig(method="place_settings", n_jobs=1))
    catalogue = ObjectCatalogue()
    assert fitted, "the shared types are still fitted type by type"
    assert not [t for t in fitted if is_setting_class(catalogue.get(t).object_class)]
    for group in model.groups.values():
        assert group.seats is not None
        for otype, item in group.items.items():
            if otype in group.seats.offsets:
                assert item.destination.n_components == group.seats.n_seats
                assert item.destination.background_weight in (0.02, 0.05, 0.1, 0.2, 0.3)
                assert item.destination.background_area > 0.0


def test_seat_backgrounds_grow_with_stray_placements() -> None:
    """The seats' inner CV gives a type whose items often stray from every seat a larger background share."""
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model.fitting import group_rows, take_rows
    from costmap_learning.model.seats import SeatEstimator, seat_table

    demos, _ = load_demonstrations(DEFAULT_DATA)
    _, rows = group_rows(demos)
    group = take_rows(demos, rows[0])
    xy = np.array(group.to_xy)
    cups = np.flatnonzero(group.object_type == "Cup")
    rng = np.random.default_rng(0)
    table = seat_table(xy)
    stray = cups[::3]  # every third cup anywhere on the table
    xy[stray, 0] = rng.uniform(table.x_min, table.x_max, stray.size)
    xy[stray, 1] = rng.uniform(table.y_min, table.y_max, stray.size)
    area = (table.x_max - table.x_min) * (table.y_max - table.y_min)
    clean = SeatEstimator().fit(
        group.to_xy, group.to_yaw, group.object_type, table=table, episodes=group.episode, background_area=area
    )
    noisy = SeatEstimator().fit(
        xy, group.to_yaw, group.object_type, table=table, episodes=group.episode, background_area=area
    )
    assert set(clean.backgrounds_) == set(clean.offsets_)
    assert noisy.backgrounds_["Cup"] > clean.backgrounds_["Cup"]
    assert SeatEstimator().fit(group.to_xy, group.to_yaw, group.object_type, table=table).backgrounds_ == {}


def test_seat_count_search_stops_at_the_first_crowded_count(monkeypatch: pytest.MonkeyPatch) -> None:
    """No seat count beyond the first whose seats crowd an edge is fitted."""
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model import seats
    from costmap_learning.model.fitting import group_rows, take_rows

    demos, _ = load_demonstrations(DEFAULT_DATA)
    _, rows = group_rows(demos)
    group = take_rows(demos, rows[0])
    tried: list[tuple[int, bool]] = []
    original = seats.SeatEstimator._fit_k

    def counting(self, pts, t_idx, class_of, anchor, k, groups, table):  # type: ignore[no-untyped-def]
        state = original(self, pts, t_idx, class_of, anchor, k, groups, table)
        tried.append((k, state is not None and seats._crowded(state, self.min_seat_spacing)))
        return state

    monkeypatch.setattr(seats.SeatEstimator, "_fit_k", counting)
    est = seats.SeatEstimator().fit(group.to_xy, group.to_yaw, group.object_type, episodes=group.episode)
    search = tried[: len(tried) - len(est._inner_folds(int(np.isin(group.object_type, list(est.offsets_)).sum())))]
    crowded = [i for i, (_, c) in enumerate(search) if c]
    assert crowded, "the bundled group has counts that crowd its table"
    assert crowded == [len(search) - 1]  # the search ended at its first crowded count
    assert max(est.scores_) < search[-1][0]


def test_batched_seat_covariances_equal_the_per_type_ones() -> None:
    """``_seat_covariances_all`` (one batched eigh) gives each type's ``_seat_covariances``."""
    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model import seats
    from costmap_learning.model.fitting import group_rows, take_rows

    demos, _ = load_demonstrations(DEFAULT_DATA)
    _, rows = group_rows(demos)
    group = take_rows(demos, rows[0])
    states: list[object] = []
    original = seats.SeatEstimator._fit_k

    def keeping(self, *args):  # type: ignore[no-untyped-def]
        state = original(self, *args)
        states.append(state)
        return state

    est = seats.SeatEstimator()
    est._fit_k = keeping.__get__(est)  # type: ignore[method-assign]
    est.fit(group.to_xy, group.to_yaw, group.object_type, episodes=group.episode)
    assert states
    for state in states:
        assert isinstance(state, seats._State)
        state.counts[0, 1:] = 0  # one type seen at a single seat: no between-seat spread
        batched = est._seat_covariances_all(state)
        for t in range(state.counts.shape[0]):
            np.testing.assert_allclose(batched[t], est._seat_covariances(state, t), rtol=1e-13, atol=1e-18)


@pytest.mark.parametrize(("k", "sizes"), [(3, (2, 3, 3)), (5, (1, 4, 5, 2)), (9, (8, 2))])
def test_seat_assignment_minimises_as_the_scipy_solver_does(k: int, sizes: tuple[int, ...]) -> None:
    """Enumerated assignments (and scipy's for the large ones) give each group its cheapest distinct seats."""
    from scipy.optimize import linear_sum_assignment

    from costmap_learning.model.seats import _assign

    rng = np.random.default_rng(k)
    for _ in range(20):
        cost = rng.exponential(size=(sum(sizes) + 3, k))
        bounds = np.cumsum((0, *sizes))
        groups = [np.arange(a, b, dtype=np.int64) for a, b in itertools.pairwise(bounds)]
        labels = _assign(cost, groups)
        for g in groups:
            assert len(set(labels[g].tolist())) == len(g)
            _, cols = linear_sum_assignment(cost[g])
            assert labels[g].tolist() == cols.tolist()
        rest = np.arange(bounds[-1], cost.shape[0])
        assert labels[rest].tolist() == np.argmin(cost[rest], axis=1).tolist()


def test_a_place_settings_fit_imports_no_scipy() -> None:
    """The fit's workers do without scipy's import (37 MB each): a fresh interpreter fits and checks."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from costmap_learning.config import FitConfig\n"
        "from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA, load_demonstrations\n"
        "from costmap_learning.model.fitting import fit_model\n"
        "demos, _ = load_demonstrations(DEFAULT_DATA)\n"
        "fit_model(demos, FitConfig(method='place_settings', n_jobs=1))\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'sklearn')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip() == "[]", out.stdout
