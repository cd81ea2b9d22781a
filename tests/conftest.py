"""Shared fixtures: the real data (skipped when absent), the bundled data, seeded generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from costmap_learning.config import Config
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements

REPO = Path(__file__).resolve().parents[1]
REAL_DATA = REPO.parent / "shared" / "data" / "vr_table_setting_thomas.csv"


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, so every random test is reproducible."""
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def real_data() -> Path:
    """The real demonstrations in ../shared/data; tests that need them skip when they are absent."""
    if not REAL_DATA.is_file():
        pytest.skip(f"real demonstration data not found at {REAL_DATA} (../shared/data beside the repository)")
    return REAL_DATA


@pytest.fixture(scope="session")
def real_model(real_data: Path) -> PlacementModel:
    """The real data, fitted with the default configuration."""
    model, _ = fit_from_file(real_data, Config())
    return model


@pytest.fixture(scope="session")
def real_placements(real_model: PlacementModel) -> Placements:
    """The query API over the real model."""
    return Placements(real_model)


@pytest.fixture(scope="session")
def bundled_model() -> PlacementModel:
    """The bundled generated data, fitted with the default configuration."""
    model, _ = fit_from_file(None, Config())
    return model


@pytest.fixture(scope="session")
def bundled_placements(bundled_model: PlacementModel) -> Placements:
    """The query API over the bundled model."""
    return Placements(bundled_model)
