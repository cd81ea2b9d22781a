"""The model: costmaps fitted per group and object type, their relations, persistence and cache (SPEC 3).

Importing this package does not import scikit-learn; only fitting does (``model.fitting``,
``model.costmap``), so loading a saved model and answering queries start fast.
"""

from costmap_learning.model.cache import CacheInfo, fit_and_cache, fit_from_file, load_or_fit
from costmap_learning.model.persistence import ModelFileInfo, load_model, read_model, save_model
from costmap_learning.model.records import SCHEMA_VERSION, CostmapParams, Group, Item, PlacementModel

__all__ = [
    "SCHEMA_VERSION",
    "CacheInfo",
    "CostmapParams",
    "Group",
    "Item",
    "ModelFileInfo",
    "PlacementModel",
    "fit_and_cache",
    "fit_from_file",
    "load_model",
    "load_or_fit",
    "read_model",
    "save_model",
]
