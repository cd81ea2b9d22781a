"""The config's ``[store]`` table."""

from __future__ import annotations

from pathlib import Path

import pytest

from costmap_learning.config import Config, StoreConfig, load_config
from costmap_learning.errors import ConfigError


def test_store_url_from_the_config(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    assert load_config(None).store == StoreConfig(url="") == Config().store
    config.write_text('[store]\nurl = "data/demos.db"\n')
    assert load_config(config).store.url == str((tmp_path / "data" / "demos.db").resolve())  # relative to the file
    for url in ("sqlite:///abs/demos.db", "postgresql://costmap@localhost:5432/demos"):
        config.write_text(f'[store]\nurl = "{url}"\n')
        assert load_config(config).store.url == url


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[store]\nurl = 5\n", r"\[store\]\.url: expected str, got 5"),
        ('[store]\nulr = "x.db"\n', r"\[store\]: unknown key\(s\) \['ulr'\]; known keys are \['url'\]"),
        ('store = "x.db"\n', r"\[store\]: expected a table, got str"),
    ],
)
def test_bad_store_settings_name_the_table_and_key(tmp_path: Path, text: str, message: str) -> None:
    config = tmp_path / "c.toml"
    config.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(config)
