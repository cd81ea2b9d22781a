"""Seats: the place settings of a group, learned jointly from all its setting items (issue 11 §1, §4).

A *setting item* is an object of class ``dishes``, ``cutlery`` or ``drinkware`` (the object catalogue,
:mod:`costmap_learning.objects`); ``shared food`` and ``other`` are not part of a setting.

The model
---------
A group has seats ``s = 0..k-1``. Each seat has a frame: its origin ``o_s`` on an edge of the table rectangle,
where the person sits, and its *forward* axis pointing into the table, along the seat's ``facing`` yaw; *left*
is the seated person's left (``facing + pi/2``). An offset ``(forward, left)`` in a seat frame is, in the map
frame::

    x = o_s.x + forward * cos(facing) - left * sin(facing)
    y = o_s.y + forward * sin(facing) + left * cos(facing)

and a relative yaw ``r`` is the map yaw ``facing + r``. Every setting type ``t`` has one offset ``mu_t`` and one
2x2 spread ``Sigma_t`` in the seat frame, pooled over all seats, and one relative yaw model. An item of type
``t`` set at seat ``s`` lies at ``o_s + R_s mu_ts`` with covariance ``R_s Sigma_t R_s^T``, where ``mu_ts`` is the
pooled offset moved towards what was seen at that seat: ``mu_ts = (n_ts m_ts + kappa mu_t) / (n_ts + kappa)``
(``m_ts`` the mean of the ``n_ts`` items of ``t`` seen at ``s``, ``kappa`` = ``pseudo_count``), so a sparse seat
borrows from the pool and a well-demonstrated seat keeps its own deviation. A type with few rows borrows from its
class in the same way: its pooled offset and spread are shrunk towards its class's with ``class_pseudo_count``
pseudo-rows.

The origin's position along its edge is fixed by the *anchor*: the person sits in front of the largest dish
(the setting type with the largest footprint, a plate when there is one), so the anchor's pooled ``left``
offset is 0.

Fitting
-------
For each seat count ``k`` in ``1..k_max`` the seats are fitted by hard EM (a classification likelihood):
k-means centres of the setting items' positions start the seats (the nearest edge of each centre, the centre
projected onto it); then, in turn, every seat's origin is re-estimated from its items, the offsets and spreads
are re-estimated, and every item is re-assigned to the seat where its type's predicted position is most probable
(Mahalanobis distance, log-determinant and the seat's share). When the data has episodes, the items of one type
in one episode go to distinct seats (an optimal assignment, :func:`scipy.optimize.linear_sum_assignment`) and
``k`` is at least the largest number of such items. ``k`` is chosen by BIC. The seat's share is the number of
settings made at it (episodes that used it; without episodes, the count of its most frequent type) over all.

The spread floor and widening, the yaw floors and backgrounds, and how a started setting's next object follows
its placed items (a shift, or the setting kernel :func:`kernel_shift`) are then chosen by an inner
cross-validation over the setting items; each inner fold's seats are fitted afresh on its own training items
(the same start and hard EM with the chosen ``k``), so no fold sees its held-out items through its seats.

All positions are in the frame of the rows (the map frame unless the rows were moved into a table's frame),
metres; yaws radians in (-pi, pi].
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from costmap_learning.circular import MIN_RESULTANT, MIN_VARIANCE, circular_mean_variance, wrap_angle, wrap_angles
from costmap_learning.config import FitConfig, TableRect
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import ConfigError, ModelFileError, NotFittedError, QueryError
from costmap_learning.model.density import checked_rows, wrapped_normal_log_pdf
from costmap_learning.model.methods import BACKGROUND_WEIGHTS
from costmap_learning.model.records import CostmapParams, Item
from costmap_learning.objects import ObjectCatalogue

__all__ = [
    "PLACE_SETTINGS",
    "SETTING_CLASSES",
    "SIDES",
    "SeatEstimator",
    "SeatFrame",
    "SeatModel",
    "SeatOffset",
    "fit_place_settings",
    "is_setting_class",
    "nearest_side",
    "seat_base",
    "seat_costmap",
    "seat_model_from_dict",
    "seat_model_to_dict",
    "seat_table",
]

SETTING_CLASSES: tuple[str, ...] = ("dishes", "cutlery", "drinkware")
"""Object classes whose objects make up a place setting; any of them placed starts a setting."""

SIDES: Mapping[str, float] = MappingProxyType(
    {"x_max": math.pi, "x_min": 0.0, "y_min": math.pi / 2.0, "y_max": -math.pi / 2.0}
)
"""The table's edges and the yaw that faces into the table from each (``x_max``: the edge at ``x = x_max``)."""

MIN_SPREAD = 0.01
"""Smallest standard deviation, metres, of a type's placement about its offset, while the seats are found."""

SPREAD_FLOORS: tuple[float, ...] = (0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05, 0.07)
"""Candidate floors, metres (a standard deviation), of a type's placement spread about its seat offset; one is
chosen per group by cross-validation inside the rows given to the fit (:data:`INNER_FOLDS`)."""

SPREAD_SCALES: tuple[float, ...] = (1.0, 1.25, 1.5, 2.0)
"""Candidate factors by which every seat spread is widened after the floor (real placements have heavier tails
than one Gaussian per seat), one for the seat frame's forward variance and one for its left variance (along the
table edge, where the person's seat itself moves); chosen with the floor by the same inner cross-validation."""

SEAT_SPREAD_PSEUDO_COUNTS: tuple[float, ...] = (math.inf, 30.0, 10.0, 3.0)
"""Candidate pseudo-items with which a seat's own spread factor is shrunk towards 1: a seat whose items scatter
more (or less) about their offsets than its types' spreads say keeps a factor
``(sum_i d_i^2 / 2 + nu) / (n_s + nu)`` on all its spreads (``d_i`` the Mahalanobis distance of its item ``i``,
``n_s`` its items); ``inf``: no seat's own factor. Chosen with the floor and scales by the same inner
cross-validation."""

YAW_SPREAD_FLOORS: tuple[float, ...] = (0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3)
"""Candidate floors, radians (a standard deviation), of a setting type's relative-yaw spread, in steps of about
1.5x; one is chosen per class (its non-symmetric types together; a symmetric type alone) by the same inner
cross-validation."""

YAW_BACKGROUNDS: tuple[float, ...] = (0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3)
"""Candidate shares of a setting type's uniform yaw background, in steps of about 1.5x; chosen with the floor, per
class, by the inner cross-validation."""

SHIFT_PRIORS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
"""Candidate pseudo-items at no shift of a started setting's next object (:mod:`costmap_learning.query.settings`)."""

SHIFT_REACHES: tuple[float, ...] = (0.05, 0.1, 0.2, math.inf)
"""Candidate length scales, metres, of how much a placed item's residual counts for the next object."""

NEIGHBOUR_BANDWIDTHS: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05, 0.1)
"""Candidate bandwidths, metres, of the next object's setting kernel (:func:`kernel_shift`): chosen, or the
parametric shift (:data:`SHIFT_PRIORS` x :data:`SHIFT_REACHES`) instead, by the same inner cross-validation."""

NEIGHBOUR_SLOPES: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
"""Candidate slopes of the setting kernel (:func:`kernel_shift`): how much of the started setting's offset from
its kernel neighbours' settings the next object follows (0: the neighbours' own answer; 1: the setting moved
as a whole); chosen with the bandwidth by the same inner cross-validation."""

DEFAULT_SHIFT_PRIOR = 0.5
"""The shift prior of seat models saved before it was chosen by cross-validation (and with too few items)."""

DEFAULT_SHIFT_REACH = 0.1
"""The shift reach, metres, of seat models saved before it was chosen by cross-validation."""

NEIGHBOUR_RADIUS = 0.35
"""Metres: without episodes, the items of one setting are taken to be the nearest item of each other type at the
same seat within this distance (a place setting's extent: a 28 cm plate with cutlery and a glass beside it)."""

KMEANS_INIT = 4
"""k-means++ starts of the k-means that starts the seats (the best one is kept)."""

INNER_FOLDS = 3
"""Folds of the cross-validation over the setting items given to the fit that chooses the floors."""

YAW_EM_STEPS = 3
"""EM steps that fit a relative-yaw wrapped normal under its yaw background."""

MIN_YAW_VARIANCE = 0.01**2
"""Smallest relative-yaw variance, rad^2."""

MIN_SEAT_SPACING = 0.4
"""Smallest distance, metres, between two seats on the same edge: a seated person needs that much of it."""


def is_setting_class(object_class: str) -> bool:
    """Whether objects of ``object_class`` belong to a place setting (dishes, cutlery, drinkware)."""
    return object_class in SETTING_CLASSES


def nearest_side(table: TableRect, x: float, y: float) -> str:
    """The edge of ``table`` nearest to (x, y); ties go to the first of :data:`SIDES`."""
    gaps = {
        "x_max": abs(table.x_max - x),
        "x_min": abs(x - table.x_min),
        "y_min": abs(y - table.y_min),
        "y_max": abs(table.y_max - y),
    }
    return min(SIDES, key=lambda side: gaps[side])


def _project(table: TableRect, side: str, x: float, y: float) -> tuple[float, float]:
    """(x, y) moved perpendicularly onto the edge ``side`` of ``table``, kept within the edge."""
    if side in ("x_max", "x_min"):
        edge_x = table.x_max if side == "x_max" else table.x_min
        return edge_x, min(max(y, table.y_min), table.y_max)
    edge_y = table.y_min if side == "y_min" else table.y_max
    return min(max(x, table.x_min), table.x_max), edge_y


def _rotation(facing: float) -> npt.NDArray[np.float64]:
    """The 2x2 matrix whose columns are a seat's forward and left axes in the map frame."""
    c, s = math.cos(facing), math.sin(facing)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class SeatFrame:
    """One seat: where a person sat, facing into the table.

    Attributes
    ----------
    x, y : float
        The origin, on the table edge, in the rows' frame, metres.
    facing : float
        Yaw of the forward axis (into the table), radians.
    side : str
        The table edge, one of :data:`SIDES`.
    n_settings : int
        Settings made at this seat in the training data.
    weight : float
        The seat's share of all settings; the weights of a group's seats sum to 1.
    """

    x: float
    y: float
    facing: float
    side: str
    n_settings: int
    weight: float

    def to_map(self, forward: float, left: float) -> tuple[float, float]:
        """A seat-frame offset (forward, left) in the rows' frame."""
        c, s = math.cos(self.facing), math.sin(self.facing)
        return self.x + forward * c - left * s, self.y + forward * s + left * c

    def to_seat(self, x: float, y: float) -> tuple[float, float]:
        """A point of the rows' frame as a (forward, left) offset in this seat's frame."""
        c, s = math.cos(self.facing), math.sin(self.facing)
        dx, dy = x - self.x, y - self.y
        return dx * c + dy * s, -dx * s + dy * c


@dataclass(frozen=True, eq=False)
class SeatOffset:
    """Where one setting type goes, in the seat frame.

    Attributes
    ----------
    object_type, object_class : str
    forward, left : float
        The offset pooled over the seats, metres.
    covariance : ndarray, shape (2, 2)
        Spread about the offset, seat frame (forward, left), m^2.
    yaw, yaw_variance : float
        Relative yaw (circular mean, radians) and its wrapped-normal variance, rad^2.
    per_seat : ndarray, shape (k, 2)
        The offset at each seat: the pool moved towards the seat's own items (see the module docstring).
    seat_counts : ndarray of int, shape (k,)
        Training items of this type per seat.
    seat_covariances : ndarray, shape (k, 2, 2), or None
        The spread to expect at each seat, seat frame: ``covariance`` widened by how uncertain the seat's own
        offset is, ``covariance * (1 + 1 / (n + kappa)) + between * kappa / (n + kappa)``, ``between`` the
        spread of the seats' own offsets about the pool beyond what their noise explains. None: ``covariance``
        at every seat.
    yaw_background : float
        Share ``c`` of the uniform yaw background: the relative yaw's density is
        ``(1 - c) WN(yaw; yaw, yaw_variance) + c / 2 pi``. 0 (models saved before it was learned): the type's
        own ``regularised`` yaw background is used.
    residuals : ndarray, shape (n, 2), or None
        Every training item of this type as a residual in its seat's frame: where it stood less where the type
        goes at that seat (``per_seat``). None: models saved before the setting kernel.
    mates : ndarray of int, shape (n, T), or None
        For each training item and each setting type of the model (in ``SeatModel.offsets`` order), the item
        of that type in the same setting (the index into that type's ``residuals``), -1 for none: with
        episodes the episode's item at the same seat, else the nearest item at the same seat within
        :data:`NEIGHBOUR_RADIUS`.
    """

    object_type: str
    object_class: str
    forward: float
    left: float
    covariance: npt.NDArray[np.float64]
    yaw: float
    yaw_variance: float
    per_seat: npt.NDArray[np.float64]
    seat_counts: npt.NDArray[np.int64]
    seat_covariances: npt.NDArray[np.float64] | None = None
    yaw_background: float = 0.0
    residuals: npt.NDArray[np.float64] | None = None
    mates: npt.NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        for value in (
            self.covariance,
            self.per_seat,
            self.seat_counts,
            self.seat_covariances,
            self.residuals,
            self.mates,
        ):
            if value is not None:
                value.setflags(write=False)

    @property
    def n_samples(self) -> int:
        """Training items of this type."""
        return int(self.seat_counts.sum())

    def same_as(self, other: SeatOffset) -> bool:
        """Exact equality of every field."""
        return (
            (self.object_type, self.object_class, self.forward, self.left, self.yaw, self.yaw_variance)
            == (other.object_type, other.object_class, other.forward, other.left, other.yaw, other.yaw_variance)
            and self.yaw_background == other.yaw_background
            and np.array_equal(self.covariance, other.covariance)
            and np.array_equal(self.per_seat, other.per_seat)
            and np.array_equal(self.seat_counts, other.seat_counts)
            and (self.seat_covariances is None) == (other.seat_covariances is None)
            and (
                self.seat_covariances is None
                or other.seat_covariances is None
                or np.array_equal(self.seat_covariances, other.seat_covariances)
            )
            and _same_optional(self.residuals, other.residuals)
            and _same_optional(self.mates, other.mates)
        )


def _same_optional(a: npt.NDArray[Any] | None, b: npt.NDArray[Any] | None) -> bool:
    """Exact equality of two optional arrays."""
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


@dataclass(frozen=True, eq=False)
class SeatModel:
    """The seats of one group and where each setting type goes at them.

    Attributes
    ----------
    seats : tuple of SeatFrame
        Sorted by side (in :data:`SIDES` order), then along the edge.
    offsets : Mapping of str to SeatOffset
        Per setting type (VR name), sorted by name.
    anchor : str
        The type whose pooled ``left`` offset is 0 (the person sits in front of it).
    table : TableRect
        The rectangle whose edges hold the seats.
    scores : Mapping of int to float
        BIC per tried seat count (lower is better); empty when the count was fixed.
    shift_prior, shift_reach : float
        How a started setting's next object follows its placed items (:mod:`costmap_learning.query.settings`),
        chosen by the inner cross-validation of the fit.
    neighbour_bandwidth : float or None
        The bandwidth, metres, of the setting kernel (:func:`kernel_shift`) that moves a started setting's
        next object, when the inner cross-validation chose it over the parametric shift; None: the shift by
        ``shift_prior`` and ``shift_reach``.
    neighbour_slope : float
        The setting kernel's slope (:func:`kernel_shift`), chosen with its bandwidth; 0 (models saved before
        it was learned): the kernel neighbours' own answer.
    """

    seats: tuple[SeatFrame, ...]
    offsets: Mapping[str, SeatOffset]
    anchor: str
    table: TableRect
    scores: Mapping[int, float] = field(default_factory=dict)
    shift_prior: float = DEFAULT_SHIFT_PRIOR
    shift_reach: float = DEFAULT_SHIFT_REACH
    neighbour_bandwidth: float | None = None
    neighbour_slope: float = 0.0

    @property
    def n_seats(self) -> int:
        """Number of seats."""
        return len(self.seats)

    def mean(self, object_type: str, seat: int) -> tuple[float, float]:
        """Where ``object_type`` goes at ``seat``, in the rows' frame."""
        forward, left = (float(v) for v in self.offsets[object_type].per_seat[seat])
        return self.seats[seat].to_map(forward, left)

    def covariance(self, object_type: str, seat: int) -> npt.NDArray[np.float64]:
        """The spread of ``object_type`` at ``seat``, shape (2, 2), rows' frame."""
        r = _rotation(self.seats[seat].facing)
        offset = self.offsets[object_type]
        own = offset.covariance if offset.seat_covariances is None else offset.seat_covariances[seat]
        return np.asarray(r @ own @ r.T)

    def yaw(self, object_type: str, seat: int) -> tuple[float, float]:
        """Mean yaw (rows' frame) and variance of ``object_type`` at ``seat``."""
        offset = self.offsets[object_type]
        return wrap_angle(self.seats[seat].facing + offset.yaw), offset.yaw_variance

    def same_as(self, other: SeatModel) -> bool:
        """Exact equality of every field."""
        return (
            self.seats == other.seats
            and self.anchor == other.anchor
            and self.table == other.table
            and dict(self.scores) == dict(other.scores)
            and (self.shift_prior, self.shift_reach) == (other.shift_prior, other.shift_reach)
            and self.neighbour_bandwidth == other.neighbour_bandwidth
            and self.neighbour_slope == other.neighbour_slope
            and list(self.offsets) == list(other.offsets)
            and all(self.offsets[t].same_as(other.offsets[t]) for t in self.offsets)
        )


@dataclass
class _State:
    """One hard-EM solution for a fixed seat count (internal, mutable while fitting)."""

    sides: list[str]
    origins: npt.NDArray[np.float64]  # (k, 2)
    labels: npt.NDArray[np.int64]  # (n,) seat of each setting item
    means: npt.NDArray[np.float64]  # (T, 2) pooled offsets
    per_seat: npt.NDArray[np.float64]  # (T, k, 2)
    covariances: npt.NDArray[np.float64]  # (T, 2, 2) seat frame
    counts: npt.NDArray[np.int64]  # (T, k)
    log_likelihood: float = -math.inf


@dataclass
class _Fold:
    """One inner fold: its held-out and training items, its seats fitted on the training items, every item's seat."""

    held: npt.NDArray[np.int64]
    train: npt.NDArray[np.int64]
    state: _State
    labels: npt.NDArray[np.int64]


class SeatEstimator:
    """Learn the seats of one group from all its setting items (see the module docstring).

    Parameters
    ----------
    n_seats : int or None
        Fixed seat count; ``None`` chooses it by BIC over ``1..k_max``.
    k_max : int
        Largest seat count tried.
    pseudo_count : float
        Items a seat's own deviation must outweigh: the per-seat offset is shrunk towards the pool with this
        many pseudo-items.
    class_pseudo_count : float
        Pseudo-rows with which a type's offset and spread are shrunk towards its class's.
    min_spread : float or None
        Floor of every placement standard deviation, metres. ``None`` (the default) finds the seats with
        :data:`MIN_SPREAD` and then chooses the floor from ``spread_floors`` by an inner ``INNER_FOLDS``-fold
        cross-validation over the setting items given to the fit (seats and assignments kept, each fold's
        offsets and spreads refitted on the other folds, held-out items scored under the mixture over seats).
    spread_floors : sequence of float
        Candidates for the cross-validated floor.
    spread_scales : sequence of float
        Candidate factors that widen every spread (floored) and seat spread, one for the forward and one for the
        left variance of the seat frame, chosen jointly with the floor (``spread_scales_`` after the fit, (1, 1)
        when ``min_spread`` is fixed).
    seat_spread_pseudo_counts : sequence of float
        Candidate pseudo-counts of each seat's own spread factor (:data:`SEAT_SPREAD_PSEUDO_COUNTS`), chosen with
        the floor and scales (``seat_spread_pseudo_count_``; inf when ``min_spread`` is fixed).
    yaw_floors, yaw_backgrounds : sequence of float
        Candidate relative-yaw spread floors (radians) and yaw background shares, chosen by the same inner
        cross-validation (one value fixes it), one pair per class for its non-symmetric setting types together
        and one per symmetric type; each type's wrapped normal is its own, fitted under the background by a
        few EM steps.
    shift_priors, shift_reaches : sequence of float
        Candidates for the model's ``shift_prior`` and ``shift_reach`` (how the next object of a started
        setting follows its placed items), chosen by the same inner cross-validation.
    neighbour_bandwidths : sequence of float
        Candidate bandwidths of the setting kernel (:func:`kernel_shift`), competing with the shift pairs in the
        same inner cross-validation; empty: the parametric shift only.
    neighbour_slopes : sequence of float
        Candidate slopes of the setting kernel, in [0, 1], chosen with its bandwidth; empty: 0.
    min_seat_spacing : float
        Seat counts whose solution puts two seats of one edge closer than this, metres, are not taken, and the
        search over seat counts stops at the first such count.
    background_weights : sequence of float
        Candidate shares of the uniform position background of each setting type's costmap, chosen per type by
        the same inner cross-validation when :meth:`fit` is given a ``background_area`` (``backgrounds_``).
    n_iter : int
        Most hard-EM rounds per seat count.
    random_state : int
        Seed of the k-means that starts the seats.
    """

    def __init__(
        self,
        *,
        n_seats: int | None = None,
        k_max: int = 9,
        pseudo_count: float = 3.0,
        class_pseudo_count: float = 3.0,
        min_spread: float | None = None,
        spread_floors: Sequence[float] = SPREAD_FLOORS,
        spread_scales: Sequence[float] = SPREAD_SCALES,
        seat_spread_pseudo_counts: Sequence[float] = SEAT_SPREAD_PSEUDO_COUNTS,
        yaw_floors: Sequence[float] = YAW_SPREAD_FLOORS,
        yaw_backgrounds: Sequence[float] = YAW_BACKGROUNDS,
        shift_priors: Sequence[float] = SHIFT_PRIORS,
        shift_reaches: Sequence[float] = SHIFT_REACHES,
        neighbour_bandwidths: Sequence[float] = NEIGHBOUR_BANDWIDTHS,
        neighbour_slopes: Sequence[float] = NEIGHBOUR_SLOPES,
        min_seat_spacing: float = MIN_SEAT_SPACING,
        background_weights: Sequence[float] = BACKGROUND_WEIGHTS,
        n_iter: int = 25,
        random_state: int = 0,
    ) -> None:
        self.n_seats = n_seats
        self.k_max = k_max
        self.pseudo_count = pseudo_count
        self.class_pseudo_count = class_pseudo_count
        self.min_spread = min_spread
        self.spread_floors = spread_floors
        self.spread_scales = spread_scales
        self.seat_spread_pseudo_counts = seat_spread_pseudo_counts
        self.yaw_floors = yaw_floors
        self.yaw_backgrounds = yaw_backgrounds
        self.shift_priors = shift_priors
        self.shift_reaches = shift_reaches
        self.neighbour_bandwidths = neighbour_bandwidths
        self.neighbour_slopes = neighbour_slopes
        self.min_seat_spacing = min_seat_spacing
        self.background_weights = background_weights
        self.n_iter = n_iter
        self.random_state = random_state

    # -- fitting ----------------------------------------------------------------------------------------

    def fit(
        self,
        xy: npt.ArrayLike,
        yaw: npt.ArrayLike,
        object_types: Sequence[str] | npt.ArrayLike,
        *,
        table: TableRect | None = None,
        catalogue: ObjectCatalogue | None = None,
        episodes: Sequence[str] | npt.ArrayLike | None = None,
        background_area: float | None = None,
    ) -> SeatEstimator:
        """Fit the seats to the destinations of one group's rows.

        Parameters
        ----------
        xy : array-like, shape (n, 2)
            Destination positions of every row of the group (shared items are passed over).
        yaw : array-like, shape (n,)
            Destination yaws.
        object_types : sequence of str, length n
            VR type of each row.
        table : TableRect, optional
            The table whose edges the seats are on; default the rectangle of the rows' positions.
        catalogue : ObjectCatalogue, optional
            Classes and footprints; the default catalogue when omitted.
        episodes : sequence of str, length n, optional
            The episode of each row, when the data has them.
        background_area : float, optional
            The area (m^2) the uniform position background of the setting types' costmaps is spread over.
            When given, each setting type's background share is chosen from ``background_weights`` by the
            inner cross-validation (``backgrounds_``, :meth:`_choose_backgrounds`); else ``backgrounds_`` is
            empty.

        Returns
        -------
        SeatEstimator
            ``self``, with ``seats_``, ``offsets_``, ``anchor_``, ``labels_`` (the seat of every row, -1 for
            rows that are not setting items), ``scores_``, ``backgrounds_`` and ``table_``. With no setting
            item, ``seats_`` is empty.

        Raises
        ------
        QueryError
            If the arrays' shapes do not match or a value is not finite.
        """
        points = np.asarray(xy, dtype=np.float64)
        yaws = np.asarray(yaw, dtype=np.float64)
        types = np.asarray(object_types, dtype=str)
        n = points.shape[0] if points.ndim == 2 else -1
        if points.ndim != 2 or points.shape[1] != 2:
            raise QueryError(f"expected positions of shape (n, 2), got {points.shape}")
        if yaws.shape != (n,) or types.shape != (n,):
            raise QueryError(
                f"expected {n} yaws and {n} object types to match the positions, got shapes {yaws.shape} and "
                f"{types.shape}"
            )
        if not (np.isfinite(points).all() and np.isfinite(yaws).all()):
            raise QueryError("expected only finite positions and yaws")
        episode_of = None if episodes is None else np.asarray(episodes, dtype=str)
        if episode_of is not None and episode_of.shape != (n,):
            raise QueryError(f"expected {n} episodes to match the positions, got shape {episode_of.shape}")
        catalogue = catalogue or ObjectCatalogue()
        if table is None:
            if n == 0:
                raise QueryError("expected at least one row to take the table's rectangle from")
            lo, hi = points.min(axis=0), points.max(axis=0)
            table = TableRect(
                "placements",
                float(lo[0]),
                float(max(hi[0], lo[0] + 1e-3)),
                float(lo[1]),
                float(max(hi[1], lo[1] + 1e-3)),
            )
        self.table_ = table
        classes = {str(t): catalogue.get(str(t)).object_class for t in np.unique(types)} if n else {}
        setting = np.array([is_setting_class(classes[str(t)]) for t in types], dtype=bool)
        self.labels_ = np.full(n, -1, dtype=np.int64)
        self.scores_: dict[int, float] = {}
        self.shift_prior_, self.shift_reach_ = DEFAULT_SHIFT_PRIOR, DEFAULT_SHIFT_REACH
        self.neighbour_bandwidth_: float | None = None
        self.neighbour_slope_ = 0.0
        self.backgrounds_: dict[str, float] = {}
        if not setting.any():
            self.seats_: tuple[SeatFrame, ...] = ()
            self.offsets_: dict[str, SeatOffset] = {}
            self.anchor_ = ""
            return self

        names = sorted({str(t) for t in types[setting]})
        code = {t: i for i, t in enumerate(names)}
        pts = points[setting]
        t_idx = np.array([code[str(t)] for t in types[setting]], dtype=np.int64)
        class_of = [classes[t] for t in names]
        self.anchor_ = _anchor(names, catalogue, np.bincount(t_idx, minlength=len(names)))
        anchor = code[self.anchor_]
        groups = _episode_groups(episode_of[setting], t_idx) if episode_of is not None else []
        k_low = max((len(g) for g in groups), default=1)
        n_distinct = len(np.unique(pts, axis=0))
        if self.n_seats is not None:
            candidates = [max(1, min(int(self.n_seats), n_distinct))]
        else:
            candidates = list(range(min(k_low, n_distinct), max(min(self.k_max, n_distinct), k_low) + 1))
        best: _State | None = None
        best_score = math.inf
        for k in candidates:
            state = self._fit_k(pts, t_idx, class_of, anchor, k, groups, table)
            if state is None:
                continue
            if self.n_seats is None and k > candidates[0] and _crowded(state, self.min_seat_spacing):
                # More seats than the items separate: a larger count only splits them further (on the real,
                # bundled and generated data no count after the first crowded one was uncrowded), so stop.
                break
            k_used = state.origins.shape[0]
            n_params = 3 * k_used - 1 + 5 * len(names)
            score = -2.0 * state.log_likelihood + n_params * math.log(max(len(pts), 2))
            if self.n_seats is None:
                self.scores_[k] = float(score)
            if score < best_score:
                best, best_score = state, score
        if best is None:  # pragma: no cover - one seat always fits
            raise QueryError("could not fit any seat to the setting items")
        self.min_spread_ = self._search_spread()
        self.spread_scales_ = (1.0, 1.0)
        self.seat_spread_pseudo_count_ = math.inf
        setting_episodes = None if episode_of is None else episode_of[setting]
        folds = self._fold_states(best, pts, t_idx, class_of, anchor, setting_episodes, table)
        if self.min_spread is None:
            self.min_spread_, self.spread_scales_, self.seat_spread_pseudo_count_ = self._choose_spread(
                folds, pts, t_idx, class_of
            )
            rotations = np.stack([_rotation(SIDES[side]) for side in best.sides])
            local = np.einsum("nji,nj->ni", rotations[best.labels], pts - best.origins[best.labels])
            k_best = best.origins.shape[0]
            best.means, best.per_seat, best.covariances, best.counts = self._offsets(
                local, t_idx, best.labels, k_best, class_of, self.min_spread_
            )
        if background_area is not None:
            self.backgrounds_ = self._choose_backgrounds(folds, pts, t_idx, names, class_of, background_area)
        mates = _mate_index(pts, t_idx, best.labels, len(names), setting_episodes)
        symmetric = [catalogue.get(t).symmetric for t in names]
        self._finish(best, pts, yaws[setting], t_idx, names, class_of, episode_of, setting, table, mates, symmetric)
        self.shift_prior_, self.shift_reach_, self.neighbour_bandwidth_, self.neighbour_slope_ = self._choose_shift(
            folds, pts, t_idx, class_of, setting_episodes
        )
        return self

    def _fold_states(
        self,
        best: _State,
        pts: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        class_of: list[str],
        anchor: int,
        episodes: npt.NDArray[np.str_] | None,
        table: TableRect,
    ) -> list[_Fold]:
        """The inner folds, each with seats fitted on its own training items only (the chosen seat count).

        A fold's seats are found afresh (k-means start, hard EM) from the other folds' items, so nothing the
        fold holds out shapes them; its held-out items are then given the seat where their type's predicted
        position is most probable under the fold's seats. If a fold's fit degenerates, the fold is skipped.
        """
        out: list[_Fold] = []
        k = best.origins.shape[0]
        for held in self._inner_folds(len(pts)):
            train = np.setdiff1d(np.arange(len(pts)), held)
            groups = _episode_groups(episodes[train], t_idx[train]) if episodes is not None else []
            state = self._fit_k(pts[train], t_idx[train], class_of, anchor, k, groups, table)
            if state is None:
                continue
            k_fold = state.origins.shape[0]
            rotations = np.stack([_rotation(SIDES[side]) for side in state.sides])
            weights = _seat_settings(state.labels, t_idx[train], k_fold, len(class_of))
            cost = _costs(
                pts[held],
                t_idx[held],
                state.origins,
                rotations,
                state.per_seat,
                state.covariances,
                weights / weights.sum(),
            )
            labels = np.empty(len(pts), dtype=np.int64)
            labels[train] = state.labels
            labels[held] = np.argmin(cost, axis=1)
            out.append(_Fold(held=held, train=train, state=state, labels=labels))
        return out

    def _fit_k(
        self,
        pts: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        class_of: list[str],
        anchor: int,
        k: int,
        groups: list[npt.NDArray[np.int64]],
        table: TableRect,
    ) -> _State | None:
        """Hard EM for ``k`` seats, started from k-means centres; None if it degenerates below the episode bound."""
        centres = _kmeans(pts, k, self.random_state)
        n_types = len(class_of)
        labels = np.argmin(((pts[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2), axis=1).astype(np.int64)
        means = np.zeros((n_types, 2))
        state: _State | None = None
        for _ in range(self.n_iter):
            used = np.unique(labels)
            if len(used) < k:  # a seat lost all its items: renumber the others
                labels = np.searchsorted(used, labels).astype(np.int64)
                k = len(used)
            sides, origins = self._seat_origins(pts, t_idx, labels, k, means, table)
            rotations = np.stack([_rotation(SIDES[s]) for s in sides])
            local = np.einsum("nji,nj->ni", rotations[labels], pts - origins[labels])
            means, per_seat, covariances, counts = self._offsets(local, t_idx, labels, k, class_of)
            # The gauge: the person sits in front of the anchor, whose pooled left offset is 0.
            shift = means[anchor, 1]
            origins = origins + shift * rotations[:, :, 1]
            means[:, 1] -= shift
            per_seat[:, :, 1] -= shift
            weights = _seat_settings(labels, t_idx, k, n_types) / 1.0
            weights = weights / weights.sum()
            cost = _costs(pts, t_idx, origins, rotations, per_seat, covariances, weights)
            new = _assign(cost, groups)
            state = _State(sides, origins, labels, means, per_seat, covariances, counts)
            state.log_likelihood = -float(cost[np.arange(len(labels)), labels].sum()) - len(labels) * math.log(
                2.0 * math.pi
            )
            if np.array_equal(new, labels):
                break
            labels = new
        if state is None or (groups and state.origins.shape[0] < max(len(g) for g in groups)):
            return None
        return state

    def _choose_backgrounds(
        self,
        folds: list[_Fold],
        pts: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        names: list[str],
        class_of: list[str],
        area: float,
    ) -> dict[str, float]:
        """Per setting type, the share of ``background_weights`` whose held-out log-likelihood is highest.

        The costmap of a setting type is ``(1 - b) * sum_s w_s N(x; mu_ts, Sigma_ts) + b / area``. Each fold's
        offsets and spreads are fitted on its training items with the chosen floor and scale
        (``min_spread_``, ``spread_scales_``, ``seat_spread_pseudo_count_``: :meth:`_widened`), and every held-out
        item is scored under that density, for each
        ``b``; a type takes the ``b`` of its items' highest total (ties: the smaller). A type with fewer than
        ``2 * INNER_FOLDS`` items, or none scored, takes the middle of the grid, as the ``regularised`` fit does
        for too few rows.
        """
        grid = np.array(sorted(float(b) for b in self.background_weights), dtype=np.float64)
        n_types = len(class_of)
        if grid.size == 0:
            return {}
        middle = float(grid[grid.size // 2])
        totals = np.zeros((n_types, grid.size))
        scored = np.zeros(n_types, dtype=np.int64)
        log_keep = np.log1p(-grid)
        log_background = np.log(grid / area)
        for fold in folds if grid.size > 1 else []:
            state, train = fold.state, fold.train
            k = state.origins.shape[0]
            frames = _fold_frames(fold, pts, t_idx, n_types)
            if frames is None:
                continue
            test, own, local_test, weights = frames
            means, per_seat, covariances, counts = self._offsets(
                own, t_idx[train], state.labels, k, class_of, self.min_spread_
            )
            fold_state = _State(state.sides, state.origins, state.labels, means, per_seat, covariances, counts)
            seat_cov = self._widened(fold_state, own, t_idx[train])
            residual = local_test - per_seat[t_idx[test]]  # (m, k, 2)
            cov = seat_cov[t_idx[test]]  # (m, k, 2, 2)
            maha = np.einsum("mki,mkij,mkj->mk", residual, np.linalg.inv(cov), residual)
            logs = np.log(weights / weights.sum())[None, :] - 0.5 * maha - 0.5 * np.log(np.linalg.det(cov))
            top = logs.max(axis=1, keepdims=True)
            mix = top[:, 0] + np.log(np.exp(logs - top).sum(axis=1)) - math.log(2.0 * math.pi)  # (m,)
            np.add.at(totals, t_idx[test], np.logaddexp(log_keep[None, :] + mix[:, None], log_background[None, :]))
            np.add.at(scored, t_idx[test], 1)
        n_t = np.bincount(t_idx, minlength=n_types)
        return {
            name: float(grid[int(np.argmax(totals[t]))]) if scored[t] and n_t[t] >= 2 * INNER_FOLDS else middle
            for t, name in enumerate(names)
        }

    def _search_spread(self) -> float:
        """The spread floor while the seats are found: the fixed one, else :data:`MIN_SPREAD`."""
        return MIN_SPREAD if self.min_spread is None else float(self.min_spread)

    def _inner_folds(self, n: int) -> list[npt.NDArray[np.int64]]:
        """Held-out index sets of the inner cross-validation over ``n`` items (empty below two per fold)."""
        folds = min(INNER_FOLDS, n // 2)
        if folds < 2:
            return []
        order = np.random.default_rng(self.random_state).permutation(n)
        return [np.sort(order[f::folds]).astype(np.int64) for f in range(folds)]

    def _choose_spread(
        self, folds: list[_Fold], pts: npt.NDArray[np.float64], t_idx: npt.NDArray[np.int64], class_of: list[str]
    ) -> tuple[float, tuple[float, float], float]:
        """(floor, (forward scale, left scale), seat pseudo-count) whose held-out log-likelihood is highest.

        The floor is one of ``spread_floors``, each scale one of ``spread_scales`` and the pseudo-count one of
        ``seat_spread_pseudo_counts`` (:data:`SEAT_SPREAD_PSEUDO_COUNTS`). Each fold's seats are its own
        (:meth:`_fold_states`); its offsets, spreads and seat shares are fitted on its training items with every
        floor, each seat's own factor is taken from the fold's training items (:func:`_seat_factors`), and every
        held-out item is scored under its type's mixture over the fold's seats, as the costmap scores it, with
        every scale pair and pseudo-count (closed form, all at once). Ties go to the smaller floor, then the
        smaller forward and left scales, then the larger pseudo-count.
        """
        floors = sorted(float(v) for v in self.spread_floors)
        scales = np.array(sorted(float(v) for v in self.spread_scales), dtype=np.float64)
        nus = sorted((float(v) for v in self.seat_spread_pseudo_counts), reverse=True) or [math.inf]
        n_types = len(class_of)
        if not floors or scales.size == 0:
            return MIN_SPREAD, (1.0, 1.0), math.inf
        if len(floors) * scales.size * len(nus) == 1 or not folds:
            return floors[0], (float(scales[0]), float(scales[0])), nus[0]
        # Pairs with the left (along-edge) factor at least the forward one: the seat itself moves along the edge.
        forward, left = (np.array(v) for v in zip(*[(a, b) for a in scales for b in scales if b >= a], strict=True))
        totals = np.zeros((len(floors), forward.size, len(nus)))
        for fold in folds:
            state, train = fold.state, fold.train
            k = state.origins.shape[0]
            frames = _fold_frames(fold, pts, t_idx, n_types)
            if frames is None:
                continue
            test, own, local_test, weights = frames
            log_w = np.log(weights / weights.sum())
            by_floor = self._offsets_by_floor(own, t_idx[train], state.labels, k, class_of, floors)
            for f, (means, per_seat, covariances, counts) in enumerate(by_floor):
                fold_state = _State(state.sides, state.origins, state.labels, means, per_seat, covariances, counts)
                seat_cov = self._seat_covariances_all(fold_state)  # (T, k, 2, 2)
                factors = _seat_factors(own, t_idx[train], state.labels, per_seat, seat_cov, k, nus)  # (V, k)
                residual = local_test - per_seat[t_idx[test]]  # (m, k, 2)
                precision = np.linalg.inv(seat_cov)[t_idx[test]]  # (m, k, 2, 2)
                # The squared Mahalanobis distance under D cov D, D = diag(sqrt(forward), sqrt(left)).
                aa = residual[..., 0] ** 2 * precision[..., 0, 0]
                ab = 2.0 * residual[..., 0] * residual[..., 1] * precision[..., 0, 1]
                bb = residual[..., 1] ** 2 * precision[..., 1, 1]
                maha = (
                    aa[None] / forward[:, None, None]
                    + ab[None] / np.sqrt(forward * left)[:, None, None]
                    + bb[None] / left[:, None, None]
                )  # (P, m, k)
                # log w_s - log det / 2 per (pseudo-count, item, seat); the scales' log det is the same at every seat.
                base = (log_w - 0.5 * np.log(np.linalg.det(seat_cov))[t_idx[test]])[None] - np.log(factors)[
                    :, None, :
                ]  # (V, m, k)
                logs = maha[:, None] * (-0.5 / factors)[None, :, None, :]  # (P, V, m, k)
                logs += base[None]
                top = logs.max(axis=3, keepdims=True)
                logs -= top
                np.exp(logs, out=logs)
                score = top[..., 0] + np.log(logs.sum(axis=3))  # (P, V, m)
                totals[f] += score.sum(axis=2) - score.shape[2] * (
                    0.5 * np.log(forward * left)[:, None] + math.log(2.0 * math.pi)
                )
        f_best, rest = divmod(int(np.argmax(totals)), forward.size * len(nus))
        p_best, v_best = divmod(rest, len(nus))
        return floors[f_best], (float(forward[p_best]), float(left[p_best])), nus[v_best]

    def _widened(
        self, state: _State, own: npt.NDArray[np.float64], t_idx: npt.NDArray[np.int64]
    ) -> npt.NDArray[np.float64]:
        """Every type's seat spreads (T, k, 2, 2) of ``state``, times each seat's own factor and the axis scales.

        ``own`` are ``state``'s items in their seats' frames and ``t_idx`` their types: the seat factors
        (:func:`_seat_factors`, pseudo-count ``seat_spread_pseudo_count_``) come from them.
        """
        seat_cov = self._seat_covariances_all(state)
        k = state.origins.shape[0]
        nu = [self.seat_spread_pseudo_count_]
        (factors,) = _seat_factors(own, t_idx, state.labels, state.per_seat, seat_cov, k, nu)
        return _axis_scaled(seat_cov * factors[None, :, None, None], self.spread_scales_)

    def _choose_shift(
        self,
        folds: list[_Fold],
        pts: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        class_of: list[str],
        episodes: npt.NDArray[np.str_] | None,
    ) -> tuple[float, float, float | None, float]:
        """(shift prior, shift reach, kernel bandwidth or None, kernel slope) by inner cross-validation.

        Each held-out setting item is the next object of its setting under the fold's own seats
        (:meth:`_fold_states`): its mates (:func:`_mate_index`: the other items of its episode at its seat,
        without episodes the nearest item of every other type at its seat within :data:`NEIGHBOUR_RADIUS`) are
        placed, the fold's offsets are fitted on its training items, and every candidate answers: each pair of
        :data:`SHIFT_PRIORS` x :data:`SHIFT_REACHES` (the parametric shift), and the setting kernel
        (:func:`kernel_shift`) over the fold's training items of the type with each of
        ``neighbour_bandwidths`` x ``neighbour_slopes``. The candidate whose answers lie nearest on average to
        where the items stood is taken (ties: the first; the shift pairs come first, the smaller prior and reach
        first, then the smaller slope and bandwidth). The slope is 0 unless the kernel is chosen.
        """
        pairs = [(float(p), float(r)) for p in self.shift_priors for r in self.shift_reaches]
        bandwidths = np.array(sorted(float(h) for h in self.neighbour_bandwidths), dtype=np.float64)
        slopes = np.array(sorted(float(b) for b in self.neighbour_slopes) or [0.0], dtype=np.float64)
        if not folds or not pairs:
            return DEFAULT_SHIFT_PRIOR, DEFAULT_SHIFT_REACH, None, 0.0
        priors = np.array([p for p, _ in pairs])
        reaches = np.array([r for _, r in pairs])
        errors: list[npt.NDArray[np.float64]] = []  # (items, pairs) per fold
        kernel_errors: list[npt.NDArray[np.float64]] = []  # (items, slopes x bandwidths) per fold and type
        n_types = len(class_of)
        for fold in folds:
            state, held, train, labels = fold.state, fold.held, fold.train, fold.labels
            k = state.origins.shape[0]
            rotations = np.stack([_rotation(SIDES[side]) for side in state.sides])
            local = np.einsum("nji,nj->ni", rotations[labels], pts - state.origins[labels])  # own seat's frame
            _, per_seat, _, _ = self._offsets(local[train], t_idx[train], labels[train], k, class_of, self.min_spread_)
            residual_all = local - per_seat[t_idx, labels]  # every item's residual at its seat
            in_train = np.zeros(len(pts), dtype=bool)
            in_train[train] = True
            mates = _mate_index(pts, t_idx, labels, n_types, episodes)
            # A training item's mates among the training items only, as in a fit that never saw the fold.
            train_mates = np.full_like(mates, -1)
            among = _mate_index(
                pts[train], t_idx[train], labels[train], n_types, None if episodes is None else episodes[train]
            )
            train_mates[train] = np.where(among >= 0, train[np.maximum(among, 0)], -1)
            q = held[(mates[held] >= 0).any(axis=1)]  # the held-out items with a setting to follow
            if q.size == 0:
                continue
            has = mates[q] >= 0  # (m, T) the placed types of each
            target = per_seat[t_idx[q], labels[q]]  # (m, 2) where the requested type goes at its seat
            where = np.swapaxes(per_seat[:, labels[q]], 0, 1)  # (m, T, 2) where each type goes there
            residual = np.where(has[:, :, None], local[np.maximum(mates[q], 0)] - where, 0.0)  # (m, T, 2)
            d2 = ((where - target[:, None, :]) ** 2).sum(axis=2)  # (m, T)
            with np.errstate(divide="ignore", invalid="ignore"):
                w = np.where(
                    np.isinf(reaches)[:, None, None], 1.0, np.exp(-d2[None] / (2.0 * reaches[:, None, None] ** 2))
                )
            w = w * has[None]  # (pairs, m, T)
            shift = np.einsum("pmt,mtj->pmj", w, residual) / (w.sum(axis=2) + priors[:, None])[:, :, None]
            off = (local[q] - target)[None] - shift  # (pairs, m, 2)
            errors.append(np.hypot(off[..., 0], off[..., 1]).T)
            if bandwidths.size:
                for t in np.unique(t_idx[q]):
                    rows = np.flatnonzero(t_idx[q] == t)
                    same = np.flatnonzero(in_train & (t_idx == t))
                    if same.size == 0:
                        kernel = np.zeros((slopes.size, bandwidths.size, rows.size, 2))
                    else:
                        their = train_mates[same]  # (g, T)
                        mate_res = np.where((their >= 0)[:, :, None], residual_all[np.maximum(their, 0)], np.nan)
                        gap = ((residual[rows][:, None] - mate_res[None]) ** 2).sum(axis=3)  # (h, g, T)
                        gap = np.where(np.isnan(gap), NEIGHBOUR_RADIUS**2, gap)
                        total = np.where(has[rows][:, None, :], gap, 0.0).sum(axis=2)  # (h, g)
                        logs = -total[None] / (2.0 * bandwidths[:, None, None] ** 2)  # (B, h, g)
                        kw = np.exp(logs - logs.max(axis=2, keepdims=True))
                        plain = np.einsum("bhg,gj->bhj", kw, residual_all[same]) / kw.sum(axis=2)[:, :, None]
                        trend = _kernel_trend(kw, mate_res, residual[rows], has[rows], bandwidths)  # (B, h, 2)
                        kernel = plain[None] + slopes[:, None, None, None] * trend[None]  # (S, B, h, 2)
                    off = (local[q[rows]] - target[rows])[None, None] - kernel  # (S, B, h, 2)
                    kernel_errors.append(np.hypot(off[..., 0], off[..., 1]).reshape(-1, rows.size).T)
        if not errors:
            return DEFAULT_SHIFT_PRIOR, DEFAULT_SHIFT_REACH, None, 0.0
        pair_mean = np.concatenate(errors).mean(axis=0)
        best_pair = int(np.argmin(pair_mean))
        if kernel_errors:
            kernel_mean = np.concatenate(kernel_errors).mean(axis=0)  # slope-major, then bandwidth
            if float(kernel_mean.min()) < float(pair_mean[best_pair]):
                s_best, h_best = divmod(int(np.argmin(kernel_mean)), bandwidths.size)
                return DEFAULT_SHIFT_PRIOR, DEFAULT_SHIFT_REACH, float(bandwidths[h_best]), float(slopes[s_best])
        return pairs[best_pair][0], pairs[best_pair][1], None, 0.0

    def _choose_yaw(self, relatives: Sequence[npt.NDArray[np.float64]]) -> list[tuple[float, float, float, float]]:
        """(mean, variance, floor, background) of each of some types' relative yaws, one floor and background.

        The types of ``relatives`` share one yaw floor and one yaw background share, chosen by inner
        cross-validation over all of their items together (the held-out log-likelihoods of every type's own
        folds are summed), while each type keeps its own wrapped normal. Pooling the choice lets a type with
        few items borrow the evidence of its class (a single dessert spoon laid askew says little about how
        often cutlery is). The wrapped normal under a background does not depend on the floor, so each fold is
        fitted once per background and the floors are scored in closed form (ties: the smaller floor, then
        background).
        """
        floors = sorted(float(f) for f in self.yaw_floors)
        backgrounds = sorted(float(b) for b in self.yaw_backgrounds)
        best_floor, best_background = floors[0], backgrounds[0]
        if len(floors) * len(backgrounds) > 1:
            totals = np.zeros((len(floors), len(backgrounds)))
            scored = False
            for relative in relatives:
                folds = self._inner_folds(len(relative))
                if folds:
                    scored = True
                    totals += _yaw_cv_totals(relative, folds, np.array(floors), np.array(backgrounds))
            if scored:
                f_best, b_best = divmod(int(np.argmax(totals)), len(backgrounds))
                best_floor, best_background = floors[f_best], backgrounds[b_best]
        out = []
        for relative in relatives:
            mean, variance = _yaw_under_background(relative, best_background)
            out.append((mean, max(variance, best_floor**2, MIN_YAW_VARIANCE), best_floor, best_background))
        return out

    def _seat_origins(
        self,
        pts: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        labels: npt.NDArray[np.int64],
        k: int,
        means: npt.NDArray[np.float64],
        table: TableRect,
    ) -> tuple[list[str], npt.NDArray[np.float64]]:
        """Each seat's edge (nearest to its items' centre) and origin (its items less their offsets, projected)."""
        sides: list[str] = []
        origins = np.empty((k, 2))
        for s in range(k):
            mine = labels == s
            centre = pts[mine].mean(axis=0)
            side = nearest_side(table, float(centre[0]), float(centre[1]))
            rotation = _rotation(SIDES[side])
            start = (pts[mine] - means[t_idx[mine]] @ rotation.T).mean(axis=0)
            sides.append(side)
            origins[s] = _project(table, side, float(start[0]), float(start[1]))
        return sides, origins

    def _offsets(
        self,
        local: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        labels: npt.NDArray[np.int64],
        k: int,
        class_of: list[str],
        min_spread: float | None = None,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Pooled offsets (T, 2), per-seat offsets (T, k, 2), spreads (T, 2, 2) and counts (T, k)."""
        spread = self._search_spread() if min_spread is None else min_spread
        return self._offsets_by_floor(local, t_idx, labels, k, class_of, [spread])[0]

    def _offsets_by_floor(
        self,
        local: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        labels: npt.NDArray[np.int64],
        k: int,
        class_of: list[str],
        floors: Sequence[float],
    ) -> list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]]:
        """:meth:`_offsets` with each spread floor of ``floors``: the offsets and moments are computed once.

        The same arrays as one :meth:`_offsets` call per floor, bit for bit; only the spreads differ per floor.
        """
        n_types = len(class_of)
        cell = t_idx * k + labels
        counts = np.bincount(cell, minlength=n_types * k).reshape(n_types, k).astype(np.int64)
        sums = np.stack(
            [np.bincount(cell, weights=local[:, j], minlength=n_types * k).reshape(n_types, k) for j in (0, 1)],
            axis=2,
        )
        n_t = counts.sum(axis=1)
        raw = sums.sum(axis=1) / np.maximum(n_t, 1)[:, None]
        # Class means, and each type shrunk towards its class (same[t, u]: t and u are of one class).
        same = _same_class(tuple(class_of))
        class_n = same @ n_t
        m = self.class_pseudo_count
        means = raw.copy()
        if m > 0:
            class_mean = (same @ (raw * n_t[:, None])) / np.maximum(class_n, 1)[:, None]
            shrunk = (n_t[:, None] * raw + m * class_mean) / (n_t[:, None] + m)
            means = np.where((same.sum(axis=1) > 1)[:, None], shrunk, raw)
        kappa = self.pseudo_count
        per_seat = (sums + kappa * means[:, None, :]) / (counts[:, :, None] + kappa)
        residual = local - per_seat[t_idx, labels]
        rx, ry = residual[:, 0], residual[:, 1]
        xx = np.bincount(t_idx, weights=rx * rx, minlength=n_types)
        xy = np.bincount(t_idx, weights=rx * ry, minlength=n_types)  # y x is the same product
        yy = np.bincount(t_idx, weights=ry * ry, minlength=n_types)
        cov_sum = np.stack([xx, xy, xy, yy], axis=1).reshape(n_types, 2, 2)
        own = cov_sum / np.maximum(n_t, 1)[:, None, None]
        if m > 0:
            pooled = (same @ cov_sum.reshape(n_types, 4)).reshape(n_types, 2, 2) / np.maximum(class_n, 1)[:, None, None]
            own = (n_t[:, None, None] * own + m * pooled) / (n_t + m)[:, None, None]
        values, vectors = np.linalg.eigh(0.5 * (own + np.swapaxes(own, -1, -2)))
        return [
            (
                means,
                per_seat,
                np.asarray(np.einsum("...ij,...j,...kj->...ik", vectors, np.maximum(values, floor**2), vectors)),
                counts,
            )
            for floor in floors
        ]

    def _finish(
        self,
        state: _State,
        pts: npt.NDArray[np.float64],
        yaws: npt.NDArray[np.float64],
        t_idx: npt.NDArray[np.int64],
        names: list[str],
        class_of: list[str],
        episode_of: npt.NDArray[np.str_] | None,
        setting: npt.NDArray[np.bool_],
        table: TableRect,
        mates: npt.NDArray[np.int64] | None = None,
        symmetric: Sequence[bool] | None = None,
    ) -> None:
        """Turn the best state into the fitted records, seats sorted by edge then along it.

        ``symmetric`` (per type of ``names``; default none) says which types are rotationally symmetric: each
        of them chooses its yaw floor and background alone, the others together with their class's
        (:meth:`_choose_yaw`).
        """
        k = state.origins.shape[0]
        along = [
            float(state.origins[s, 1] if state.sides[s] in ("x_max", "x_min") else state.origins[s, 0])
            for s in range(k)
        ]
        order = sorted(range(k), key=lambda s: (list(SIDES).index(state.sides[s]), along[s]))
        rank = np.empty(k, dtype=np.int64)
        rank[order] = np.arange(k)
        labels = rank[state.labels]
        if episode_of is not None:
            eps = episode_of[setting]
            n_settings = np.array([len(set(eps[labels == s])) for s in range(k)], dtype=np.int64)
        else:
            n_settings = _seat_settings(labels, t_idx, k, len(names)).astype(np.int64)
        total = float(n_settings.sum())
        seats = tuple(
            SeatFrame(
                x=float(state.origins[s, 0]),
                y=float(state.origins[s, 1]),
                facing=SIDES[state.sides[s]],
                side=state.sides[s],
                n_settings=int(n_settings[rank[s]]),
                weight=float(n_settings[rank[s]] / total),
            )
            for s in order
        )
        facing = np.array([seats[s].facing for s in labels])
        relative = wrap_angles(yaws - facing)
        rotations = np.stack([_rotation(SIDES[side]) for side in state.sides])
        local = np.einsum("nji,nj->ni", rotations[state.labels], pts - state.origins[state.labels])
        residuals = local - state.per_seat[t_idx, state.labels]
        position = np.zeros(len(pts), dtype=np.int64)  # each item's index among the items of its type
        for t in range(len(names)):
            position[t_idx == t] = np.arange(int((t_idx == t).sum()))
        # One yaw floor and background per yaw pool (a class's non-symmetric types; each symmetric type alone).
        yaw_models: dict[int, tuple[float, float, float, float]] = {}
        for members in _yaw_pools(names, class_of, symmetric).values():
            chosen = self._choose_yaw([relative[t_idx == t] for t in members])
            yaw_models.update(zip(members, chosen, strict=True))
        widened = self._widened(state, local, t_idx)  # (T, k, 2, 2)
        offsets: dict[str, SeatOffset] = {}
        for t, name in enumerate(names):
            mine = t_idx == t
            own_mates = None
            if mates is not None:
                own_mates = np.where(mates[mine] >= 0, position[np.maximum(mates[mine], 0)], -1).astype(np.int64)
            yaw_mean, yaw_var, _, yaw_background = yaw_models[t]
            offsets[name] = SeatOffset(
                object_type=name,
                object_class=class_of[t],
                forward=float(state.means[t, 0]),
                left=float(state.means[t, 1]),
                covariance=_axis_scaled(np.array(state.covariances[t]), self.spread_scales_),
                yaw=float(yaw_mean),
                yaw_variance=float(max(yaw_var, MIN_YAW_VARIANCE)),
                per_seat=np.array(state.per_seat[t][order]),
                seat_counts=np.array(state.counts[t][order], dtype=np.int64),
                seat_covariances=np.array(widened[t][order]),
                yaw_background=float(yaw_background),
                residuals=None if mates is None else np.array(residuals[mine]),
                mates=own_mates,
            )
        self.seats_ = seats
        self.offsets_ = offsets
        full = np.full(setting.shape[0], -1, dtype=np.int64)
        full[setting] = labels
        self.labels_ = full

    def _seat_covariances(self, state: _State, t: int) -> npt.NDArray[np.float64]:
        """Per seat, type ``t``'s spread widened by the uncertainty of the seat's own offset, (k, 2, 2)."""
        kappa = self.pseudo_count
        counts = state.counts[t].astype(np.float64)
        within = state.covariances[t]
        seen = counts > 0
        between = np.zeros((2, 2))
        if seen.sum() >= 2:
            raw = (state.per_seat[t] * (counts + kappa)[:, None] - kappa * state.means[t]) / np.maximum(counts, 1)[
                :, None
            ]
            d = raw[seen] - state.means[t]
            scatter = np.einsum("s,si,sj->ij", counts[seen], d, d) / counts[seen].sum()
            noise = within * (seen.sum() / counts[seen].sum())  # what the seats' noise alone would scatter
            values, vectors = np.linalg.eigh(0.5 * (scatter - noise + (scatter - noise).T))
            between = (vectors * np.maximum(values, 0.0)) @ vectors.T
        share = kappa / (counts + kappa)
        return np.asarray(
            within[None, :, :] * (1.0 + 1.0 / (counts + kappa))[:, None, None] + between[None] * share[:, None, None]
        )

    def _seat_covariances_all(self, state: _State) -> npt.NDArray[np.float64]:
        """:meth:`_seat_covariances` of every type at once, shape (T, k, 2, 2) (one batched eigh, equal to 1e-15)."""
        kappa = self.pseudo_count
        counts = state.counts.astype(np.float64)  # (T, k)
        within = state.covariances  # (T, 2, 2)
        seen = counts > 0
        n_seen = seen.sum(axis=1)
        between = np.zeros_like(within)
        several = n_seen >= 2
        if several.any():
            means = state.means[:, None, :]
            raw = (state.per_seat * (counts + kappa)[:, :, None] - kappa * means) / np.maximum(counts, 1)[:, :, None]
            d = np.where(seen[:, :, None], raw - means, 0.0)
            total = np.maximum(counts.sum(axis=1), 1.0)  # the unseen seats count 0
            scatter = np.einsum("ts,tsi,tsj->tij", counts, d, d) / total[:, None, None]
            excess = scatter - within * (n_seen / total)[:, None, None]  # less what the seats' noise scatters
            values, vectors = np.linalg.eigh(0.5 * (excess + np.swapaxes(excess, 1, 2)))
            spread = (vectors * np.maximum(values, 0.0)[:, None, :]) @ np.swapaxes(vectors, 1, 2)
            between[several] = spread[several]
        share = kappa / (counts + kappa)
        return np.asarray(
            within[:, None, :, :] * (1.0 + 1.0 / (counts + kappa))[:, :, None, None]
            + between[:, None, :, :] * share[:, :, None, None]
        )

    # -- fitted state -----------------------------------------------------------------------------------

    def model(self) -> SeatModel | None:
        """The fitted seats as an immutable record; None when there was no setting item."""
        if not hasattr(self, "seats_"):
            raise NotFittedError("this SeatEstimator is not fitted yet; call fit(xy, yaw, object_types) first")
        if not self.seats_:
            return None
        return SeatModel(
            seats=self.seats_,
            offsets=dict(sorted(self.offsets_.items())),
            anchor=self.anchor_,
            table=self.table_,
            scores=dict(self.scores_),
            shift_prior=self.shift_prior_,
            shift_reach=self.shift_reach_,
            neighbour_bandwidth=self.neighbour_bandwidth_,
            neighbour_slope=self.neighbour_slope_,
        )


def _anchor(names: list[str], catalogue: ObjectCatalogue, counts: npt.NDArray[np.int64]) -> str:
    """The setting type with the largest footprint area (a dish first); ties and no footprint: most rows."""

    def area(t: str) -> float:
        footprint = catalogue.get(t).footprint
        if footprint is None:
            return 0.0
        if footprint.shape == "disc":
            return math.pi * footprint.length * footprint.width / 4.0
        return footprint.length * footprint.width

    def key(i: int) -> tuple[bool, float, int, str]:
        t = names[i]
        return (catalogue.get(t).object_class == "dishes", area(t), int(counts[i]), t)

    return names[max(range(len(names)), key=key)]


def kernel_shift(
    residuals: npt.NDArray[np.float64],
    mate_residuals: npt.NDArray[np.float64],
    placed: npt.NDArray[np.float64],
    bandwidth: float | npt.NDArray[np.float64],
    radius: float = NEIGHBOUR_RADIUS,
    slope: float = 0.0,
) -> npt.NDArray[np.float64]:
    """The setting kernel: where the next object stood in the training settings most like the started one.

    Each training item ``g`` of the requested type is weighted by
    ``exp(-sum_u d_gu^2 / (2 h^2))`` over the placed types ``u``, ``d_gu`` the distance between the placed
    item's residual and the residual of ``g``'s own mate of type ``u`` (``radius`` when ``g`` had none), and the
    answer moves by the weighted mean of the training items' residuals. With a ``slope`` b it moves further by
    b times the mean, over the placed types, of how far each placed item lies from the weighted mean of the
    same type's mates of those items, each such gap at most ``h`` long (a local-linear correction: b = 1 moves
    the answer with the started setting's offset from its kernel neighbours, as if the setting were moved as a
    whole; it moves by at most ``b h``). All in the seat frame.

    Parameters
    ----------
    residuals : ndarray, shape (n, 2)
        The requested type's training items' residuals.
    mate_residuals : ndarray, shape (n, U, 2)
        Their mates' residuals for the ``U`` placed types, NaN where an item had no mate of that type.
    placed : ndarray, shape (U, 2)
        The placed items' residuals, one per placed type.
    bandwidth : float or ndarray of shape (B,)
        ``h``, metres; several give one shift each.
    radius : float
        The distance charged for a missing mate.
    slope : float
        ``b``; 0 (the default): the weighted mean alone.

    Returns
    -------
    ndarray, shape (2,), or (B, 2) for several bandwidths
        The shift; (0, 0) without training items.
    """
    h = np.atleast_1d(np.asarray(bandwidth, dtype=np.float64))
    if residuals.shape[0] == 0:
        out = np.zeros((h.size, 2))
    else:
        d2 = ((mate_residuals - placed[None, :, :]) ** 2).sum(axis=2)  # (n, U)
        total = np.where(np.isnan(d2), radius * radius, d2).sum(axis=1)  # (n,)
        logs = -total[None, :] / (2.0 * h[:, None] ** 2)  # (B, n)
        w = np.exp(logs - logs.max(axis=1, keepdims=True))
        out = (w @ residuals) / w.sum(axis=1, keepdims=True)
        if slope != 0.0:
            every = np.ones(placed.shape[:1], dtype=bool)
            out = out + slope * _kernel_trend(w[:, None, :], mate_residuals, placed[None], every[None], h)[:, 0]
    return out[0] if np.ndim(bandwidth) == 0 else out


def _kernel_trend(
    weights: npt.NDArray[np.float64],
    mate_residuals: npt.NDArray[np.float64],
    placed: npt.NDArray[np.float64],
    has: npt.NDArray[np.bool_],
    bandwidths: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """The setting kernel's local-linear correction at slope 1, per bandwidth and query, shape (B, h, 2).

    ``weights`` (B, h, g): the kernel weights of the ``g`` training items for ``h`` queries under each of the
    ``bandwidths`` (B,); ``mate_residuals`` (g, U, 2), NaN for no mate; ``placed`` (h, U, 2) the queries' placed
    residuals, counted where ``has`` (h, U). For each placed type the gap between the placed residual and the
    weighted mean of the training items' mates of that type (only items with such a mate count; a type none of
    them has is passed over), shortened to at most the bandwidth (the kernel's neighbours say how a setting
    moves only within about that distance of theirs, so a placed item far from every setting moves the answer
    by at most one bandwidth), averaged over the placed types.
    """
    have = ~np.isnan(mate_residuals[..., 0])  # (g, U)
    w = weights[..., None] * have[None, None]  # (B, h, g, U)
    total = w.sum(axis=2)  # (B, h, U)
    mean = np.einsum("bhgu,guj->bhuj", w, np.nan_to_num(mate_residuals)) / np.where(total > 0, total, 1.0)[..., None]
    ok = (total > 0) & has[None]
    gap = np.where(ok[..., None], placed[None] - mean, 0.0)  # (B, h, U, 2)
    length = np.hypot(gap[..., 0], gap[..., 1])
    reach = np.asarray(bandwidths, dtype=np.float64).reshape(-1, 1, 1)
    gap = gap * np.minimum(1.0, reach / np.maximum(length, 1e-300))[..., None]
    return np.asarray(gap.sum(axis=2) / np.maximum(ok.sum(axis=2), 1)[..., None], dtype=np.float64)


def _mate_index(
    pts: npt.NDArray[np.float64],
    t_idx: npt.NDArray[np.int64],
    labels: npt.NDArray[np.int64],
    n_types: int,
    episodes: npt.NDArray[np.str_] | None,
) -> npt.NDArray[np.int64]:
    """For every item and setting type, the item of that type in its setting (-1: none), shape (n, T).

    The setting of an item: with episodes its episode's items at the same seat, else the items at the same
    seat within :data:`NEIGHBOUR_RADIUS`; of several of one type, the nearest.
    """
    n = len(pts)
    out = np.full((n, n_types), -1, dtype=np.int64)
    if n == 0:
        return out
    ok = (labels[:, None] == labels[None, :]) & (t_idx[:, None] != t_idx[None, :])
    if episodes is not None:
        code = np.unique(episodes, return_inverse=True)[1].ravel()
        ok &= code[:, None] == code[None, :]
    # Distances of the candidate pairs only (np.hypot is the slow part of an all-pairs matrix).
    i, j = np.nonzero(ok)
    near_ij = np.hypot(pts[i, 0] - pts[j, 0], pts[i, 1] - pts[j, 1])
    if episodes is None:
        close = near_ij <= NEIGHBOUR_RADIUS
        i, j, near_ij = i[close], j[close], near_ij[close]
    d = np.full((n, n), np.inf)
    d[i, j] = near_ij
    for u in range(n_types):
        cols = np.flatnonzero(t_idx == u)
        if cols.size == 0:
            continue
        near = np.argmin(d[:, cols], axis=1)
        found = np.isfinite(d[np.arange(n), cols[near]])
        out[found, u] = cols[near[found]]
    return out


def _kmeans(
    pts: npt.NDArray[np.float64], k: int, seed: int, n_init: int = KMEANS_INIT, n_iter: int = 100
) -> npt.NDArray[np.float64]:
    """Centres of ``k`` clusters of ``pts`` by Lloyd's k-means, the best (least inertia) of ``n_init`` k-means++ starts.

    A small numpy k-means (the seats' start needs no more): deterministic for a seed, ``k`` at most the
    number of distinct points.
    """
    rng = np.random.default_rng(seed)
    n = pts.shape[0]
    x, y = pts[:, 0].copy(), pts[:, 1].copy()
    best_centres = pts[:k].copy()
    best_inertia = math.inf
    for _ in range(max(1, n_init)):
        centres = np.empty((k, 2))
        centres[0] = pts[rng.integers(n)]
        d2 = (x - centres[0, 0]) ** 2 + (y - centres[0, 1]) ** 2
        for c in range(1, k):
            total = float(d2.sum())
            if total > 0.0:  # rng.choice(n, p=d2 / total), draw for draw, without its checks
                cdf = (d2 / total).cumsum()
                cdf /= cdf[-1]
                pick = int(cdf.searchsorted(rng.random(), side="right"))
            else:
                pick = int(rng.integers(n))
            centres[c] = pts[pick]
            d2 = np.minimum(d2, (x - centres[c, 0]) ** 2 + (y - centres[c, 1]) ** 2)
        labels = np.full(n, -1, dtype=np.int64)
        for _ in range(n_iter):
            dist = (x[:, None] - centres[None, :, 0]) ** 2 + (y[:, None] - centres[None, :, 1]) ** 2
            new = dist.argmin(axis=1)
            if (new == labels).all():
                break
            labels = new
            sizes = np.bincount(labels, minlength=k)
            moved = np.stack(
                [np.bincount(labels, weights=x, minlength=k), np.bincount(labels, weights=y, minlength=k)], 1
            )
            centres = np.where(sizes[:, None] > 0, moved / np.maximum(sizes, 1)[:, None], centres)
        inertia = float(((pts - centres[labels]) ** 2).sum())
        if inertia < best_inertia:
            best_centres, best_inertia = centres.copy(), inertia
    return best_centres


def _fold_frames(
    fold: _Fold, pts: npt.NDArray[np.float64], t_idx: npt.NDArray[np.int64], n_types: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
    """What the spread and background CVs score one inner fold with, or None when it holds out nothing scorable.

    Returns the held-out items whose type the fold's training items have (``test``), the training items in
    their own seat's frame (``own``, (n, 2)), the test items in every seat's frame (``local_test``, (m, k, 2))
    and the seats' setting counts floored at 0.5 (``weights``, (k,)).
    """
    state, held, train = fold.state, fold.held, fold.train
    seen = np.bincount(t_idx[train], minlength=n_types) > 0
    test = held[seen[t_idx[held]]]
    if test.size == 0:
        return None
    rotations = np.stack([_rotation(SIDES[side]) for side in state.sides])
    own = np.einsum("nji,nj->ni", rotations[state.labels], pts[train] - state.origins[state.labels])
    local_test = np.einsum("kji,mkj->mki", rotations, pts[test][:, None, :] - state.origins[None, :, :])
    weights = np.maximum(_seat_settings(state.labels, t_idx[train], state.origins.shape[0], n_types), 0.5)
    return test, own, local_test, weights


def _crowded(state: _State, spacing: float) -> bool:
    """Whether two seats on the same edge are closer than ``spacing``."""
    k = state.origins.shape[0]
    return any(
        state.sides[a] == state.sides[b] and float(np.hypot(*(state.origins[a] - state.origins[b]))) < spacing
        for a in range(k)
        for b in range(a + 1, k)
    )


def _episode_groups(episodes: npt.NDArray[np.str_], t_idx: npt.NDArray[np.int64]) -> list[npt.NDArray[np.int64]]:
    """Indices of the items of one type in one episode, for every such group of two or more."""
    groups: dict[tuple[str, int], list[int]] = {}
    for i, (e, t) in enumerate(zip(episodes, t_idx, strict=True)):
        groups.setdefault((str(e), int(t)), []).append(i)
    return [np.array(g, dtype=np.int64) for g in groups.values() if len(g) > 1]


def _seat_settings(
    labels: npt.NDArray[np.int64], t_idx: npt.NDArray[np.int64], k: int, n_types: int
) -> npt.NDArray[np.float64]:
    """Settings per seat without episodes: the count of the seat's most frequent type."""
    counts = np.zeros((n_types, k))
    np.add.at(counts, (t_idx, labels), 1.0)
    return np.asarray(counts.max(axis=0))


_SAME_CLASS: dict[tuple[str, ...], npt.NDArray[np.float64]] = {}


def _same_class(class_of: tuple[str, ...]) -> npt.NDArray[np.float64]:
    """``same[t, u]`` = 1.0 where setting types ``t`` and ``u`` are of one class (memoised per class list)."""
    if class_of not in _SAME_CLASS:
        same = np.array([[a == b for b in class_of] for a in class_of], dtype=np.float64).reshape(len(class_of), -1)
        same.setflags(write=False)
        _SAME_CLASS[class_of] = same
    return _SAME_CLASS[class_of]


def _floored_batch(covariances: npt.NDArray[np.float64], floor: float) -> npt.NDArray[np.float64]:
    """Every 2x2 matrix of ``covariances`` (..., 2, 2) with each eigenvalue raised to at least ``floor``."""
    values, vectors = np.linalg.eigh(0.5 * (covariances + np.swapaxes(covariances, -1, -2)))
    values = np.maximum(values, floor)
    return np.asarray(np.einsum("...ij,...j,...kj->...ik", vectors, values, vectors))


def _costs(
    pts: npt.NDArray[np.float64],
    t_idx: npt.NDArray[np.int64],
    origins: npt.NDArray[np.float64],
    rotations: npt.NDArray[np.float64],
    per_seat: npt.NDArray[np.float64],
    covariances: npt.NDArray[np.float64],
    weights: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """Negative log of ``weight_s * N(x_i; predicted_ts, Sigma_t)`` (without 2 pi) per item and seat, (n, k)."""
    # In each seat's frame the covariance is the type's own, so work there.
    local = np.einsum("kji,nkj->nki", rotations, pts[:, None, :] - origins[None, :, :])  # (n, k, 2)
    residual = local - per_seat[t_idx]  # (n, k, 2)
    inverse = np.linalg.inv(covariances)[t_idx]  # (n, 2, 2)
    maha = np.einsum("nki,nij,nkj->nk", residual, inverse, residual)
    log_det = np.log(np.linalg.det(covariances))[t_idx]
    return np.asarray(0.5 * maha + 0.5 * log_det[:, None] - np.log(np.maximum(weights, 1e-12))[None, :])


def _yaw_pools(names: Sequence[str], class_of: Sequence[str], symmetric: Sequence[bool] | None) -> dict[str, list[int]]:
    """The types (indices into ``names``) that share a yaw floor and background: a class's non-symmetric types.

    A rotationally symmetric type is a pool of its own: its yaw says nothing about how its class is turned.
    """
    pools: dict[str, list[int]] = {}
    for t, name in enumerate(names):
        own = symmetric is not None and symmetric[t]
        pools.setdefault(f"type:{name}" if own else f"class:{class_of[t]}", []).append(t)
    return pools


def _yaw_under_background(yaws: npt.NDArray[np.float64], background: float) -> tuple[float, float]:
    """(mean, variance) of a wrapped normal fitted to ``yaws`` under a uniform yaw background of share ``background``.

    A few EM steps: a yaw the wrapped normal cannot explain (a spoon laid the other way round) goes mostly to
    the background instead of widening the wrapped normal.
    """
    mean, variance = circular_mean_variance(yaws)
    for _ in range(YAW_EM_STEPS if background > 0.0 and yaws.size > 2 else 0):
        wrapped = np.exp(wrapped_normal_log_pdf(yaws, mean, variance)) * (1.0 - background)
        keep = wrapped / (wrapped + background / (2.0 * math.pi))
        mean, variance = circular_mean_variance(yaws, keep)
    return mean, variance


def _seat_factors(
    own: npt.NDArray[np.float64],
    t_idx: npt.NDArray[np.int64],
    labels: npt.NDArray[np.int64],
    per_seat: npt.NDArray[np.float64],
    seat_cov: npt.NDArray[np.float64],
    k: int,
    pseudo_counts: Sequence[float],
) -> npt.NDArray[np.float64]:
    """Each seat's own spread factor for each pseudo-count, shape (V, k): ``(sum_i d_i^2 / 2 + nu) / (n_s + nu)``.

    ``own`` (n, 2) are items in their seats' frames, ``t_idx`` and ``labels`` their types and seats, ``per_seat``
    (T, k, 2) and ``seat_cov`` (T, k, 2, 2) where each type goes at each seat and its spread there; ``d_i`` is
    item ``i``'s Mahalanobis distance under its type's spread at its seat (``d^2 / 2`` is 1 on average for
    Gaussian items), ``n_s`` the seat's items. An infinite ``nu`` (or a seat without items) gives 1.
    """
    residual = own - per_seat[t_idx, labels]
    d2 = np.einsum("ni,nij,nj->n", residual, np.linalg.inv(seat_cov)[t_idx, labels], residual) / 2.0
    total = np.bincount(labels, weights=d2, minlength=k)
    n = np.bincount(labels, minlength=k).astype(np.float64)
    out = np.ones((len(pseudo_counts), k))
    for v, nu in enumerate(pseudo_counts):
        if math.isfinite(nu):
            out[v] = (total + nu) / (n + nu)
    return out


def _axis_scaled(covariance: npt.NDArray[np.float64], scales: tuple[float, float]) -> npt.NDArray[np.float64]:
    """``covariance`` (..., 2, 2) of a seat frame with its forward variance times ``scales[0]`` and its left
    variance times ``scales[1]``: ``D cov D``, ``D`` the diagonal of their square roots."""
    root = np.sqrt(np.asarray(scales, dtype=np.float64))
    return np.asarray(covariance * np.outer(root, root), dtype=np.float64)


def _circular_moments(
    angles: npt.NDArray[np.float64], weights: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """:func:`~costmap_learning.circular.circular_mean_variance` of ``angles`` (n,) under each row of ``weights``
    (..., n) at once: means and wrapped-normal variances of shape (...)."""
    total = weights.sum(axis=-1)
    c = (weights @ np.cos(angles)) / total
    s = (weights @ np.sin(angles)) / total
    r = np.hypot(c, s)
    flat = r < MIN_RESULTANT
    mean = np.where(flat, 0.0, np.arctan2(s, c))
    resultant = np.minimum(np.maximum(r, MIN_RESULTANT), 1.0)
    variance = np.where(flat, -2.0 * math.log(MIN_RESULTANT), -2.0 * np.log(resultant))
    return mean, np.maximum(variance, MIN_VARIANCE)


def _yaw_cv_totals(
    relative: npt.NDArray[np.float64],
    folds: list[npt.NDArray[np.int64]],
    floors: npt.NDArray[np.float64],
    backgrounds: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """Summed held-out ``_yaw_log_pdf`` of ``relative`` over ``folds``, per (floor, background), shape (F, B).

    Every fold's wrapped normal is fitted on its training items under every background at once, as
    :func:`_yaw_under_background` fits one (the same EM steps), and the floors are applied in closed form.
    """
    n = relative.shape[0]
    held = np.zeros((len(folds), n))
    for f, rows in enumerate(folds):
        held[f, rows] = 1.0
    train = np.broadcast_to((1.0 - held)[:, None, :], (len(folds), backgrounds.size, n))  # (Fo, B, n)
    mean, variance = _circular_moments(relative, train)  # (Fo, B)
    bg = backgrounds[None, :, None]
    em = (backgrounds > 0.0)[None, :] & ((n - held.sum(axis=1)) > 2)[:, None]  # as _yaw_under_background
    for _ in range(YAW_EM_STEPS if em.any() else 0):
        logs = wrapped_normal_log_pdf(relative[None, None, :], mean[..., None], variance[..., None])
        wrapped = np.exp(logs) * (1.0 - bg)
        keep = wrapped / (wrapped + bg / (2.0 * math.pi))
        step_mean, step_variance = _circular_moments(relative, keep * train)
        mean, variance = np.where(em, step_mean, mean), np.where(em, step_variance, variance)
    variances = np.maximum(variance[..., None], np.square(floors))  # (Fo, B, F)
    logs = wrapped_normal_log_pdf(relative[None, None, None, :], mean[..., None, None], variances[..., None])
    with np.errstate(divide="ignore"):
        mixed = np.logaddexp(np.log1p(-bg)[..., None] + logs, (np.log(bg) - math.log(2.0 * math.pi))[..., None])
    logs = np.where((backgrounds > 0.0)[None, :, None, None], mixed, logs)  # (Fo, B, F, n)
    return np.asarray(np.einsum("obfn,on->fb", logs, held), dtype=np.float64)


def _yaw_log_pdf(
    yaws: npt.NDArray[np.float64], mean: float, variance: float | npt.NDArray[np.float64], background: float
) -> npt.NDArray[np.float64]:
    """``log((1 - c) WN(yaw; mean, variance) + c / 2 pi)``, computed in log space."""
    wrapped = wrapped_normal_log_pdf(yaws, mean, variance)
    if background <= 0.0:
        return wrapped
    return np.asarray(
        np.logaddexp(math.log1p(-background) + wrapped, math.log(background) - math.log(2.0 * math.pi)),
        dtype=np.float64,
    )


def _share(value: Any, what: str) -> float:
    """``value`` as a share in [0, 1); ValueError naming ``what`` otherwise."""
    share = float(value)
    if not 0.0 <= share < 1.0:
        raise ValueError(f"{what} must be in [0, 1), got {value!r}")
    return share


def _slope(value: Any, what: str) -> float:
    """``value`` as a slope in [0, 1]; ValueError naming ``what`` otherwise."""
    slope = float(value)
    if not 0.0 <= slope <= 1.0:
        raise ValueError(f"{what} must be in [0, 1], got {value!r}")
    return slope


def _positive(value: Any, what: str) -> float:
    """``value`` as a finite positive float; ValueError naming ``what`` otherwise."""
    number = float(value)
    if not (math.isfinite(number) and number > 0.0):
        raise ValueError(f"{what} must be a finite positive number, got {value!r}")
    return number


MAX_ENUMERATED_ASSIGNMENTS = 5040
"""Assignments of a few items to distinct seats are found by trying them all when there are at most this many
(``k! / (k - m)!`` for ``m`` items and ``k`` seats: 7 items at 7 seats); larger ones by scipy's solver."""

_PERMUTATIONS: dict[tuple[int, int], npt.NDArray[np.int64]] = {}


def _permutations(k: int, m: int) -> npt.NDArray[np.int64]:
    """Every way to give ``m`` items distinct seats of ``k``, shape (k! / (k - m)!, m), in lexicographic order."""
    if (k, m) not in _PERMUTATIONS:
        _PERMUTATIONS[(k, m)] = np.array(list(itertools.permutations(range(k), m)), dtype=np.int64).reshape(-1, m)
    return _PERMUTATIONS[(k, m)]


def _assign(cost: npt.NDArray[np.float64], groups: list[npt.NDArray[np.int64]]) -> npt.NDArray[np.int64]:
    """Each item's cheapest seat; the items of one type in one episode go to distinct seats where they can.

    The distinct seats of a group minimise its total cost. The groups of one size are solved together by
    trying every assignment (:data:`MAX_ENUMERATED_ASSIGNMENTS`; ties: the first in lexicographic order), so
    the fit needs no scipy (its import costs every worker process 37 MB); larger ones by
    :func:`scipy.optimize.linear_sum_assignment`.
    """
    labels: npt.NDArray[np.int64] = np.argmin(cost, axis=1).astype(np.int64)
    k = cost.shape[1]
    by_size: dict[int, list[npt.NDArray[np.int64]]] = {}
    for g in groups:
        if len(g) <= k:
            by_size.setdefault(len(g), []).append(g)
    for m, same in by_size.items():
        if math.perm(k, m) > MAX_ENUMERATED_ASSIGNMENTS:
            from scipy.optimize import linear_sum_assignment

            for g in same:
                rows, cols = linear_sum_assignment(cost[g])
                labels[g[rows]] = np.asarray(cols, dtype=np.int64)
            continue
        items = np.stack(same)  # (G, m)
        seats = _permutations(k, m)  # (P, m)
        totals = cost[items[:, None, :], seats[None, :, :]].sum(axis=2)  # (G, P)
        labels[items] = seats[np.argmin(totals, axis=1)]
    return labels


# -- the place_settings method ------------------------------------------------------------------------------

PLACE_SETTINGS = "place_settings"
"""The name of the fitting method (``FitConfig.method``) that learns seats."""

MIN_YAW_SPREAD = 0.05
"""Floor of a setting type's relative-yaw standard deviation in its costmap, radians."""


def seat_costmap(
    seats: SeatModel,
    object_type: str,
    base: CostmapParams,
    labels: npt.NDArray[np.int64],
    background_weight: float | None = None,
) -> CostmapParams:
    """The destination costmap of a setting type: one component at every seat, weighted by the seat's use.

    Parameters
    ----------
    seats : SeatModel
    object_type : str
        A type of ``seats.offsets``.
    base : CostmapParams
        The type's training rows, background area and yaw symmetry, which are kept (:func:`seat_base`, or the
        type's own ``regularised`` fit); so is its background weight unless ``background_weight`` is given.
    labels : ndarray of int, shape (n,)
        The seat of each of ``base``'s training rows.
    background_weight : float, optional
        The share of the uniform position background (:attr:`SeatEstimator.backgrounds_`).

    Returns
    -------
    CostmapParams
        Component ``s`` is seat ``s``: mean and covariance of the type there, in the rows' frame, its yaw.
    """
    k = seats.n_seats
    offset = seats.offsets[object_type]
    yaw_means = np.empty(k)
    yaw_variances = np.empty(k)
    for s in range(k):
        yaw_means[s], yaw_variances[s] = seats.yaw(object_type, s)
    return dataclasses.replace(
        base,
        means=np.array([seats.mean(object_type, s) for s in range(k)]),
        covariances=np.array([seats.covariance(object_type, s) for s in range(k)]),
        weights=np.array([seat.weight for seat in seats.seats]),
        orientation_means=yaw_means,
        orientation_variances=np.maximum(yaw_variances, MIN_YAW_SPREAD**2),
        yaw_background_weight=offset.yaw_background if offset.yaw_background > 0.0 else base.yaw_background_weight,
        labels=np.asarray(labels, dtype=np.int64),
        silhouette={},
        converged=True,
        background_weight=base.background_weight if background_weight is None else float(background_weight),
    )


def seat_base(xy: npt.ArrayLike, yaw: npt.ArrayLike, background_area: float, symmetric: bool) -> CostmapParams:
    """What a setting type's costmap keeps of its own rows before :func:`seat_costmap` fills in the seats.

    Its training rows, background area and yaw symmetry; no component yet (the seats are its components).
    ``place_settings`` fits no per-type mixture of a setting type: :func:`seat_costmap` would replace it.

    Raises
    ------
    QueryError
        If the arrays are malformed.
    """
    points, yaws = checked_rows(xy, yaw)
    return CostmapParams(
        means=np.empty((0, 2)),
        covariances=np.empty((0, 2, 2)),
        weights=np.empty(0),
        orientation_means=np.empty(0),
        orientation_variances=np.empty(0),
        points=points,
        yaws=yaws,
        labels=np.empty(0, dtype=np.int64),
        silhouette={},
        background_area=float(background_area),
        yaw_symmetric=bool(symmetric),
    )


def fit_place_settings(
    demos: Demonstrations,
    items: Mapping[str, Item],
    config: FitConfig,
    *,
    catalogue: ObjectCatalogue | None = None,
    table: TableRect | None = None,
    background_area: float | None = None,
) -> tuple[dict[str, Item], SeatModel | None]:
    """Learn one group's seats and give its setting types their seat costmaps (the ``place_settings`` method).

    Parameters
    ----------
    demos : Demonstrations
        Every row of the group, also of types left out for too few rows (they help to find the seats).
    items : Mapping of str to Item
        The group's items as fitted type by type; shared types keep theirs (placed relative to the table). A
        setting type's destination may be its :func:`seat_base` only.
    config : FitConfig
        ``k_max`` and ``random_state`` are used.
    catalogue : ObjectCatalogue, optional
        Classes and footprints; the default catalogue when omitted.
    table : TableRect, optional
        The table whose edges hold the seats; default the rectangle of the group's placements.
    background_area : float, optional
        The area of the setting types' uniform position background; when given, each setting type's
        background share is chosen by the seats' inner cross-validation (:attr:`SeatEstimator.backgrounds_`),
        else the one of its destination in ``items`` is kept.

    Returns
    -------
    items : dict of str to Item
        ``items`` with the destination of every setting type replaced by :func:`seat_costmap`.
    seats : SeatModel or None
        None when the group has no setting item.
    """
    estimator = SeatEstimator(k_max=config.k_max, random_state=config.random_state).fit(
        demos.to_xy,
        demos.to_yaw,
        demos.object_type,
        table=table,
        catalogue=catalogue,
        episodes=demos.episode,
        background_area=background_area,
    )
    seats = estimator.model()
    out = dict(items)
    if seats is None:
        return out, None
    for otype, item in items.items():
        if otype not in seats.offsets:
            continue
        labels = estimator.labels_[demos.object_type == otype]
        costmap = seat_costmap(seats, otype, item.destination, labels, estimator.backgrounds_.get(otype))
        out[otype] = dataclasses.replace(item, destination=costmap)
    return out, seats


# -- saving ---------------------------------------------------------------------------------------------------


def seat_model_to_dict(seats: SeatModel) -> dict[str, Any]:
    """The seat model as JSON-ready data (floats kept exactly); :func:`seat_model_from_dict` reads it back."""
    table = seats.table
    return {
        "anchor": seats.anchor,
        "table": {
            "name": table.name,
            "x_min": table.x_min,
            "x_max": table.x_max,
            "y_min": table.y_min,
            "y_max": table.y_max,
        },
        "scores": [[int(k), float(v)] for k, v in seats.scores.items()],
        "shift_prior": seats.shift_prior,
        "shift_reach": None if math.isinf(seats.shift_reach) else seats.shift_reach,
        **({} if seats.neighbour_bandwidth is None else {"neighbour_bandwidth": seats.neighbour_bandwidth}),
        **({} if seats.neighbour_slope == 0.0 else {"neighbour_slope": seats.neighbour_slope}),
        "seats": [
            {"x": s.x, "y": s.y, "facing": s.facing, "side": s.side, "n_settings": s.n_settings, "weight": s.weight}
            for s in seats.seats
        ],
        "offsets": {
            t: {
                "object_class": o.object_class,
                "forward": o.forward,
                "left": o.left,
                "covariance": o.covariance.tolist(),
                "yaw": o.yaw,
                "yaw_variance": o.yaw_variance,
                "per_seat": o.per_seat.tolist(),
                "seat_counts": o.seat_counts.tolist(),
                **({} if o.seat_covariances is None else {"seat_covariances": o.seat_covariances.tolist()}),
                **({} if o.yaw_background == 0.0 else {"yaw_background": o.yaw_background}),
                **({} if o.residuals is None else {"residuals": o.residuals.tolist()}),
                **({} if o.mates is None else {"mates": o.mates.tolist()}),
            }
            for t, o in seats.offsets.items()
        },
    }


def seat_model_from_dict(data: Any, what: str = "seats") -> SeatModel:
    """Read :func:`seat_model_to_dict`'s data.

    Raises
    ------
    ModelFileError
        Naming ``what`` and the field, if a field is missing or malformed.
    """
    try:
        rect = data["table"]
        table = TableRect(
            str(rect["name"]), float(rect["x_min"]), float(rect["x_max"]), float(rect["y_min"]), float(rect["y_max"])
        )
        frames = tuple(
            SeatFrame(
                x=float(s["x"]),
                y=float(s["y"]),
                facing=float(s["facing"]),
                side=str(s["side"]),
                n_settings=int(s["n_settings"]),
                weight=float(s["weight"]),
            )
            for s in data["seats"]
        )
        if not frames or any(s.side not in SIDES for s in frames):
            raise ValueError(f"expected at least one seat on one of the edges {list(SIDES)}")
        offsets = {}
        n_types = len(data["offsets"])
        for t, o in data["offsets"].items():
            per_seat = np.array(o["per_seat"], dtype=np.float64)
            covariance = np.array(o["covariance"], dtype=np.float64)
            counts = np.array(o["seat_counts"], dtype=np.int64)
            if per_seat.shape != (len(frames), 2) or covariance.shape != (2, 2) or counts.shape != (len(frames),):
                raise ValueError(f"offset {t!r} does not have one entry per seat and a 2x2 covariance")
            if not (np.isfinite(per_seat).all() and np.isfinite(covariance).all()):
                raise ValueError(f"offset {t!r} holds a value that is not finite")
            if np.linalg.eigvalsh(covariance).min() <= 0.0:
                raise ValueError(f"offset {t!r} has a covariance that is not positive definite")
            seat_covariances = None
            if o.get("seat_covariances") is not None:
                seat_covariances = np.array(o["seat_covariances"], dtype=np.float64)
                if seat_covariances.shape != (len(frames), 2, 2) or not np.isfinite(seat_covariances).all():
                    raise ValueError(f"offset {t!r} does not have one finite 2x2 covariance per seat")
                if np.linalg.eigvalsh(seat_covariances).min() <= 0.0:
                    raise ValueError(f"offset {t!r} has a seat covariance that is not positive definite")
            residuals = mates = None
            if o.get("residuals") is not None or o.get("mates") is not None:
                residuals = np.array(o["residuals"], dtype=np.float64).reshape(-1, 2)
                mates = np.array(o["mates"], dtype=np.int64).reshape(-1, n_types)
                if residuals.shape[0] != mates.shape[0] or not np.isfinite(residuals).all():
                    raise ValueError(f"offset {t!r} does not have one finite residual and one mate row per item")
            offsets[str(t)] = SeatOffset(
                object_type=str(t),
                object_class=str(o["object_class"]),
                forward=float(o["forward"]),
                left=float(o["left"]),
                covariance=covariance,
                yaw=float(o["yaw"]),
                yaw_variance=float(o["yaw_variance"]),
                per_seat=per_seat,
                seat_counts=counts,
                seat_covariances=seat_covariances,
                yaw_background=_share(o.get("yaw_background", 0.0), f"offset {t!r} yaw_background"),
                residuals=residuals,
                mates=mates,
            )
        for t, o in offsets.items():
            if o.mates is None:
                continue
            sizes = np.array([0 if u.residuals is None else u.residuals.shape[0] for u in offsets.values()])
            if ((o.mates < -1) | (o.mates >= sizes[None, :])).any():
                raise ValueError(f"offset {t!r} names a mate that is not a training item of its type")
        return SeatModel(
            seats=frames,
            offsets=offsets,
            anchor=str(data["anchor"]),
            table=table,
            scores={int(k): float(v) for k, v in data["scores"]},
            shift_prior=_positive(data.get("shift_prior", DEFAULT_SHIFT_PRIOR), "shift_prior"),
            shift_reach=(
                math.inf
                if "shift_reach" in data and data["shift_reach"] is None
                else _positive(data.get("shift_reach", DEFAULT_SHIFT_REACH), "shift_reach")
            ),
            neighbour_bandwidth=(
                None
                if data.get("neighbour_bandwidth") is None
                else _positive(data["neighbour_bandwidth"], "neighbour_bandwidth")
            ),
            neighbour_slope=_slope(data.get("neighbour_slope", 0.0), "neighbour_slope"),
        )
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError, ConfigError) as exc:
        detail = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ModelFileError(f"{what}: malformed seat model ({detail}); refit the model") from exc


def seat_table(xy: npt.ArrayLike, default: TableRect | None = None, margin: float = 0.02) -> TableRect:
    """The table whose edges hold a group's seats: ``default`` (IslandArea) when it holds every placement.

    Parameters
    ----------
    xy : array-like, shape (n, 2)
        The group's destinations.
    default : TableRect, optional
        The configured table; IslandArea (SPEC 6) when omitted.
    margin : float
        Metres a placement may lie beyond ``default``'s edges.

    Returns
    -------
    TableRect
        ``default``, or the rectangle of the placements when some lie off it (another table).
    """
    table = default or TableRect()
    points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] == 0 or all(table.contains(float(x), float(y), margin) for x, y in points):
        return table
    lo, hi = points.min(axis=0), points.max(axis=0)
    return TableRect(
        "placements", float(lo[0]), float(max(hi[0], lo[0] + 1e-3)), float(lo[1]), float(max(hi[1], lo[1] + 1e-3))
    )
