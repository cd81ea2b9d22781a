"""Fitting at scale: groups are cut out by one sort (the same rows as a mask per group), the model equals the
one fitted group by group the old way, progress shows before the workers start, and the fast CSV path
gives what the row-by-row loader gives."""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import json
import os
import re
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from costmap_learning.config import FitConfig, LoaderConfig
from costmap_learning.demonstrations import csv_loader
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.fast_csv import parse_fast
from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config
from costmap_learning.demonstrations.records import Demonstrations, GroupKey, LoadReport
from costmap_learning.errors import DataFileError, ModelFileError, SchedulerError, UnknownNameError
from costmap_learning.model import fitting, persistence
from costmap_learning.model.fitting import fit_model, group_rows, storage_locations
from costmap_learning.model.persistence import (
    FORMAT,
    LazyGroups,
    item_counts,
    load_model,
    model_to_dict,
    read_model,
    save_model,
)
from costmap_learning.model.records import Group, PlacementModel
from costmap_learning.query import Placements
from costmap_learning.query import placements as placements_module
from costmap_learning.query.group_index import GroupNameIndex

REAL_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "vr_table_setting_thomas.csv"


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


# -- the CSV loader's column-wise fast path ---------------------------------------------------------------

HEADER = (
    "kitchen_name,human_name,context,object-type,from-location,from-x,from-y,from-orient,"
    "to-location,to-x,to-y,to-orient,arm,table_name"
)


def _row_by_row(raw: bytes, config: LoaderConfig) -> tuple[Demonstrations, LoadReport]:
    header, rows = csv_loader.read_csv_cells(raw, "f.csv", config)
    return csv_loader.demonstrations_from_cells(rows, "f.csv", config, episode=config.columns.episode in header)


def _assert_same(fast: tuple[Demonstrations, LoadReport], slow: tuple[Demonstrations, LoadReport]) -> None:
    (d_fast, r_fast), (d_slow, r_slow) = fast, slow
    for name, value in vars(d_slow).items():
        other = getattr(d_fast, name)
        if value is None:
            assert other is None, name
            continue
        assert other.dtype == value.dtype, (name, other.dtype, value.dtype)
        np.testing.assert_array_equal(other, value, err_msg=name)
    assert r_fast == r_slow
    assert list(r_fast.dropped_missing) == list(r_slow.dropped_missing)  # same first-seen order


def _files() -> list[bytes]:
    with_episode = csv_loader.DEFAULT_DATA.read_bytes()
    rows = [
        "K,ALICE,BREAKFAST,Cup,Drawer_1,0.1,0.2,0.3,Table,-0.7,1.0,3.5,LEFT,t",  # yaw wrapped
        "K,ALICE,BREAKFAST,Cup,Drawer_1,0.1,0.2,NIL,Table,-0.7,1.0,0.5,LEFT,t",  # dropped: from-orient
        "K,ALICE,BREAKFAST,NIL,Drawer_1,0.1,0.2,0.3,Table,-0.7,1.0,0.5,LEFT,t",  # dropped: missing type
        ",,,,,,,,,,,,,",  # blank row, skipped
        "",
        "K,BOB,BREAKFAST,Bowl,,0.1,0.2,0.3,Table,-0.7,1.0,-3.2,RIGHT,t",  # dropped: empty from-location
        "K,BOB,BREAKFAST,Bowl,Drawer_2,1e-3,2,0,Table,-0.7,1_0.5,0,RIGHT,t",  # float() spellings
        "K,ÄLICE,BRUNCH,Bowl,Drawer_2,0.1,0.2,0.3,Table,-0.7,1.0,0.5,,t",  # non-ASCII name, empty arm
    ]
    plain = (HEADER + "\n" + "\n".join(rows) + "\n").encode()
    spaced = (HEADER + "\n" + "\n".join(" " + r.replace(",", " , ") for r in rows if r)).encode()
    crlf = plain.replace(b"\n", b"\r\n")
    return [with_episode, plain, spaced, crlf, b"\xef\xbb\xbf" + plain]


@pytest.mark.parametrize("index", range(5))
def test_fast_csv_path_gives_what_the_row_by_row_loader_gives(index: int) -> None:
    raw = _files()[index]
    config = LoaderConfig()
    fast = parse_fast(raw, "f.csv", config)
    assert fast is not None
    _assert_same(fast, _row_by_row(raw, config))


def test_fast_csv_path_on_generated_and_real_data(four_groups: Demonstrations, tmp_path: Path) -> None:
    path = tmp_path / "g.csv"
    generate_demonstrations(large_generator_config(4, seed=3)).write_csv(path)
    files = [path]
    if REAL_DATA.is_file():
        files.append(REAL_DATA)
    for f in files:
        raw = f.read_bytes()
        fast = parse_fast(raw, "f.csv", LoaderConfig())
        assert fast is not None, f
        _assert_same(fast, _row_by_row(raw, LoaderConfig()))


@pytest.mark.parametrize(
    ("row", "why"),
    [
        ("K,A,C,Cup,Drawer,0.1,0.2,0.3,Table,-0.7,1.0,0.5,LEFT", "a field short"),
        ("K,A,C,Cup,Drawer,abc,0.2,0.3,Table,-0.7,1.0,0.5,LEFT,t", "not a number"),
        ("K,A,C,Cup,Drawer,nan,0.2,0.3,Table,-0.7,1.0,0.5,LEFT,t", "not finite"),
        ("K,A,C,Cup,Drawer,1e6,0.2,0.3,Table,-0.7,1.0,0.5,LEFT,t", "beyond the bound"),
        ("K,A,C,Cup,Drawer,0.1,0.2,0.3,Table,-0.7,1.0,0.5,LEFT,t\rK", "a lone carriage return"),
    ],
)
def test_fast_csv_path_leaves_bad_files_to_the_row_by_row_loader(row: str, why: str) -> None:
    raw = (HEADER + "\n" + row + "\n").encode()
    assert parse_fast(raw, "f.csv", LoaderConfig()) is None, why
    with pytest.raises(DataFileError, match=r"f\.csv"):  # the loader's own message, naming the file
        csv_loader.parse_demonstrations(raw, "f.csv")


def test_fast_csv_path_leaves_quoted_fields_to_the_loader() -> None:
    raw = (HEADER + "\n" + 'K,A,C,Cup,"Drawer,1",0.1,0.2,0.3,Table,-0.7,1.0,0.5,LEFT,t' + "\n").encode()
    assert parse_fast(raw, "f.csv", LoaderConfig()) is None
    demos, _ = csv_loader.parse_demonstrations(raw, "f.csv")
    assert demos.from_location.tolist() == ["Drawer,1"]


def test_fast_csv_path_leaves_files_without_kept_rows_or_columns_to_the_loader() -> None:
    assert parse_fast(HEADER.encode() + b"\n", "f.csv", LoaderConfig()) is None
    assert parse_fast(b"a,b\n1,2\n", "f.csv", LoaderConfig()) is None
    assert parse_fast(b"", "f.csv", LoaderConfig()) is None


_CELLS = st.sampled_from(["", "NIL", " ", "x", "Ä", "0.5", "-3.5", "4", "1e2", "nan", "7e5"])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(_CELLS, min_size=14, max_size=14), min_size=1, max_size=12), st.booleans())
def test_fast_csv_path_agrees_with_the_loader_on_any_plain_file(cells: list[list[str]], crlf: bool) -> None:
    text = HEADER + "\n" + "\n".join(",".join(r) for r in cells) + "\n"
    raw = text.replace("\n", "\r\n" if crlf else "\n").encode()
    config = LoaderConfig(max_abs_coordinate=1e5)
    fast = parse_fast(raw, "f.csv", config)
    try:
        slow = _row_by_row(raw, config)
    except DataFileError:
        assert fast is None  # every error is the row-by-row loader's to raise
        return
    if fast is not None:  # None is always allowed: the loader then reads the file itself
        _assert_same(fast, slow)


# -- model files that scale: an index, groups decoded on first use --------------------------------------


@pytest.fixture(scope="module")
def four_group_model(four_groups: Demonstrations) -> PlacementModel:
    return fit_model(four_groups, FitConfig(n_jobs=1), data_sha256="0" * 64, source="g4.csv")


def test_a_saved_model_loads_its_index_and_decodes_groups_on_first_use(
    four_group_model: PlacementModel, tmp_path: Path
) -> None:
    path = save_model(four_group_model, tmp_path / "m.json")
    loaded = load_model(path)
    groups = loaded.groups
    assert isinstance(groups, LazyGroups)
    assert list(groups) == list(four_group_model.groups) and len(groups) == 4
    assert groups.n_decoded == 0
    key = list(groups)[2]
    assert key in groups and ("no", "such", "group", "here") not in groups
    assert item_counts(loaded, key) == item_counts(four_group_model, key)
    assert groups.n_decoded == 0
    assert groups[key].same_as(four_group_model.groups[key])
    assert groups.n_decoded == 1
    assert groups[key] is groups[key]  # decoded once, then kept
    placements = Placements(loaded)
    placements.costmap(next(iter(groups[key].items)), kitchen=key[0], human=key[1], table=key[2], context=key[3])
    assert groups.n_decoded == 1  # Placements prepares the groups it is asked about only
    assert loaded.same_as(four_group_model)


def test_saving_a_lazily_loaded_model_decodes_nothing_and_writes_the_same_bytes(
    four_group_model: PlacementModel, tmp_path: Path
) -> None:
    first = save_model(four_group_model, tmp_path / "a.json", key=None)
    loaded = load_model(first, key=None)
    second = save_model(loaded, tmp_path / "b.json", key=None)
    assert isinstance(loaded.groups, LazyGroups) and loaded.groups.n_decoded == 0
    assert first.read_bytes() == second.read_bytes()


def _in_kitchens(model: PlacementModel, kitchens: int) -> PlacementModel:
    """The model's groups copied into ``kitchens`` kitchens (K0, K1, ...), each group under its own key there."""
    groups = {}
    for i in range(kitchens):
        for key, group in model.groups.items():
            copy = (f"K{i}", f"{key[0]}-{key[1]}", key[2], key[3])
            groups[copy] = dataclasses.replace(group, key=copy)
    return dataclasses.replace(model, groups=dict(sorted(groups.items())))


def test_merging_a_refit_into_a_lazy_model_decodes_only_the_refitted_kitchen(
    four_group_model: PlacementModel, tmp_path: Path
) -> None:
    from costmap_learning.model.live import merge

    model = _in_kitchens(four_group_model, 5)  # 20 groups, 4 per kitchen
    first = save_model(model, tmp_path / "a.json", key=None)
    loaded = load_model(first, key=None)
    assert isinstance(loaded.groups, LazyGroups)
    changed = sorted(model.groups)[:2]  # two groups of kitchen K0
    gone = changed[1]  # refitted to nothing (no longer qualifies): left out
    refitted = dataclasses.replace(list(four_group_model.groups.values())[3], key=changed[0])  # other content
    otype = next(iter(refitted.items))
    storage = {("K0", otype): "SomewhereElse"}
    merged = merge(loaded, {changed[0]: refitted}, storage, changed, version=4)
    eager = merge(model, {changed[0]: refitted}, storage, changed, version=4)
    groups = merged.groups
    assert isinstance(groups, LazyGroups)
    assert loaded.groups.n_decoded == 2  # the other groups of K0, for their storage locations; K1-K4 not at all
    assert groups.n_decoded == 3 and len(groups) == 19 and gone not in groups and list(groups) == list(eager.groups)
    assert item_counts(merged, changed[0]) == item_counts(eager, changed[0])
    second = save_model(merged, tmp_path / "b.json", key=None)
    assert groups.n_decoded == 3  # saving wrote K1-K4 from the file's lines
    del loaded
    gc.collect()
    assert groups[("K4", *changed[0][1:])].same_as(model.groups[("K4", *changed[0][1:])])  # the file is still open
    with pytest.raises(KeyError):
        groups[gone]
    assert merged.same_as(eager)
    assert {g.items[otype].storage_location for k, g in merged.groups.items() if k[0] == "K0" and otype in g.items} == {
        "SomewhereElse"
    }
    old_lines, new_lines = set(_lines(first)[2:-1]), _lines(second)[2:-1]  # the group lines
    assert sum(line in old_lines for line in new_lines) == 16  # K1..K4 byte for byte
    again = load_model(second, key=None)
    assert again.same_as(eager) and again.version == 4
    assert again.groups[changed[0]].items.keys() == refitted.items.keys()  # the refit's group, not the old one


def _lines(path: Path) -> list[bytes]:
    return path.read_bytes().split(b"\n")


def test_a_changed_byte_in_any_group_is_refused(four_group_model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(four_group_model, tmp_path / "m.json")
    lines = _lines(path)
    for i in range(2, 6):  # every group line
        damaged = list(lines)
        damaged[i] = damaged[i].replace(b'"converged":true', b'"converged":false', 1)
        assert damaged[i] != lines[i]
        path.write_bytes(b"\n".join(damaged))
        with pytest.raises(ModelFileError, match=r"checksum mismatch\); refusing to serve it"):
            load_model(path).groups[list(four_group_model.groups)[i - 2]]  # found when the group is read
        with pytest.raises(ModelFileError, match=r"checksum mismatch\); refusing to serve it"):
            read_model(path, verify_all=True)  # or at load, on request (the cache asks)


@pytest.mark.parametrize("cut", [1, 100, 5000])
def test_a_truncated_indexed_file_is_refused_at_load(
    four_group_model: PlacementModel, tmp_path: Path, cut: int
) -> None:
    path = save_model(four_group_model, tmp_path / "m.json")
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) - cut])
    with pytest.raises(ModelFileError, match="truncated"):
        load_model(path)


def _rehash(lines: list[bytes]) -> bytes:
    """The file of these header, index and group lines with every checksum recomputed (a deliberate edit)."""
    header, index = json.loads(lines[0]), json.loads(lines[1])
    groups = [g for g in lines[2:] if g]
    offset = 0
    for entry, line in zip(index["groups"], groups, strict=True):
        entry.update(offset=offset, length=len(line), sha256=hashlib.sha256(line).hexdigest())
        offset += len(line) + 1
    index_line = json.dumps(index).encode()
    header["sha256"] = hashlib.sha256(index_line).hexdigest()
    return b"\n".join([json.dumps(header).encode(), index_line, *groups]) + b"\n"


def test_a_malformed_group_fails_on_first_use_naming_it_and_the_others_still_serve(
    four_group_model: PlacementModel, tmp_path: Path
) -> None:
    path = save_model(four_group_model, tmp_path / "m.json", key=None)
    lines = _lines(path)
    group = json.loads(lines[3])
    group["items"][0]["destination"]["weights"] = [2.0] * len(group["items"][0]["destination"]["weights"])
    lines[3] = json.dumps(group).encode()
    path.write_bytes(_rehash(lines))
    loaded = load_model(path, key=None)  # every checksum matches: the damage shows when the group is decoded
    good, bad = list(loaded.groups)[:2]
    with pytest.raises(ModelFileError, match=rf"{re.escape(str(path))}: {re.escape('/'.join(bad))}/.*weights"):
        loaded.groups[bad]
    assert loaded.groups[good].same_as(four_group_model.groups[good])


@pytest.fixture
def eager_collector() -> Any:
    """The cyclic garbage collector on, with a generation-0 threshold of 1 (a collection at nearly every
    allocation of a container); yields a list that gets, for each collection that starts, the names of the
    functions on the stack then."""
    was_on, thresholds = gc.isenabled(), gc.get_threshold()
    started: list[set[str]] = []

    def seen(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started.append({frame.name for frame in traceback.extract_stack()})

    gc.enable()
    gc.set_threshold(1, 10, 10)
    gc.callbacks.append(seen)
    yield started
    gc.callbacks.remove(seen)
    gc.set_threshold(*thresholds)
    if not was_on:
        gc.disable()


def test_no_garbage_collection_runs_while_a_group_is_parsed_and_built(
    four_group_model: PlacementModel, tmp_path: Path, eager_collector: list[set[str]]
) -> None:
    """A group line parses into thousands of containers; the collector would otherwise walk every object the
    process holds several times per decode (a first query's cost would grow with the groups decoded so far)."""
    path = save_model(four_group_model, tmp_path / "m.json", key=None)
    loaded = load_model(path, key=None)
    key = list(loaded.groups)[1]
    inside = {"raw_decode", "_group_from_dict"}
    persistence._group_from_dict(json.loads(_lines(path)[3]))  # outside a decode, collections run in both
    assert {"raw_decode", "_group_from_dict"} <= set().union(*eager_collector), "the threshold should collect"
    eager_collector.clear()
    group = loaded.groups[key]
    assert gc.isenabled()
    assert [names & inside for names in eager_collector if names & inside] == []
    assert group.same_as(four_group_model.groups[key])


def test_the_collector_is_back_on_after_a_failed_decode_and_stays_off_if_it_was(
    four_group_model: PlacementModel, tmp_path: Path, eager_collector: list[int]
) -> None:
    path = save_model(four_group_model, tmp_path / "m.json", key=None)
    lines = _lines(path)
    group = json.loads(lines[3])
    group["relations"][0][2] = [99]
    lines[3] = json.dumps(group).encode()
    path.write_bytes(_rehash(lines))
    loaded = load_model(path, key=None)
    good, bad = list(loaded.groups)[:2]
    with pytest.raises(ModelFileError, match="component indices out of range"):
        loaded.groups[bad]
    assert gc.isenabled()
    gc.disable()
    loaded.groups[good]
    assert not gc.isenabled()  # a caller's choice is kept


def test_index_damage_is_refused_at_load(four_group_model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(four_group_model, tmp_path / "m.json", key=None)
    lines = _lines(path)
    index = json.loads(lines[1])
    index["groups"][1]["items"] = []
    lines[1] = json.dumps(index).encode()
    path.write_bytes(_rehash(lines))
    with pytest.raises(ModelFileError, match="has no object types"):
        load_model(path, key=None)
    index["groups"][1]["key"] = index["groups"][0]["key"]
    index["groups"][1]["items"] = index["groups"][0]["items"]
    lines[1] = json.dumps(index).encode()
    path.write_bytes(_rehash(lines))
    with pytest.raises(ModelFileError, match="appears more than once"):
        load_model(path, key=None)
    index_line = b'{"groups": 3}'
    header = {**json.loads(lines[0]), "sha256": hashlib.sha256(index_line).hexdigest()}
    path.write_bytes(json.dumps(header).encode() + b"\n" + index_line + b"\n")
    with pytest.raises(ModelFileError, match="malformed index"):
        load_model(path, key=None)


def test_a_schema_1_file_still_loads(four_group_model: PlacementModel, tmp_path: Path) -> None:
    payload = json.dumps(model_to_dict(four_group_model), separators=(",", ":")).encode()
    header = {"format": FORMAT, "schema_version": 1, "package_version": "0.1", "sha256": ""}
    header["sha256"] = hashlib.sha256(payload).hexdigest()
    path = tmp_path / "old.json"
    path.write_bytes(json.dumps(header).encode() + b"\n" + payload + b"\n")
    loaded = load_model(path, key=None)
    assert not isinstance(loaded.groups, LazyGroups)
    assert loaded.same_as(four_group_model)


def test_file_size_per_group_is_constant(tmp_path: Path) -> None:
    """Bytes per group do not grow with the number of groups (only the group keys' lengths vary)."""
    demos, _ = load_demonstrations(csv_loader.DEFAULT_DATA)
    model = fit_model(demos, FitConfig(n_jobs=1, method="thesis"))
    one = PlacementModel(
        groups=dict(list(model.groups.items())[:1]), fit_config=model.fit_config, data_sha256="", source=""
    )
    size_one = save_model(one, tmp_path / "one.json").stat().st_size
    size_all = save_model(model, tmp_path / "all.json").stat().st_size
    header_and_index = len(b"\n".join(_lines(tmp_path / "one.json")[:2]))
    per_group_one = size_one - header_and_index
    per_group_all = (size_all - len(b"\n".join(_lines(tmp_path / "all.json")[:2]))) / len(model.groups)
    assert 0.5 < per_group_all / per_group_one < 2.0


# -- resolving group names through the index -------------------------------------------------------------


def _scan_resolve(keys: list[GroupKey], asked: tuple[str, str, str, str], lenient: bool) -> GroupKey | str:
    """The seed's resolution: scan every group, level by level (the reference the index must agree with)."""
    chosen: list[str] = []
    remaining = list(keys)
    try:
        for level, (name, label) in enumerate(zip(asked, ("kitchen", "human", "table", "context"), strict=True)):
            value, _ = placements_module._level(name, (k[level] for k in remaining), label, lenient)
            chosen.append(value)
            remaining = [k for k in remaining if k[level] == value]
    except UnknownNameError as exc:
        return f"error: {exc}"
    return (chosen[0], chosen[1], chosen[2], chosen[3])


_NAMES = st.sampled_from(["A", "a", "B", "b2", "Ä", "ä", "SS", "ß"])


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(_NAMES, _NAMES, _NAMES, _NAMES), min_size=1, max_size=8, unique=True),
    st.lists(st.tuples(*(st.one_of(st.just(""), _NAMES, st.just("zz")) for _ in range(4))), min_size=1, max_size=6),
    st.booleans(),
)
def test_name_index_resolves_as_the_scan_of_every_group(
    keys: list[tuple[str, str, str, str]], requests: list[tuple[str, str, str, str]], lenient: bool
) -> None:
    groups = {key: object() for key in sorted(keys)}
    index = GroupNameIndex(groups)
    stub = Placements.__new__(Placements)
    stub._names = index
    stub.lenient_names = lenient
    stub._warned = set()
    for asked in requests:
        expected = _scan_resolve(sorted(keys), asked, lenient)
        try:
            got: GroupKey | str = stub._resolve(asked)
        except UnknownNameError as exc:
            got = f"error: {exc}"
        assert got == expected, asked


def test_resolution_past_the_memo_takes_the_index(
    monkeypatch: pytest.MonkeyPatch, four_group_model: PlacementModel
) -> None:
    placements = Placements(four_group_model)
    scans: list[int] = []
    real = placements_module._level
    monkeypatch.setattr(placements_module, "_level", lambda *a: scans.append(1) or real(*a))
    key = next(iter(four_group_model.groups))
    letters = "".join(key)
    for spelling in range(5000):  # 5,000 distinct spellings of one group's names: more than the memo holds
        text = "".join(c.upper() if spelling >> (i % 13) & 1 else c.lower() for i, c in enumerate(letters))
        parts, start = [], 0
        for name in key:
            parts.append(text[start : start + len(name)])
            start += len(name)
        assert placements.resolve_group(kitchen=parts[0], human=parts[1], table=parts[2], context=parts[3]) == key
    assert len(placements._resolved) >= 4096
    assert scans == []  # full names: one lookup each, never a level-by-level scan


# -- progress from the first second ----------------------------------------------------------------------


def test_a_large_csv_is_announced_before_it_is_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    from costmap_learning.adapters.cli_common import LARGE_INPUT_BYTES, announce_large_input

    big, small = tmp_path / "big.csv", tmp_path / "small.csv"
    with big.open("wb") as f:
        f.truncate(LARGE_INPUT_BYTES)
    small.write_bytes(b"x")
    announce_large_input(argparse.Namespace(quiet=False), big)
    announce_large_input(argparse.Namespace(quiet=False), small)
    announce_large_input(argparse.Namespace(quiet=True), big)
    announce_large_input(argparse.Namespace(quiet=False), tmp_path / "missing.csv")
    assert capsys.readouterr().err.splitlines() == [f"costmap-learning: reading {big} (4 MB) ..."]


def test_a_parallel_fit_is_announced_at_once(caplog: pytest.LogCaptureFixture) -> None:
    import io
    import logging

    from costmap_learning.adapters.progress import fit_progress

    now = [100.0]
    logger = logging.getLogger("test.progress")
    with caplog.at_level(logging.INFO, logger="test.progress"):
        with fit_progress(io.StringIO(), logger=logger, clock=lambda: now[0]) as progress:
            progress(("k", "h", "t", "c"), 0, 1000)  # at once, not after the interval
            now[0] += 1.0
            progress(("k", "h", "t", "c"), 1, 1000)  # within the interval: no line
    assert [r.getMessage() for r in caplog.records] == ["fitting 1000 group(s) ..."]


def test_fit_scheduler_option_reaches_the_fit(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from costmap_learning.adapters.cli import main
    from costmap_learning.model import cluster

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 0.5)
    code = main(["fit", "--no-cache", "--scheduler", "tcp://127.0.0.1:9", "-q"])
    assert code == 2
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'" in err and "Traceback" not in err


def test_a_loaded_model_reads_from_the_file_it_opened(four_group_model: PlacementModel, tmp_path: Path) -> None:
    import pickle

    path = save_model(four_group_model, tmp_path / "m.json", key=None)
    loaded = load_model(path, key=None)
    other = dataclasses.replace(four_group_model, groups=dict(list(four_group_model.groups.items())[:1]))
    save_model(other, path, key=None)  # replaced atomically, as every save does
    assert loaded.same_as(four_group_model)  # still the groups of the file it opened
    # Sent to another process, a lazy model goes as plain decoded groups (never an open file).
    assert type(pickle.loads(pickle.dumps(load_model(path, key=None).groups))) is dict


def test_a_damaged_cache_entry_is_refitted(tmp_path: Path) -> None:
    from costmap_learning.model.cache import load_or_fit

    _, info = load_or_fit(None, cache_dir=tmp_path)
    assert info.path is not None
    lines = info.path.read_bytes().split(b"\n")
    lines[3] = lines[3].replace(b'"converged":true', b'"converged":false', 1)
    info.path.write_bytes(b"\n".join(lines))
    _, again = load_or_fit(None, cache_dir=tmp_path)
    assert not again.hit


def test_a_worker_that_dies_fails_the_fit_instead_of_hanging(four_groups: Demonstrations) -> None:
    import signal
    import threading

    import psutil

    killed: list[int] = []

    def kill_a_worker(key: GroupKey, done: int, total: int) -> None:
        if done != 1 or killed:
            return
        servers = [c for c in psutil.Process().children() if "forkserver" in " ".join(c.cmdline())]
        workers = [w for s in servers for w in s.children()]
        if workers:
            killed.append(workers[0].pid)
            os.kill(workers[0].pid, signal.SIGKILL)

    outcome: list[object] = []

    def run() -> None:
        try:
            outcome.append(fit_model(four_groups, FitConfig(n_jobs=2, method="thesis"), progress=kill_a_worker))
        except SchedulerError as exc:
            outcome.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=300)
    assert killed, "no worker process found to kill"
    assert not thread.is_alive(), "the fit hung after a worker process died"
    # Killed while fitting a group: a clear error; killed between two groups: the pool replaced it, no loss.
    result = outcome[0]
    if isinstance(result, SchedulerError):
        assert "a worker process of the parallel fit died" in str(result)
    else:
        assert isinstance(result, PlacementModel) and len(result.groups) == 4


_FIT_AND_WAIT = """
import sys
from costmap_learning.config import FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.model.fitting import fit_model

def started(key, done, total):
    if done == 1:
        print("fitting", flush=True)

if __name__ == "__main__":
    demos, _ = load_demonstrations(sys.argv[1])
    fit_model(demos, FitConfig(n_jobs=2, method="thesis"), progress=started)
"""


def test_workers_end_when_the_fitting_process_is_killed(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    import psutil

    csv = tmp_path / "g8.csv"
    generate_demonstrations(large_generator_config(8, seed=1)).write_csv(csv)
    script = tmp_path / "fit_and_wait.py"
    script.write_text(_FIT_AND_WAIT, encoding="utf-8")
    proc = subprocess.Popen([sys.executable, str(script), str(csv)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "fitting"
        servers = [c for c in psutil.Process(proc.pid).children() if "forkserver" in " ".join(c.cmdline())]
        workers = [w for s in servers for w in s.children()]
        assert workers, "no worker processes found"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(w.is_running() and w.status() != "zombie" for w in workers):
            time.sleep(0.2)
        alive = [w.pid for w in workers if w.is_running() and w.status() != psutil.STATUS_ZOMBIE]
        assert not alive, f"worker processes {alive} outlived the killed fit"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_catalogue_given_to_fit_model_reaches_every_group(four_groups: Demonstrations) -> None:
    from costmap_learning.objects import ObjectCatalogue

    spoons_round = ObjectCatalogue.from_tables({"SpoonSoup": {"class": "cutlery", "symmetric": True}})
    config = FitConfig(n_jobs=2, method="regularised")
    default = fit_model(four_groups, config)
    declared = fit_model(four_groups, config, catalogue=spoons_round)
    for key in default.groups:
        assert not default.groups[key].items["SpoonSoup"].destination.yaw_symmetric
        assert declared.groups[key].items["SpoonSoup"].destination.yaw_symmetric
        assert declared.groups[key].items["BowlLarge"].same_as(default.groups[key].items["BowlLarge"])


def test_leaving_a_pool_whose_idle_workers_were_killed_does_not_hang() -> None:
    """An idle worker blocks holding the task queue's lock; killed there, Pool.terminate() used to wait for ever."""
    import signal
    import threading
    import time

    from costmap_learning.model.fitting import _worker_pool

    done: list[bool] = []

    def run() -> None:
        with _worker_pool(2) as pool:
            workers = list(pool._pool)  # type: ignore[attr-defined]
            time.sleep(0.5)  # both idle: one of them is blocked reading the task queue, holding its lock
            for worker in workers:
                os.kill(worker.pid, signal.SIGKILL)
                worker.join(timeout=10)
        done.append(True)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=120)
    assert done, "leaving the pool hung on the lock a killed worker held"


def test_name_columns_are_shared_strings_whichever_loader_made_them(tmp_path: Path) -> None:
    """Both loaders (and any record built from str arrays) hold names as object arrays of one str per name."""
    from costmap_learning.demonstrations.records import STRING_COLUMNS, interned

    generated = generate_demonstrations(large_generator_config(12, seed=3))
    csv = tmp_path / "g.csv"
    generated.write_csv(csv)
    raw, config = csv.read_bytes(), LoaderConfig()
    fast, _ = parse_fast(raw, csv.name, config) or (None, None)
    assert fast is not None
    header, cells = csv_loader.read_csv_cells(raw, csv.name, config)
    slow, _ = csv_loader.demonstrations_from_cells(cells, csv.name, config, episode=config.columns.episode in header)
    for name in STRING_COLUMNS:
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.dtype == object and b.dtype == object, name
        assert a.tolist() == b.tolist(), name
        assert all(type(v) is str for v in a.tolist())
        assert len({id(v) for v in a.tolist()}) == len(set(a.tolist())), f"{name}: one str object per name"
    per_row = sum(getattr(fast, n).nbytes for n in STRING_COLUMNS) / fast.n_rows
    assert per_row == 8 * len(STRING_COLUMNS)  # one reference a column, however long the names
    same = interned(np.array(["b", "a", "b"]))
    assert same.tolist() == ["b", "a", "b"] and same[0] is same[2]
    assert fast.select(fast.object_type == "Cup").object_type.dtype == object
