"""Answering queries: symbolic locations and costmaps from a fitted model (SPEC 4)."""

from costmap_learning.query.answer import (
    Box,
    Component,
    CostmapAnswer,
    IgnoredObject,
    Orientation,
    Raster,
    Relation,
    Step,
)
from costmap_learning.query.placements import PlacedObject, Placements
from costmap_learning.query.vocabulary import Vocabulary

__all__ = [
    "Box",
    "Component",
    "CostmapAnswer",
    "IgnoredObject",
    "Orientation",
    "PlacedObject",
    "Placements",
    "Raster",
    "Relation",
    "Step",
    "Vocabulary",
]
