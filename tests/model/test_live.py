"""The served model's version (issue 12 section 2, contract C6) and the live model that swaps it atomically."""

from __future__ import annotations

import dataclasses
import json
import threading
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from costmap_learning import Placements, load_or_fit
from costmap_learning.config import FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.errors import CostmapLearningError, ModelFileError
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.live import LiveModel, Snapshot, kitchen_groups, refit
from costmap_learning.model.persistence import load_model, save_model
from costmap_learning.model.records import PlacementModel


@pytest.fixture(scope="module")
def bundled_model(tmp_path_factory: pytest.TempPathFactory) -> PlacementModel:
    model, _ = load_or_fit(None, cache_dir=tmp_path_factory.mktemp("cache"))
    return model


# -- the version field (C6) -----------------------------------------------------------------------------------


def test_a_model_fitted_once_has_version_0(bundled_model: PlacementModel) -> None:
    assert bundled_model.version == 0


def test_the_version_survives_save_and_load(bundled_model: PlacementModel, tmp_path: Path) -> None:
    versioned = dataclasses.replace(bundled_model, version=7)
    loaded = load_model(save_model(versioned, tmp_path / "m.json", key=None), key=None)
    assert loaded.version == 7
    assert loaded.same_as(bundled_model)  # the version labels a model; it is not what was learned


def _rewrite_payload(path: Path, edit: object) -> None:
    import hashlib

    head, payload, *groups = path.read_bytes().split(b"\n")  # an indexed file: the index, then group lines
    data = json.loads(payload)
    if edit is None:
        del data["version"]
    else:
        data["version"] = edit
    body = json.dumps(data, separators=(",", ":")).encode()
    header = json.loads(head)
    header["sha256"] = hashlib.sha256(body).hexdigest()
    path.write_bytes(json.dumps(header).encode() + b"\n" + b"\n".join([body, *groups]))


def test_a_file_written_before_versions_loads_as_version_0(bundled_model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(dataclasses.replace(bundled_model, version=3), tmp_path / "m.json", key=None)
    _rewrite_payload(path, None)
    assert load_model(path, key=None).version == 0


@pytest.mark.parametrize("bad", [-1, 1.5, "2", True])
def test_a_bad_version_is_refused(bundled_model: PlacementModel, tmp_path: Path, bad: object) -> None:
    path = save_model(bundled_model, tmp_path / "m.json", key=None)
    _rewrite_payload(path, bad)
    with pytest.raises(ModelFileError, match="version: expected a non-negative integer"):
        load_model(path, key=None)


def test_answers_carry_the_model_version(bundled_model: PlacementModel) -> None:
    answer = Placements(dataclasses.replace(bundled_model, version=5)).costmap(
        "BOWL", human="ALICE", context="BREAKFAST"
    )
    assert answer.model_version == 5
    assert answer.to_dict()["model_version"] == 5
    assert Placements(bundled_model).costmap("BOWL", human="ALICE", context="BREAKFAST").to_dict()["model_version"] == 0


# -- a store with the C5 signatures, in memory -----------------------------------------------------------------


def concat(parts: list[Demonstrations]) -> Demonstrations:
    """The rows of ``parts`` one after the other."""
    fields = {}
    for field in dataclasses.fields(Demonstrations):
        values = [getattr(p, field.name) for p in parts]
        fields[field.name] = None if any(v is None for v in values) else np.concatenate(values)
    return Demonstrations(**fields)


class FakeStore:
    """The demonstration store's read side (contract C5), in memory; every add is one commit."""

    def __init__(self, demos: Demonstrations) -> None:
        self._commits: list[tuple[int, Demonstrations]] = [(1, demos)]
        self._lock = threading.Lock()
        self.loads: list[list[GroupKey] | None] = []

    def add(self, demos: Demonstrations) -> int:
        with self._lock:
            revision = self._commits[-1][0] + 1
            self._commits.append((revision, demos))
            return revision

    def revision(self) -> int:
        return self._commits[-1][0]

    def content_version(self) -> str:
        return f"fake-{self.revision()}"

    def groups_changed_since(self, revision: int) -> set[GroupKey]:
        return {key for r, part in list(self._commits) if r > revision for key in part.group_keys()}

    def load(self, groups: Iterable[GroupKey] | None = None) -> Demonstrations:
        wanted = None if groups is None else list(groups)
        self.loads.append(wanted)
        everything = concat([part for _, part in list(self._commits)])
        if wanted is None:
            return everything
        keys = list(zip(everything.kitchen, everything.human, everything.table, everything.context, strict=True))
        return everything.select(np.array([tuple(map(str, k)) in set(wanted) for k in keys], dtype=bool))


ALICE_BREAKFAST: GroupKey = ("KITCHEN", "ALICE", "rectangular_table", "BREAKFAST")
BOB_BRUNCH: GroupKey = ("KITCHEN", "BOB", "rectangular_table", "BRUNCH")


CONFIG = FitConfig(k_max=4, n_jobs=1)
"""Cheaper than the default (the machine is shared); what is compared does not depend on it."""

REFIT_TIMEOUT = 600.0
"""Seconds a test waits for a refit: generous, the worker runs at a lower priority on a shared machine."""


@pytest.fixture(scope="module")
def bundled_rows() -> Demonstrations:
    """Two of the bundled groups, both in the kitchen KITCHEN."""
    demos = load_demonstrations(None)[0]
    return demos.select(rows_of(demos, ALICE_BREAKFAST) | rows_of(demos, BOB_BRUNCH))


def rows_of(demos: Demonstrations, key: GroupKey) -> npt.NDArray[np.bool_]:
    return np.asarray(
        (demos.kitchen == key[0]) & (demos.human == key[1]) & (demos.table == key[2]) & (demos.context == key[3])
    )


def split(demos: Demonstrations, key: GroupKey, held_out: int) -> tuple[Demonstrations, Demonstrations]:
    """(every row but the last ``held_out`` of group ``key``, those rows)."""
    index = np.flatnonzero(rows_of(demos, key))[-held_out:]
    later = np.zeros(demos.n_rows, dtype=bool)
    later[index] = True
    return demos.select(~later), demos.select(later)


def relocated(demos: Demonstrations, object_type: str, copies: int, location: str) -> Demonstrations:
    """``copies`` copies of the rows of ``object_type`` in ``demos``, kept in ``location``."""
    rows = demos.select(np.asarray(demos.object_type == object_type))
    copied = concat([rows] * copies)
    return dataclasses.replace(copied, from_location=np.full(copied.n_rows, location))


def full_fit(store: FakeStore, version: int) -> PlacementModel:
    model = fit_model(store.load(), CONFIG, data_sha256=store.content_version(), source="fake")
    return dataclasses.replace(model, version=version)


# -- refit: the pure part ----------------------------------------------------------------------------------------


def test_refit_equals_a_full_fit_and_updates_the_kitchens_storage_locations(bundled_rows: Demonstrations) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    before = full_fit(store, 1)
    # enough bowls of this group kept elsewhere to change the kitchen's most frequent storage location of bowls
    alice = bundled_rows.select(rows_of(bundled_rows, ALICE_BREAKFAST))
    store.add(concat([later, relocated(alice, "BowlLarge", 5, "NewShelf")]))
    assert store.groups_changed_since(1) == {ALICE_BREAKFAST}
    after = refit(
        before, store.load(), {ALICE_BREAKFAST}, version=2, data_sha256=store.content_version(), source="fake"
    )
    expected = full_fit(store, 2)
    assert after.same_as(expected)
    assert after.version == 2
    assert after.groups[BOB_BRUNCH].items["BowlLarge"].storage_location == "NewShelf"
    assert before.groups[BOB_BRUNCH].items["BowlLarge"].storage_location != "NewShelf"
    # the unchanged groups' costmaps are the very objects of the previous model
    assert (
        after.groups[BOB_BRUNCH].items["BowlLarge"].destination
        is before.groups[BOB_BRUNCH].items["BowlLarge"].destination
    )


def test_refit_of_a_new_group_adds_it(bundled_rows: Demonstrations) -> None:
    without = bundled_rows.select(~rows_of(bundled_rows, BOB_BRUNCH))
    store = FakeStore(without)
    before = full_fit(store, 1)
    assert BOB_BRUNCH not in before.groups
    store.add(bundled_rows.select(rows_of(bundled_rows, BOB_BRUNCH)))
    after = refit(before, store.load(), {BOB_BRUNCH}, version=2, data_sha256=store.content_version(), source="fake")
    assert list(after.groups) == sorted(after.groups) and BOB_BRUNCH in after.groups
    assert after.same_as(full_fit(store, 2))


def test_kitchen_groups_takes_every_group_of_a_changed_kitchen() -> None:
    other = ("OTHER", "ALICE", "t", "BREAKFAST")
    assert kitchen_groups([ALICE_BREAKFAST, BOB_BRUNCH, other], {BOB_BRUNCH}) == [ALICE_BREAKFAST, BOB_BRUNCH]
    assert kitchen_groups([ALICE_BREAKFAST], {other}) == [other]


# -- the live model ---------------------------------------------------------------------------------------------


def live_model(store: FakeStore, state_dir: Path | None, **kwargs: object) -> LiveModel[Placements]:
    options: dict[str, object] = {"processes": False, "poll_period": 0.0}
    options.update(kwargs)
    return LiveModel(store, Placements, config=CONFIG, store_id="fake://store", state_dir=state_dir, **options)  # type: ignore[arg-type]


QUERY = {"human": "ALICE", "context": "BREAKFAST", "placed": [("BOWL", -0.66, 2.23)]}


def test_start_fits_the_whole_store_as_version_1_and_a_refit_swaps_in_version_2(
    bundled_rows: Demonstrations, tmp_path: Path
) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    live = live_model(store, tmp_path)
    first = live.start(background=False)
    assert (first.version, first.revision, first.model.version) == (1, 1, 1)
    assert first.model.same_as(full_fit(store, 1))
    assert live.refit_once() is None  # nothing changed
    store.add(later)
    second = live.refit_once()
    assert second is not None and live.current() is second
    assert (second.version, second.revision, second.fitted_groups) == (2, 2, (ALICE_BREAKFAST,))
    assert second.model.same_as(full_fit(store, 2))
    assert second.served.costmap("SPOON", **QUERY).model_version == 2  # type: ignore[arg-type]
    assert first.served.costmap("SPOON", **QUERY).model_version == 1  # type: ignore[arg-type]


def test_the_catalogue_reaches_the_first_fit_and_every_refit(bundled_rows: Demonstrations, tmp_path: Path) -> None:
    from costmap_learning.objects import DEFAULT_OBJECTS, ObjectCatalogue

    spoon = dataclasses.replace(DEFAULT_OBJECTS["SpoonSoup"], symmetric=True)
    catalogue = ObjectCatalogue(objects={**DEFAULT_OBJECTS, "SpoonSoup": spoon})
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    live = live_model(store, tmp_path, catalogue=catalogue)
    first = live.start(background=False)
    assert all(g.items["SpoonSoup"].destination.yaw_symmetric for g in first.model.groups.values())
    store.add(later)
    second = live.refit_once()
    assert second is not None
    assert second.model.groups[ALICE_BREAKFAST].items["SpoonSoup"].destination.yaw_symmetric


def test_queries_during_refits_answer_from_one_whole_model(bundled_rows: Demonstrations, tmp_path: Path) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 60)
    store = FakeStore(earlier)
    swapped: dict[int, Snapshot[Placements]] = {}
    live = live_model(store, tmp_path, processes=True, on_swap=lambda s: swapped.setdefault(s.version, s))
    swapped[1] = live.start()
    answers: list[tuple[int, bool, dict[str, object], dict[str, object]]] = []
    done = threading.Event()

    def query() -> None:
        while not done.is_set():
            snapshot = live.current()
            refitting = live.refitting
            spoon = snapshot.served.costmap("SPOON", **QUERY)  # type: ignore[arg-type]
            bowl = snapshot.served.costmap("BOWL", human="BOB", context="BRUNCH")
            answers.append((snapshot.version, refitting, spoon.to_dict(), bowl.to_dict()))

    threads = [threading.Thread(target=query) for _ in range(3)]
    for thread in threads:
        thread.start()
    try:
        for chunk in np.array_split(np.arange(later.n_rows), 3):
            mask = np.zeros(later.n_rows, dtype=bool)
            mask[chunk] = True
            revision = store.add(later.select(mask))
            live.notify()
            assert live.wait_for_revision(revision, timeout=REFIT_TIMEOUT).revision >= revision
    finally:
        done.set()
        for thread in threads:
            thread.join()
        live.close()
    assert sorted(swapped) == [1, 2, 3, 4]
    assert any(refitting for _, refitting, _, _ in answers), "no query was answered while a refit ran"
    expected = {
        version: (
            snapshot.served.costmap("SPOON", **QUERY).to_dict(),  # type: ignore[arg-type]
            snapshot.served.costmap("BOWL", human="BOB", context="BRUNCH").to_dict(),
        )
        for version, snapshot in swapped.items()
    }
    assert expected[1][0] != expected[4][0]  # the refits changed the answer
    for version, _, spoon, bowl in answers:
        assert spoon["model_version"] == bowl["model_version"] == version
        assert (spoon, bowl) == expected[version]
    assert swapped[4].model.same_as(full_fit(store, 4))


def test_a_restart_serves_the_saved_model_then_refits_what_is_missing(
    bundled_rows: Demonstrations, tmp_path: Path
) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    first = live_model(store, tmp_path)
    first.start(background=False)
    store.add(later.select(np.arange(later.n_rows) < 20))
    saved = first.refit_once()
    assert saved is not None and saved.version == 2
    store.add(later.select(np.arange(later.n_rows) >= 20))  # acknowledged, not yet refitted: then a crash
    store.loads.clear()

    again = live_model(store, tmp_path)
    resumed = again.start(background=False)
    assert (resumed.version, resumed.revision, resumed.fitted_groups) == (2, 2, ())
    assert resumed.model.same_as(saved.model) and resumed.model.version == 2
    assert store.loads == []  # served without reading or fitting the store
    caught_up = again.refit_once()
    assert caught_up is not None and (caught_up.version, caught_up.revision) == (3, 3)
    assert caught_up.model.same_as(full_fit(store, 3))
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("model-")] == [
        json.loads((tmp_path / "manifest.json").read_text())["model_file"]
    ]


def test_a_restart_in_the_background_catches_up_by_itself(bundled_rows: Demonstrations, tmp_path: Path) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    live_model(store, tmp_path).start(background=False)
    revision = store.add(later)
    again = live_model(store, tmp_path)
    assert again.start().version == 1
    try:
        assert again.wait_for_revision(revision, timeout=REFIT_TIMEOUT).version == 2
    finally:
        again.close()


def test_a_crash_while_saving_leaves_the_previous_state(
    bundled_rows: Demonstrations, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    live = live_model(store, tmp_path)
    live.start(background=False)
    store.add(later)

    def killed(path: Path, data: bytes) -> None:
        raise OSError("killed before the manifest was replaced")

    monkeypatch.setattr("costmap_learning.model.live._write_atomically", killed)
    assert live.refit_once() is not None  # served, but not saved
    monkeypatch.undo()
    resumed = live_model(store, tmp_path).start(background=False)
    assert (resumed.version, resumed.revision) == (1, 1)


def test_saved_state_of_other_fit_parameters_is_not_served(bundled_rows: Demonstrations, tmp_path: Path) -> None:
    store = FakeStore(bundled_rows)
    live_model(store, tmp_path).start(background=False)
    other = LiveModel(
        store,
        Placements,
        config=dataclasses.replace(CONFIG, minimum_sample_size=12),
        store_id="fake://store",
        state_dir=tmp_path,
        processes=False,
    )
    snapshot = other.start(background=False)
    assert snapshot.version == 2 and snapshot.fitted_groups == tuple(snapshot.model.groups)
    assert snapshot.model.fit_config.minimum_sample_size == 12


@pytest.mark.parametrize("damage", ["manifest", "model"])
def test_a_damaged_saved_state_is_refitted_with_a_warning(
    bundled_rows: Demonstrations, tmp_path: Path, caplog: pytest.LogCaptureFixture, damage: str
) -> None:
    store = FakeStore(bundled_rows)
    live_model(store, tmp_path).start(background=False)
    manifest = tmp_path / "manifest.json"
    if damage == "manifest":
        manifest.write_text('{"format": "costmap_learning.live", "schema_version": 1, "version": -1}')
    else:
        model_file = tmp_path / json.loads(manifest.read_text())["model_file"]
        model_file.write_bytes(model_file.read_bytes()[:-100])
    snapshot = live_model(store, tmp_path).start(background=False)
    assert snapshot.fitted_groups == tuple(snapshot.model.groups)
    assert "not resuming the saved live model" in caplog.text


def test_a_failed_refit_keeps_serving_the_previous_model_and_retries(
    bundled_rows: Demonstrations, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    live = live_model(store, tmp_path)
    live.start()
    failures = []
    real_fit = live._fit

    def flaky(demos: Demonstrations, config: FitConfig) -> object:
        if not failures:
            failures.append(1)
            raise MemoryError("the worker ran out of memory")
        return real_fit(demos, config)

    live._fit = flaky  # type: ignore[method-assign]
    try:
        revision = store.add(later)
        live.notify()
        assert live.wait_for_revision(revision, timeout=REFIT_TIMEOUT).version == 2
    finally:
        live.close()
    assert failures == [1]
    assert "refit failed (the previous model stays served; retrying): the worker ran out of memory" in caplog.text


def test_current_before_start_is_a_clear_error(bundled_rows: Demonstrations) -> None:
    with pytest.raises(CostmapLearningError, match="has not been started"):
        live_model(FakeStore(bundled_rows), None).current()


def test_with_an_opener_the_worker_process_reads_the_store_itself(tmp_path: Path) -> None:
    import csv
    import functools

    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.store import open_store

    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if (r["human_name"], r["context"]) in {("ALICE", "BREAKFAST"), ("BOB", "BRUNCH")}
        ]
    path = tmp_path / "store.sqlite"
    with open_store(path) as store:
        store.add_rows(rows[:-40], source="test")
        live = LiveModel(
            store,
            Placements,
            config=CONFIG,
            store_id=str(path),
            state_dir=tmp_path / "state",
            opener=functools.partial(open_store, path),
        )
        live.start()
        loads: list[object] = []
        real_load = store.load
        store.load = lambda groups=None: loads.append(groups) or real_load(groups)  # type: ignore[method-assign]
        try:
            revision = store.add_rows(rows[-40:], source="test").revision
            live.notify()
            snapshot = live.wait_for_revision(revision, timeout=REFIT_TIMEOUT)
        finally:
            live.close()
        assert loads == []  # the serving process read no rows for the refit
        assert (snapshot.version, snapshot.revision) == (2, revision)
        expected = fit_model(real_load(), CONFIG, data_sha256=store.content_version())
        assert snapshot.model.same_as(dataclasses.replace(expected, version=2))


def test_a_dead_worker_process_is_replaced_and_the_refit_retried(
    bundled_rows: Demonstrations, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    earlier, later = split(bundled_rows, ALICE_BREAKFAST, 40)
    store = FakeStore(earlier)
    live = live_model(store, tmp_path, processes=True)
    live.start()
    try:
        revision = store.add(later.select(np.arange(later.n_rows) < 20))
        live.notify()
        assert live.wait_for_revision(revision, timeout=REFIT_TIMEOUT).version == 2
        assert live._worker is not None
        live._worker.process.kill()  # as the kernel's OOM killer would
        revision = store.add(later.select(np.arange(later.n_rows) >= 20))
        live.notify()
        snapshot = live.wait_for_revision(revision, timeout=REFIT_TIMEOUT)
    finally:
        live.close()
    assert snapshot.version == 3
    assert snapshot.model.same_as(full_fit(store, 3))
    assert "the refit worker process died; starting a new one" in caplog.text


def test_a_store_replaced_by_another_at_the_same_revision_is_refitted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    import csv

    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.store import open_store

    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if (r["human_name"], r["context"]) == ("ALICE", "BREAKFAST")]
    path, state = tmp_path / "store.sqlite", tmp_path / "state"
    with open_store(path) as store:
        store.add_rows(rows, source="first")
        first = LiveModel(store, Placements, config=CONFIG, store_id=str(path), state_dir=state, processes=False)
        try:
            assert first.start(background=False).fitted_groups == (ALICE_BREAKFAST,)
        finally:
            first.close()
    path.unlink()  # deleted and made again from other rows, to the same revision
    moved = [{**r, "to-x": str(float(r["to-x"]) + 0.3)} for r in rows]
    with open_store(path) as store:
        store.add_rows(moved, source="second")
        assert store.revision() == 1
        again = LiveModel(store, Placements, config=CONFIG, store_id=str(path), state_dir=state, processes=False)
        try:
            snapshot = again.start(background=False)
        finally:
            again.close()
        assert snapshot.fitted_groups == (ALICE_BREAKFAST,)  # fitted anew, not the stale saved model
        assert "the store was replaced" in caplog.text


# -- the worker process: a pipe, no feeder threads; lower priority; it writes the model file ----------------------


def test_the_worker_answers_raises_and_runs_at_a_lower_cpu_priority() -> None:
    import os

    from costmap_learning.model.live import _Worker

    worker = _Worker(10)
    try:
        assert worker.call(os.getpid) == worker.process.pid
        with pytest.raises(ValueError, match="invalid literal"):
            worker.call(int, "not a number")  # the worker's exception is raised in the caller
        expected = min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)
        assert os.getpriority(os.PRIO_PROCESS, worker.process.pid) == expected
        assert worker.call(os.getpid) == worker.process.pid  # still serving after an error
    finally:
        worker.stop()
    assert not worker.process.is_alive()


def test_a_killed_worker_is_an_error_at_once_and_leaves_no_thread_behind() -> None:
    import os
    import signal
    import time

    from costmap_learning.model.live import WorkerDied, _Worker

    before = set(threading.enumerate())
    worker = _Worker(0)
    try:
        errors: list[BaseException] = []

        def running() -> None:
            try:
                worker.call(time.sleep, 60.0)
            except BaseException as exc:
                errors.append(exc)

        caller = threading.Thread(target=running)
        caller.start()
        time.sleep(0.5)
        os.kill(worker.process.pid, signal.SIGKILL)  # during the job, as the OOM killer would
        caller.join(timeout=10.0)
        assert not caller.is_alive()
        assert len(errors) == 1 and isinstance(errors[0], WorkerDied)
        started = time.monotonic()
        with pytest.raises(WorkerDied, match="ended"):
            worker.call(len, b"x" * 10_000_000)  # a job far larger than a pipe's buffer, to a dead worker
        assert time.monotonic() - started < 5.0
    finally:
        worker.stop()
    assert set(threading.enumerate()) <= before  # no feeder or manager thread for the interpreter to join


def test_the_worker_writes_the_refitted_model_file_so_the_serving_process_encodes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import csv
    import functools

    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.model.live import MANIFEST
    from costmap_learning.store import open_store

    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if (r["human_name"], r["context"]) == ("ALICE", "BREAKFAST")]
    path, state = tmp_path / "store.sqlite", tmp_path / "state"
    with open_store(path) as store:
        store.add_rows(rows[:-40], source="test")
        live = LiveModel(
            store,
            Placements,
            config=CONFIG,
            store_id=str(path),
            state_dir=state,
            poll_period=0.0,
            opener=functools.partial(open_store, path),
        )
        live.start()
        saved_here: list[object] = []
        monkeypatch.setattr("costmap_learning.model.live.save_model", lambda *a, **k: saved_here.append(a))
        try:
            revision = store.add_rows(rows[-40:], source="test").revision
            live.notify()
            snapshot = live.wait_for_revision(revision, timeout=REFIT_TIMEOUT)
        finally:
            live.close()
    assert snapshot.version == 2
    assert saved_here == []  # the worker wrote the file
    manifest = json.loads((state / MANIFEST).read_bytes())
    assert manifest["version"] == 2
    assert [p.name for p in state.glob("model-*.json")] == [manifest["model_file"]]  # the older one is gone
    on_disk = load_model(state / manifest["model_file"], key=None)
    assert on_disk.version == 2 and on_disk.same_as(snapshot.model)


def _group_fits_done(dask_scheduler: object) -> int:
    """On the Dask scheduler: how many of the package's group fits (keys costmap-fit-...) have finished."""
    log = dask_scheduler.transition_log  # type: ignore[attr-defined]
    return sum(1 for entry in log if str(entry[0]).startswith("costmap-fit") and entry[2] == "memory")


def test_with_a_scheduler_the_first_fit_and_the_refits_run_on_the_dask_cluster(tmp_path: Path) -> None:
    import csv
    import functools

    from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
    from costmap_learning.store import open_store

    distributed = pytest.importorskip("distributed", reason="Dask distributed is not installed")
    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if (r["human_name"], r["context"]) in {("ALICE", "BREAKFAST"), ("BOB", "BRUNCH")}
        ]
    path = tmp_path / "store.sqlite"
    with (
        distributed.LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, host="127.0.0.1"
        ) as cluster,
        distributed.Client(cluster.scheduler_address) as client,
        open_store(path) as store,
    ):
        store.add_rows(
            [r for r in rows if r["human_name"] == "BOB"] + [r for r in rows if r["human_name"] == "ALICE"][:-40],
            source="test",
        )
        live = LiveModel(
            store,
            Placements,
            config=dataclasses.replace(CONFIG, scheduler=cluster.scheduler_address),
            store_id=str(path),
            state_dir=tmp_path / "state",
            poll_period=0.0,
            opener=functools.partial(open_store, path),
        )
        try:
            first = live.start()
            assert client.run_on_scheduler(_group_fits_done) == len(first.model.groups) == 2
            revision = store.add_rows([r for r in rows if r["human_name"] == "ALICE"][-40:], source="test").revision
            live.notify()
            snapshot = live.wait_for_revision(revision, timeout=REFIT_TIMEOUT)
        finally:
            live.close()
        assert client.run_on_scheduler(_group_fits_done) == 3  # the refit of ALICE/BREAKFAST, from the worker
        assert snapshot.fitted_groups == (ALICE_BREAKFAST,) and snapshot.version == 2
        local = fit_model(store.load(), CONFIG, data_sha256=store.content_version())  # local processes
        assert snapshot.model.same_as(dataclasses.replace(local, version=2))
