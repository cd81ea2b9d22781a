"""The model cache: a second start skips fitting; stale, truncated or tampered entries are never served."""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import re
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.config import Config, FitConfig, LoaderConfig
from costmap_learning.demonstrations import DEFAULT_DATA
from costmap_learning.model.cache import cache_key, default_cache_dir, fit_and_cache, fit_from_file, load_or_fit
from costmap_learning.model.persistence import load_model

CACHE_LOGGER = "costmap_learning.model.cache"


@pytest.fixture(autouse=True)
def _cache_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Never touch ~/.cache, even when a test forgets its cache_dir."""
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "env-cache"))


@pytest.fixture
def small_csv(tmp_path: Path) -> Path:
    """One group of the bundled data (quick to fit), as a CSV of its own."""
    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    header, rows = lines[0], lines[1:]
    first = rows[0].split(",")
    kept = [r for r in rows if r.split(",")[1] == first[1] and r.split(",")[2] == first[2]]
    assert 50 < len(kept) < len(rows)
    path = tmp_path / "small.csv"
    path.write_text("\n".join([header, *kept]) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def cache_dir(tmp_path: Path) -> Path:
    return tmp_path / "cache"


def test_second_call_is_a_hit(small_csv: Path, cache_dir: Path) -> None:
    first, info1 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info1.hit is False
    assert info1.reason == "no cache entry"
    assert info1.path is not None and info1.path.is_file()
    assert info1.path.parent == cache_dir
    assert info1.path.name.endswith(".model.json")
    second, info2 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info2.hit is True
    assert info2.path == info1.path
    assert second.same_as(first)
    assert list(cache_dir.iterdir()) == [info1.path]


def test_hit_equals_a_fresh_fit(small_csv: Path, cache_dir: Path) -> None:
    load_or_fit(small_csv, cache_dir=cache_dir)
    cached, info = load_or_fit(small_csv, cache_dir=cache_dir)
    fresh, _ = fit_from_file(small_csv)
    assert info.hit
    assert cached.same_as(fresh)


def test_changed_data_is_a_miss(small_csv: Path, cache_dir: Path) -> None:
    _, info1 = load_or_fit(small_csv, cache_dir=cache_dir)
    with small_csv.open("a", encoding="utf-8") as f:
        f.write(small_csv.read_text(encoding="utf-8").splitlines()[1] + "\n")  # a copy of the first row
    model, info2 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info2.hit is False
    assert info2.path != info1.path
    assert info1.path is not None and info1.path.is_file()  # the old entry is left alone
    assert sum(item.n_samples for item in model.groups[next(iter(model.groups))].items.values()) > 0
    _, info3 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info3.hit and info3.path == info2.path


def test_cache_key_depends_on_data_and_model_parameters() -> None:
    base = cache_key("a" * 64, Config())
    assert re.fullmatch(r"[0-9a-f]{64}", base)
    assert base == cache_key("a" * 64, Config())
    assert cache_key("b" * 64, Config()) != base
    assert cache_key("a" * 64, Config(fit=FitConfig(random_state=1))) != base
    assert cache_key("a" * 64, Config(fit=FitConfig(k_max=5))) != base
    assert cache_key("a" * 64, Config(loader=LoaderConfig(missing_marker="?"))) != base
    # the worker count does not change the model, so it shares the entry
    assert cache_key("a" * 64, Config(fit=FitConfig(n_jobs=1))) == base


def test_changed_random_state_is_a_different_entry(small_csv: Path, cache_dir: Path) -> None:
    model0, info0 = load_or_fit(small_csv, Config(), cache_dir=cache_dir)
    config1 = Config(fit=FitConfig(random_state=1))
    model1, info1 = load_or_fit(small_csv, config1, cache_dir=cache_dir)
    assert info1.hit is False
    assert info1.path != info0.path
    assert model1.fit_config.random_state == 1 and model0.fit_config.random_state == 0
    _, again = load_or_fit(small_csv, config1, cache_dir=cache_dir)
    assert again.hit and again.path == info1.path


def test_n_jobs_shares_the_entry(small_csv: Path, cache_dir: Path) -> None:
    _, info0 = load_or_fit(small_csv, Config(fit=FitConfig(n_jobs=2)), cache_dir=cache_dir)
    _, info1 = load_or_fit(small_csv, Config(fit=FitConfig(n_jobs=1)), cache_dir=cache_dir)
    assert info1.hit and info1.path == info0.path


def test_truncated_entry_is_refitted_and_replaced(
    small_csv: Path, cache_dir: Path, caplog: pytest.LogCaptureFixture
) -> None:
    original, info = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info.path is not None
    raw = info.path.read_bytes()
    info.path.write_bytes(raw[: len(raw) // 2])
    with caplog.at_level(logging.WARNING, logger=CACHE_LOGGER):
        model, info2 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info2.hit is False
    assert info2.path == info.path
    assert info2.reason.startswith("cache entry refused")
    assert "truncated" in info2.reason
    warnings = [r for r in caplog.records if r.name == CACHE_LOGGER and r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert "refitting" in warnings[0].getMessage()
    assert model.same_as(original)
    # the file was replaced by a valid one, and the next start is a hit
    assert info.path.read_bytes() != raw[: len(raw) // 2]
    assert load_model(info.path).same_as(original)
    _, info3 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info3.hit


def test_tampered_entry_is_refitted_and_replaced(
    small_csv: Path, cache_dir: Path, caplog: pytest.LogCaptureFixture
) -> None:
    original, info = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info.path is not None
    text = info.path.read_text(encoding="utf-8")
    match = re.search(r'"means":\[\[(-?)(\d)', text)
    assert match is not None
    pos = match.start(2)
    tampered = text[:pos] + str((int(text[pos]) + 5) % 10) + text[pos + 1 :]
    info.path.write_text(tampered, encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger=CACHE_LOGGER):
        model, info2 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info2.hit is False
    assert "checksum" in info2.reason
    assert any("checksum" in r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    # what is served is the fit, not the tampered parameters
    assert model.same_as(original)
    assert info.path.read_text(encoding="utf-8") != tampered
    assert load_model(info.path).same_as(original)


def test_entry_of_other_data_is_never_served(
    small_csv: Path, tmp_path: Path, cache_dir: Path, caplog: pytest.LogCaptureFixture
) -> None:
    other = tmp_path / "other.csv"
    lines = small_csv.read_text(encoding="utf-8").splitlines()
    other.write_text("\n".join(lines[:-5]) + "\n", encoding="utf-8")
    model_a, info_a = load_or_fit(small_csv, cache_dir=cache_dir)
    model_b, info_b = load_or_fit(other, cache_dir=cache_dir)
    assert info_a.path is not None and info_b.path is not None and info_a.path != info_b.path
    info_b.path.write_bytes(info_a.path.read_bytes())  # a valid model file under the wrong key
    with caplog.at_level(logging.WARNING, logger=CACHE_LOGGER):
        served, info = load_or_fit(other, cache_dir=cache_dir)
    assert info.hit is False
    assert info.reason == "cache entry belongs to other data or parameters"
    assert any("other data" in r.getMessage() for r in caplog.records)
    assert served.same_as(model_b)
    assert not served.same_as(model_a)
    assert load_model(info_b.path).same_as(model_b)


def test_cache_disabled_writes_nothing(small_csv: Path, cache_dir: Path) -> None:
    model, info = load_or_fit(small_csv, cache_dir=cache_dir, use_cache=False)
    assert info.hit is False and info.path is None and info.reason == "cache disabled"
    assert not cache_dir.exists()
    assert model.groups


def test_unwritable_cache_still_gives_a_model(
    small_csv: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    not_a_dir = tmp_path / "a-file"
    not_a_dir.write_text("", encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger=CACHE_LOGGER):
        model, info = load_or_fit(small_csv, cache_dir=not_a_dir)
    assert model.groups
    assert info.path is None and info.hit is False
    assert info.reason.startswith("cache not writable")
    assert any("cannot write model cache" in r.getMessage() for r in caplog.records)


def test_env_var_sets_the_default_cache_dir(small_csv: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "from-env"))
    assert default_cache_dir() == tmp_path / "from-env"
    _, info = load_or_fit(small_csv)
    assert info.path is not None and info.path.parent == tmp_path / "from-env"


def test_default_cache_dir_falls_back_to_xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COSTMAP_LEARNING_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "costmap_learning"


def test_missing_data_file_is_a_data_error(tmp_path: Path, cache_dir: Path) -> None:
    from costmap_learning.errors import DataFileError

    with pytest.raises(DataFileError, match="does not exist"):
        load_or_fit(tmp_path / "absent.csv", cache_dir=cache_dir)
    assert not cache_dir.exists()


def test_the_streamed_hash_is_the_hash_of_the_bytes(tmp_path: Path) -> None:
    from costmap_learning.demonstrations.csv_loader import read_data_file
    from costmap_learning.model.cache import _file_sha256

    rng = np.random.default_rng(0)
    for size in (0, 1, (1 << 20) - 1, 1 << 20, (3 << 20) + 7):  # empty, within, at and past the 1 MiB chunks
        path = tmp_path / f"f{size}.csv"
        path.write_bytes(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        assert _file_sha256(path) == read_data_file(path)[1] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_an_unreadable_data_path_is_the_loaders_error(tmp_path: Path, cache_dir: Path) -> None:
    from costmap_learning.errors import DataFileError

    with pytest.raises(DataFileError, match="is a directory"):
        load_or_fit(tmp_path, cache_dir=cache_dir)
    assert not cache_dir.exists()


def test_a_file_changed_between_hash_and_fit_is_cached_under_the_bytes_fitted(
    small_csv: Path, cache_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from costmap_learning.model import cache

    original = small_csv.read_bytes()
    monkeypatch.setattr(cache, "_file_sha256", lambda path: hashlib.sha256(original).hexdigest())
    with small_csv.open("a", encoding="utf-8") as f:  # changed after it was hashed, before it is read
        f.write(original.decode().splitlines()[1] + "\n")
    model, info = load_or_fit(small_csv, cache_dir=cache_dir)
    fitted = hashlib.sha256(small_csv.read_bytes()).hexdigest()
    assert not info.hit and model.data_sha256 == fitted
    assert info.path == cache.cache_entry(fitted, Config(), cache_dir) and info.path.is_file()
    monkeypatch.undo()
    again, info2 = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info2.hit and info2.path == info.path and again.same_as(model)


def test_loader_settings_are_part_of_the_key(small_csv: Path, cache_dir: Path) -> None:
    _, info0 = load_or_fit(small_csv, cache_dir=cache_dir)
    config = dataclasses.replace(Config(), loader=LoaderConfig(missing_marker="?"))
    _, info1 = load_or_fit(small_csv, config, cache_dir=cache_dir)
    assert info1.hit is False and info1.path != info0.path


def test_max_abs_coordinate_is_part_of_the_key() -> None:
    assert cache_key("a" * 64, Config(loader=LoaderConfig(max_abs_coordinate=5.0))) != cache_key("a" * 64, Config())


# -- the load summary -----------------------------------------------------------------------------------------


@pytest.fixture
def csv_with_drops(small_csv: Path, tmp_path: Path) -> Path:
    """The small CSV with two rows whose to-x is the missing-value marker."""
    lines = small_csv.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    column = header.index("to-x")
    for i in (1, 2):
        cells = lines[i].split(",")
        cells[column] = "NIL"
        lines[i] = ",".join(cells)
    path = tmp_path / "drops.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_load_summary_on_a_fit_and_on_a_hit(csv_with_drops: Path, cache_dir: Path) -> None:
    _, miss = load_or_fit(csv_with_drops, cache_dir=cache_dir)
    _, hit = load_or_fit(csv_with_drops, cache_dir=cache_dir)
    assert miss.hit is False and hit.hit is True
    assert miss.load_summary is not None
    assert re.fullmatch(
        rf"{re.escape(str(csv_with_drops))}: kept \d+ of \d+ rows, dropped 2 \(missing value in 'to-x' 2\)",
        miss.load_summary,
    )
    assert hit.load_summary == miss.load_summary


def test_load_summary_on_a_hit_names_the_file_as_given(csv_with_drops: Path, tmp_path: Path, cache_dir: Path) -> None:
    _, first = load_or_fit(csv_with_drops, cache_dir=cache_dir)
    copy = tmp_path / "copy.csv"
    copy.write_bytes(csv_with_drops.read_bytes())
    _, hit = load_or_fit(copy, cache_dir=cache_dir)
    assert hit.hit and hit.path == first.path
    assert hit.load_summary is not None and hit.load_summary.startswith(f"{copy}: kept ")


def test_load_summary_without_cache_and_with_an_unwritable_one(csv_with_drops: Path, tmp_path: Path) -> None:
    _, off = load_or_fit(csv_with_drops, use_cache=False)
    assert off.load_summary is not None and "dropped 2" in off.load_summary
    not_a_dir = tmp_path / "a-file"
    not_a_dir.write_text("", encoding="utf-8")
    _, failed = load_or_fit(csv_with_drops, cache_dir=not_a_dir)
    assert failed.load_summary == off.load_summary


def test_entry_without_load_summary_is_refitted(small_csv: Path, cache_dir: Path) -> None:
    from costmap_learning.model.persistence import save_model

    model, info = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info.path is not None
    save_model(model, info.path)  # as an older version wrote it: no summary in the header
    _, again = load_or_fit(small_csv, cache_dir=cache_dir)
    assert again.hit is False and again.reason == "cache entry has no load summary"
    assert again.load_summary is not None
    _, third = load_or_fit(small_csv, cache_dir=cache_dir)
    assert third.hit is True


# -- fit_and_cache and progress -----------------------------------------------------------------------------


def test_fit_and_cache_fills_the_cache(small_csv: Path, cache_dir: Path) -> None:
    model, report = fit_and_cache(small_csv, cache_dir=cache_dir)
    assert report.rows_kept > 0
    cached, info = load_or_fit(small_csv, cache_dir=cache_dir)
    assert info.hit is True
    assert cached.same_as(model)
    assert info.load_summary == report.summary()


def test_fit_and_cache_refits_even_with_a_valid_entry(small_csv: Path, cache_dir: Path) -> None:
    calls: list[int] = []
    load_or_fit(small_csv, cache_dir=cache_dir)
    fit_and_cache(small_csv, cache_dir=cache_dir, progress=lambda key, done, total: calls.append(done))
    assert calls == [1]


def test_fit_and_cache_uses_the_default_cache_dir(small_csv: Path, tmp_path: Path) -> None:
    fit_and_cache(small_csv)
    _, info = load_or_fit(small_csv)
    assert info.hit and info.path is not None and info.path.parent == tmp_path / "env-cache"


def test_fit_and_cache_with_an_unwritable_cache_returns_the_model(
    small_csv: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    not_a_dir = tmp_path / "a-file"
    not_a_dir.write_text("", encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger=CACHE_LOGGER):
        model, _ = fit_and_cache(small_csv, cache_dir=not_a_dir)
    assert model.groups
    assert any("cannot write model cache" in r.getMessage() for r in caplog.records)


def test_load_or_fit_reports_progress_only_when_it_fits(small_csv: Path, cache_dir: Path) -> None:
    calls: list[tuple[int, int]] = []
    load_or_fit(small_csv, cache_dir=cache_dir, progress=lambda key, done, total: calls.append((done, total)))
    assert calls == [(1, 1)]
    load_or_fit(small_csv, cache_dir=cache_dir, progress=lambda key, done, total: calls.append((done, total)))
    assert calls == [(1, 1)]
    load_or_fit(small_csv, use_cache=False, progress=lambda key, done, total: calls.append((done, total)))
    assert calls == [(1, 1), (1, 1)]
