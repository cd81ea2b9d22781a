"""The configured object catalogue (the vocabulary file's ``[objects.*]`` tables) reaches every fit."""

from __future__ import annotations

from pathlib import Path

from costmap_learning.config import Config, FitConfig
from costmap_learning.model.cache import cache_entry, load_or_fit

VOCABULARY = """
[types]
SPOON = ["SpoonSoup"]

[objects.SpoonSoup]
symmetric = true

[objects.Cup]
symmetric = false
"""


def test_a_vocabulary_file_decides_which_types_get_a_uniform_yaw(tmp_path: Path) -> None:
    vocabulary = tmp_path / "vocabulary.toml"
    vocabulary.write_text(VOCABULARY, encoding="utf-8")
    fit = FitConfig(method="regularised", n_jobs=1)
    default, declared = Config(fit=fit), Config(fit=fit, vocabulary=vocabulary)
    plain, _ = load_or_fit(None, default, cache_dir=tmp_path / "cache")
    model, _ = load_or_fit(None, declared, cache_dir=tmp_path / "cache")
    for before, after in zip(plain.groups.values(), model.groups.values(), strict=True):
        assert not before.items["SpoonSoup"].destination.yaw_symmetric
        assert before.items["Cup"].destination.yaw_symmetric
        assert after.items["SpoonSoup"].destination.yaw_symmetric
        assert not after.items["Cup"].destination.yaw_symmetric
    # a different catalogue is a different model, so it has a cache entry of its own
    assert cache_entry("x", default) != cache_entry("x", declared)
