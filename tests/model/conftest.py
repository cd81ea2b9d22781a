"""Model tests run without a model key unless they set one, whatever the developer's environment holds."""

from __future__ import annotations

import pytest

from costmap_learning.model.signing import ENV_KEY, ENV_KEY_FILE


@pytest.fixture(autouse=True)
def _no_model_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_KEY, raising=False)
    monkeypatch.delenv(ENV_KEY_FILE, raising=False)
