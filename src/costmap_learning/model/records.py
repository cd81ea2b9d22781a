"""Immutable records of a fitted placement model: model → group → item → costmaps (SPEC 3)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from costmap_learning.config import FitConfig
from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import EmptyModelError

if TYPE_CHECKING:
    from costmap_learning.model.seats import SeatModel

__all__ = ["SCHEMA_VERSION", "CostmapParams", "Group", "Item", "PlacementModel"]

SCHEMA_VERSION = 3
"""Version of the saved-model schema; bump it when a record gains, loses or changes a field.

2: indexed files, one line per group, decoded lazily (:mod:`costmap_learning.model.persistence`); files of
schema 1 still load. 3: the index may record the tables the model was learned in the frames of (poses and
sizes, ``[tables.NAME]``); files of schemas 1 and 2 still load, without tables."""


@dataclass(frozen=True, eq=False)
class CostmapParams:
    """The fitted parameters of one costmap, plus the training data it was fitted on. Arrays are read-only.

    Attributes
    ----------
    means : ndarray, shape (k, 2)
        Component means (x, y), map frame, metres.
    covariances : ndarray, shape (k, 2, 2)
    weights : ndarray, shape (k,)
        Mixture weights, summing to 1.
    orientation_means : ndarray, shape (k,)
        Circular mean yaw per component, in (-pi, pi].
    orientation_variances : ndarray, shape (k,)
        Wrapped-normal variance per component, rad^2.
    points : ndarray, shape (n, 2)
        The training positions.
    yaws : ndarray, shape (n,)
        The training yaws.
    labels : ndarray of int, shape (n,)
        Each training row's most probable component.
    silhouette : dict of int to float
        The silhouette score per tried k; empty when k was fixed.
    converged : bool
        Whether the mixture's EM converged.
    background_weight : float
        Share ``b`` of a uniform background in the position density, in [0, 1); 0 for ``thesis`` fits. The
        background is part of the scored density (:func:`costmap_learning.model.density.position_log_density`),
        never a component sent to planners.
    background_area : float
        Area ``A`` (m^2) the background is spread over, the table's rectangle; 0 without background.
    yaw_background_weight : float
        Share of a uniform yaw density in every component's orientation model, in [0, 1).
    yaw_symmetric : bool
        The type is rotationally symmetric (the object catalogue): its yaw density is uniform.
    """

    means: npt.NDArray[np.float64]
    covariances: npt.NDArray[np.float64]
    weights: npt.NDArray[np.float64]
    orientation_means: npt.NDArray[np.float64]
    orientation_variances: npt.NDArray[np.float64]
    points: npt.NDArray[np.float64]
    yaws: npt.NDArray[np.float64]
    labels: npt.NDArray[np.int64]
    silhouette: dict[int, float]
    converged: bool = True
    background_weight: float = 0.0
    background_area: float = 0.0
    yaw_background_weight: float = 0.0
    yaw_symmetric: bool = False

    def __post_init__(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @property
    def n_components(self) -> int:
        """Number of mixture components."""
        return int(self.weights.shape[0])

    def same_as(self, other: CostmapParams) -> bool:
        """Exact equality of every parameter and of the training data."""
        return (
            self.silhouette == other.silhouette
            and self.converged == other.converged
            and self.background_weight == other.background_weight
            and self.background_area == other.background_area
            and self.yaw_background_weight == other.yaw_background_weight
            and self.yaw_symmetric == other.yaw_symmetric
            and all(
                np.array_equal(getattr(self, name), getattr(other, name))
                for name in (
                    "means",
                    "covariances",
                    "weights",
                    "orientation_means",
                    "orientation_variances",
                    "points",
                    "yaws",
                    "labels",
                )
            )
        )


@dataclass(frozen=True, eq=False)
class Item:
    """What was learned about one object type in one group.

    Attributes
    ----------
    object_type : str
        The VR type name, e.g. ``SpoonSoup``.
    storage, destination : CostmapParams
        Where it is taken from and where it is put.
    storage_location : str
        The most frequent ``from-location`` of the type in the kitchen, over all humans, tables and contexts.
    destination_location : str
        The most frequent ``to-location`` of the item.
    """

    object_type: str
    storage: CostmapParams
    destination: CostmapParams
    storage_location: str
    destination_location: str

    @property
    def n_samples(self) -> int:
        """Training rows of this item."""
        return int(self.destination.points.shape[0])

    def same_as(self, other: Item) -> bool:
        """Exact equality of every field."""
        return (
            self.object_type == other.object_type
            and self.storage_location == other.storage_location
            and self.destination_location == other.destination_location
            and self.storage.same_as(other.storage)
            and self.destination.same_as(other.destination)
        )


@dataclass(frozen=True, eq=False)
class Group:
    """One (kitchen, human, table, context) of the hierarchy.

    Attributes
    ----------
    key : GroupKey
        (kitchen, human, table, context).
    items : Mapping of str to Item
        Keyed by VR object type, sorted by name.
    relations : Mapping of (str, str) to tuple of int
        ``relations[(A, B)][i] == j`` reads "a B that belongs with the A in component i goes in component j".
        Every ordered pair of different types of the group is present; none is reflexive.
    left_out : Mapping of str to int
        Object types with fewer than ``minimum_sample_size`` rows, and their row counts.
    seats : SeatModel or None
        The group's seats, learned by the ``place_settings`` method (:mod:`costmap_learning.model.seats`);
        None for the other methods.
    """

    key: GroupKey
    items: Mapping[str, Item]
    relations: Mapping[tuple[str, str], tuple[int, ...]]
    left_out: Mapping[str, int]
    seats: SeatModel | None = None

    def __post_init__(self) -> None:
        if not self.items:
            raise EmptyModelError(f"group {'/'.join(self.key)} has no object type; it could answer no query")

    def same_as(self, other: Group) -> bool:
        """Exact equality of every field."""
        return (
            self.key == other.key
            and list(self.items) == list(other.items)
            and all(self.items[t].same_as(other.items[t]) for t in self.items)
            and dict(self.relations) == dict(other.relations)
            and dict(self.left_out) == dict(other.left_out)
            and (self.seats is None) == (other.seats is None)
            and (self.seats is None or other.seats is None or self.seats.same_as(other.seats))
        )


@dataclass(frozen=True, eq=False)
class PlacementModel:
    """A fitted model of where things go, for every group of the demonstrations.

    Attributes
    ----------
    groups : Mapping of GroupKey to Group
        Sorted by key.
    fit_config : FitConfig
        The parameters it was fitted with.
    data_sha256 : str
        Hash of the demonstration file's bytes.
    source : str
        Where the demonstrations came from.
    version : int
        The served model's version, increasing with every refit that a live node swaps in
        (:mod:`costmap_learning.model.live`); 0 for a model that was fitted once. Not compared by
        :meth:`same_as`, which compares what was learned.
    """

    groups: Mapping[GroupKey, Group]
    fit_config: FitConfig
    data_sha256: str
    source: str
    version: int = 0

    def __post_init__(self) -> None:
        if not self.groups:
            raise EmptyModelError("a placement model needs at least one group; this one could answer no query")

    def same_as(self, other: PlacementModel) -> bool:
        """Exact equality of every parameter (the source path may differ)."""
        return (
            self.fit_config == other.fit_config
            and self.data_sha256 == other.data_sha256
            and list(self.groups) == list(other.groups)
            and all(self.groups[k].same_as(other.groups[k]) for k in self.groups)
        )
