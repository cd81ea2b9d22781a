"""A model fitted from a store is cached under the store's content version, not a file hash."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from costmap_learning.config import Config, FitConfig, LoaderConfig
from costmap_learning.demonstrations import DEFAULT_DATA
from costmap_learning.model.cache import cache_entry, fit_and_cache_store, fit_from_file, load_or_fit_store
from costmap_learning.store import DemonstrationStore, open_store

CONFIG = Config(fit=FitConfig(n_jobs=1))


@pytest.fixture(autouse=True)
def _cache_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "env-cache"))


@pytest.fixture
def small_csv(tmp_path: Path) -> Path:
    """One group of the bundled data (quick to fit)."""
    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    first = lines[1].split(",")
    kept = [r for r in lines[1:] if r.split(",")[1:3] == first[1:3]]
    path = tmp_path / "small.csv"
    path.write_text("\n".join([lines[0], *kept]) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def store(tmp_path: Path, small_csv: Path) -> DemonstrationStore:
    s = open_store(tmp_path / "store.db")
    s.import_csv(small_csv)
    return s


def test_a_store_model_is_cached_under_its_content_version(
    store: DemonstrationStore, small_csv: Path, tmp_path: Path
) -> None:
    cache = tmp_path / "cache"
    first, info1 = load_or_fit_store(store, CONFIG, cache_dir=cache)
    assert not info1.hit and info1.reason == "no cache entry"
    assert first.data_sha256 == store.content_version()
    assert info1.path == cache_entry(store.content_version(), CONFIG, cache)
    assert info1.load_summary == f"store {store.url}: kept {store.count()} of {store.count()} rows, dropped none"
    second, info2 = load_or_fit_store(store, CONFIG, cache_dir=cache)
    assert info2.hit and info2.path == info1.path and second.same_as(first)
    assert info2.load_summary == info1.load_summary
    # The same rows fitted from the CSV give the same model: only the cache key differs.
    assert first.same_as(
        dataclasses.replace(fit_from_file(small_csv, CONFIG)[0], data_sha256=first.data_sha256, source=first.source)
    )


def test_new_rows_are_a_miss_and_refit(store: DemonstrationStore, small_csv: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _, info1 = load_or_fit_store(store, CONFIG, cache_dir=cache)
    row = small_csv.read_text().splitlines()[1].split(",")
    header = small_csv.read_text().splitlines()[0].split(",")
    store.add_rows([dict(zip(header, row, strict=True))], source="test")
    model, info2 = load_or_fit_store(store, CONFIG, cache_dir=cache)
    assert not info2.hit and info2.path != info1.path
    assert model.data_sha256 == store.content_version()
    assert sum(i.n_samples for g in model.groups.values() for i in g.items.values()) == store.count()
    # A re-import adds nothing, keeps the version, and hits.
    store.import_csv(small_csv)
    assert load_or_fit_store(store, CONFIG, cache_dir=cache)[1].hit


def test_fit_and_cache_store_fits_anew_and_stores(store: DemonstrationStore, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    model, report = fit_and_cache_store(store, CONFIG, cache_dir=cache)
    assert report.rows_kept == store.count()
    cached, info = load_or_fit_store(store, CONFIG, cache_dir=cache)
    assert info.hit and cached.same_as(model)
    _, info = load_or_fit_store(
        store, dataclasses.replace(CONFIG, fit=FitConfig(n_jobs=1, random_state=1)), cache_dir=cache
    )
    assert not info.hit  # other fit parameters, another entry
    fit_and_cache_store(store, CONFIG, cache_dir=tmp_path / "none", use_cache=False)
    assert not (tmp_path / "none").exists()


def test_the_key_uses_the_stores_loader_settings(tmp_path: Path, small_csv: Path) -> None:
    cache = tmp_path / "cache"
    with (
        open_store(tmp_path / "a.db") as plain,
        open_store(tmp_path / "b.db", loader=LoaderConfig(missing_marker="?")) as other,
    ):
        plain.import_csv(small_csv)
        other.import_csv(small_csv)
        assert plain.content_version() == other.content_version()
        _, info1 = load_or_fit_store(plain, CONFIG, cache_dir=cache)
        _, info2 = load_or_fit_store(other, CONFIG, cache_dir=cache)
        assert not info2.hit and info2.path != info1.path
