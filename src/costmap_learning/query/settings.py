"""Next-object answers from a group's seats (the ``place_settings`` method, issue 11 §1).

With seats (:mod:`costmap_learning.model.seats`), a setting type's destination costmap has component ``s`` at
seat ``s``. Given the objects already placed, the answer for a setting type ``o`` is chosen so:

1. Every placed *setting item* (class dishes, cutlery or drinkware; any of them starts a setting) is assigned
   to the seat its type's component is most probable for: the seat whose setting it belongs to. Placed
   objects of other classes (shared food) start no setting; placed objects of unknown types are ignored.
2. The *started* settings are the seats with at least one placed setting item. Those that lack an ``o`` are
   answered (``Step.RELATIONAL``; one relation per placed type and seat followed): each seat's component,
   weighted by the number of placed items assigned to it (the seat's share of use breaks ties), so the
   highest-weight component is the setting the placed objects belong to. Placing more items of that
   setting only adds to its weight, so it never moves the answer away from the started setting.
3. Only when no started setting lacks an ``o`` are the empty seats answered, weighted by their use
   (``Step.CUT`` if every placed item is an ``o``, else ``Step.FALLBACK``); with nothing placed, every seat
   (``Step.ALL``). No seat left: :class:`~costmap_learning.errors.NoFreePlacementError`.

Within a started setting, the component's mean follows the placed items: the person's setting is shifted
as a whole, so each placed item's residual ``r_i`` (where it stands less where its type goes at that seat)
moves the answer by ``sum(w_i r_i) / (sum(w_i) + shift_prior)``, where ``w_i`` says how near item ``i`` goes
to the requested one (``shift_reach``); both are the seat model's, chosen by cross-validation inside the
fit's rows (:class:`~costmap_learning.model.seats.SeatModel`); the covariance and yaw are the seat's. When the
fit's cross-validation chose the *setting kernel* instead (``SeatModel.neighbour_bandwidth``), the mean moves
to where the requested type stood in the training settings most like the started one
(:func:`~costmap_learning.model.seats.kernel_shift`: each training item weighted by how near its own mates'
residuals are to the placed items' residuals).

A shared type (cereal, milk, juice) goes beside what is on the table (:func:`shared_answer`). When the
group's next objects follow the setting kernel, so does the shared type: its training rows are weighted by
how near their *mates* (the nearest training row of every other type within a place setting's extent,
:func:`shared_mates`) are to the placed objects, with the group's bandwidth, and each component moves to
its rows' weighted mean.

Every position is in the frame of the model's rows (the map frame), metres.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from costmap_learning.errors import NoFreePlacementError, QueryError
from costmap_learning.model.seats import (
    DEFAULT_SHIFT_PRIOR,
    DEFAULT_SHIFT_REACH,
    NEIGHBOUR_RADIUS,
    SeatModel,
    kernel_shift,
)
from costmap_learning.query.answer import Box, Component, Relation, Step

__all__ = [
    "LOCAL_REACH",
    "SHARED_REACH",
    "SHIFT_PRIOR",
    "SHIFT_REACH",
    "PlacedInSeat",
    "PreparedSeats",
    "SettingsAnswer",
    "SharedRows",
    "settings_answer",
    "shared_answer",
    "shared_mates",
]

SHIFT_PRIOR = DEFAULT_SHIFT_PRIOR
"""Pseudo-items at no shift: how much evidence the placed items of a setting need to move its next object.

It is the ratio of a single placement's noise variance to the variance of a whole setting's shift. A fitted
seat model carries its own (``SeatModel.shift_prior``, chosen by cross-validation inside the fit's rows); this
is the value of models saved before that."""

SHIFT_REACH = DEFAULT_SHIFT_REACH
"""Length scale, metres, of how much a placed item's residual counts for the next object: by
``exp(-d^2 / (2 SHIFT_REACH^2))``, ``d`` the distance between where the two types go at the seat, so the
items placed next to it count most. A fitted seat model carries its own (``SeatModel.shift_reach``)."""


class PlacedInSeat(NamedTuple):
    """A placed object of a known type, with the seat it was assigned to (-1: not a setting item)."""

    object_type: str
    seat: int
    x: float
    y: float


@dataclass(frozen=True, eq=False)
class PreparedSeats:
    """A group's seats, with each setting type's mean at every seat, ready for queries.

    Attributes
    ----------
    seats : SeatModel
    means : Mapping of str to tuple of (x, y)
        Per setting type of the group's items, its component mean at each seat.
    kernel : Mapping of str to (residuals, mate residuals)
        Per setting type, when the model's next object follows the setting kernel
        (``SeatModel.neighbour_bandwidth``): its training items' residuals, shape (n, 2), and their mates'
        residuals for every setting type of the model, shape (n, T, 2), NaN where none.
    shared : Mapping of str to (types, mate positions)
        Per shared type, when the model follows the setting kernel and the training rows are known
        (``points``): the other types, and for each training row of the shared type the position of its
        mate of each of them, shape (n, U, 2), NaN where none (:func:`shared_mates`).
    """

    seats: SeatModel
    means: Mapping[str, tuple[tuple[float, float], ...]]
    kernel: Mapping[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = field(
        default_factory=lambda: MappingProxyType({})
    )
    shared: Mapping[str, tuple[tuple[str, ...], npt.NDArray[np.float64]]] = field(
        default_factory=lambda: MappingProxyType({})
    )

    @classmethod
    def of(
        cls,
        seats: SeatModel,
        item_types: Sequence[str],
        points: Mapping[str, npt.NDArray[np.float64]] | None = None,
    ) -> PreparedSeats:
        """Prepare ``seats`` for the setting types among ``item_types``.

        With ``points`` (every type's training positions, shape (n, 2) each) and a model that follows the
        setting kernel, the shared types among ``item_types`` get their mates (:func:`shared_mates`).
        """
        means = {t: tuple(seats.mean(t, s) for s in range(seats.n_seats)) for t in item_types if t in seats.offsets}
        kernel: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}
        offsets = list(seats.offsets.values())
        if seats.neighbour_bandwidth is not None and all(o.residuals is not None for o in offsets):
            for t in means:
                own = seats.offsets[t]
                if own.residuals is None or own.mates is None:
                    continue
                mate_res = np.full((own.mates.shape[0], len(offsets), 2), np.nan)
                for u, other in enumerate(offsets):
                    have = own.mates[:, u] >= 0
                    if other.residuals is not None and have.any():
                        mate_res[have, u] = other.residuals[own.mates[have, u]]
                kernel[t] = (own.residuals, mate_res)
        shared: dict[str, tuple[tuple[str, ...], npt.NDArray[np.float64]]] = {}
        if seats.neighbour_bandwidth is not None and points is not None:
            for t in item_types:
                if t in means or t not in points or len(points[t]) == 0:
                    continue
                others = {u: points[u] for u in item_types if u != t and u in points}
                shared[t] = shared_mates(points[t], others)
        return cls(seats=seats, means=means, kernel=MappingProxyType(kernel), shared=MappingProxyType(shared))

    def is_setting(self, object_type: str) -> bool:
        """Whether ``object_type`` is one of the group's setting types."""
        return object_type in self.means


def _in(group: str) -> str:
    return f" in {group}" if group else ""


class SettingsAnswer(NamedTuple):
    """What :func:`settings_answer` chose: the step, the components (reweighted, shifted) and relations."""

    step: Step
    components: tuple[Component, ...]
    relations: tuple[Relation, ...]


def _shifted(c: Component, dx: float, dy: float, weight: float) -> Component:
    box = c.box
    return Component(
        c.index,
        (c.mean[0] + dx, c.mean[1] + dy),
        c.covariance,
        weight,
        Box(box.x + dx, box.y + dy, box.width, box.height),
        c.orientation,
    )


def settings_answer(
    prepared: PreparedSeats,
    object_type: str,
    components: Sequence[Component],
    placed: Sequence[PlacedInSeat],
    *,
    seat: int | None = None,
    equal_weights: bool = False,
    shift_prior: float | None = None,
    shift_reach: float | None = None,
    group: str = "",
) -> SettingsAnswer:
    """The answer for setting type ``object_type`` given the placed objects (see the module docstring).

    Parameters
    ----------
    prepared : PreparedSeats
        The group's seats.
    object_type : str
        A setting type of the group (VR name).
    components : sequence of Component
        The type's destination components, one per seat, in seat order.
    placed : sequence of PlacedInSeat
        The placed objects of known types, with their seats.
    seat : int, optional
        Answer for this seat only.
    equal_weights : bool
        Give the returned components equal weights.
    shift_prior : float, optional
        See :data:`SHIFT_PRIOR`; default the seat model's ``shift_prior``.
    shift_reach : float, optional
        See :data:`SHIFT_REACH`; ``math.inf`` weighs every placed item alike; default the seat model's.
    group : str
        The group's name (``kitchen/human/table/context``), for the "no free placement" message.

    Raises
    ------
    QueryError
        If ``seat`` is not a seat of the group.
    NoFreePlacementError
        If every seat (or the requested one) already has an ``object_type``.
    """
    n_seats = prepared.seats.n_seats
    shift_prior = prepared.seats.shift_prior if shift_prior is None else shift_prior
    shift_reach = prepared.seats.shift_reach if shift_reach is None else shift_reach
    if seat is not None and not (isinstance(seat, int) and not isinstance(seat, bool) and 0 <= seat < n_seats):
        raise QueryError(f"seat must be an integer in 0..{n_seats - 1} (the group has {n_seats} seats), got {seat!r}")
    started: dict[int, list[PlacedInSeat]] = {}
    occupied: set[int] = set()
    for p in placed:
        if p.seat < 0:
            continue
        started.setdefault(p.seat, []).append(p)
        if p.object_type == object_type:
            occupied.add(p.seat)
    open_started = sorted(s for s in started if s not in occupied and (seat is None or s == seat))
    if open_started:
        counts = {s: len(started[s]) + prepared.seats.seats[s].weight for s in open_started}
        total = sum(counts.values())
        chosen: list[Component] = []
        relations: list[Relation] = []
        kernel = prepared.kernel.get(object_type)
        bandwidth = prepared.seats.neighbour_bandwidth
        for s in open_started:
            if kernel is not None and bandwidth is not None:
                dx, dy = _kernel_shift(prepared, kernel, bandwidth, s, started[s])
                weight = 1.0 / len(open_started) if equal_weights else counts[s] / total
                chosen.append(_shifted(components[s], dx, dy, weight))
                relations.extend(Relation(t, s, object_type, s) for t in sorted({p.object_type for p in started[s]}))
                continue
            dx = dy = evidence = 0.0
            ox, oy = prepared.means[object_type][s]
            for p in started[s]:
                mx, my = prepared.means[p.object_type][s]
                w = (
                    1.0
                    if shift_reach == math.inf
                    else math.exp(-((mx - ox) ** 2 + (my - oy) ** 2) / (2 * shift_reach**2))
                )
                dx += w * (p.x - mx)
                dy += w * (p.y - my)
                evidence += w
            scale = 1.0 / (evidence + shift_prior)
            weight = 1.0 / len(open_started) if equal_weights else counts[s] / total
            chosen.append(_shifted(components[s], dx * scale, dy * scale, weight))
            relations.extend(Relation(t, s, object_type, s) for t in sorted({p.object_type for p in started[s]}))
        return SettingsAnswer(Step.RELATIONAL, tuple(chosen), tuple(relations))
    free = [s for s in range(n_seats) if s not in started and (seat is None or s == seat)]
    if not free:
        where = f"seat {seat}" if seat is not None else f"all {n_seats} seats"
        raise NoFreePlacementError(
            f"no free placement left for {object_type}{_in(group)}: {where} already "
            f"{'has' if seat is not None else 'have'} "
            f"a setting with {object_type}" + ("" if seat is not None else " or no place learned for it")
        )
    total = sum(components[s].weight for s in free)
    chosen = [
        _shifted(components[s], 0.0, 0.0, 1.0 / len(free) if equal_weights else components[s].weight / total)
        for s in free
    ]
    settings = [p for p in placed if p.seat >= 0]
    if not placed:
        step = Step.ALL
    elif settings and all(p.object_type == object_type for p in placed):
        step = Step.CUT
    elif not settings:
        step = Step.ALL
    else:
        step = Step.FALLBACK
    return SettingsAnswer(step, tuple(chosen), ())


def _kernel_shift(
    prepared: PreparedSeats,
    kernel: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]],
    bandwidth: float,
    seat: int,
    placed: Sequence[PlacedInSeat],
) -> tuple[float, float]:
    """The setting kernel's shift (:func:`~costmap_learning.model.seats.kernel_shift`) at ``seat``, rows' frame.

    Each placed item's residual is where it stands, in the seat's frame, less where its type goes there; of
    several placed items of one type, their mean residual counts.
    """
    seats = prepared.seats
    frame = seats.seats[seat]
    names = list(seats.offsets)
    sums: dict[int, list[float]] = {}
    for p in placed:
        forward, left = frame.to_seat(p.x, p.y)
        mean = seats.offsets[p.object_type].per_seat[seat]
        entry = sums.setdefault(names.index(p.object_type), [0.0, 0.0, 0.0])
        entry[0] += forward - float(mean[0])
        entry[1] += left - float(mean[1])
        entry[2] += 1.0
    columns = sorted(sums)
    residuals, mate_res = kernel
    query = np.array([[sums[u][0] / sums[u][2], sums[u][1] / sums[u][2]] for u in columns]).reshape(-1, 2)
    shift = kernel_shift(residuals, mate_res[:, columns], query, bandwidth, slope=seats.neighbour_slope)
    forward, left = (float(v) for v in shift)
    c, s = math.cos(frame.facing), math.sin(frame.facing)
    return forward * c - left * s, forward * s + left * c


SHARED_REACH = 0.25
"""Length scale, metres, over which placed objects draw a shared item's answer towards them."""

LOCAL_REACH = 0.1
"""Length scale, metres, of the demonstrations of a shared item that count as "beside" a placed object."""


def shared_mates(
    points: npt.NDArray[np.float64], others: Mapping[str, npt.NDArray[np.float64]], radius: float = NEIGHBOUR_RADIUS
) -> tuple[tuple[str, ...], npt.NDArray[np.float64]]:
    """The mates of a shared type's training rows: the nearest training row of every other type within ``radius``.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        The shared type's training positions.
    others : Mapping of str to ndarray of shape (m, 2)
        The other types' training positions.
    radius : float
        How far a mate may stand, metres (a place setting's extent, as the setting kernel's mates).

    Returns
    -------
    types : tuple of str
        The other types, sorted.
    mates : ndarray, shape (n, U, 2)
        Row ``g``'s mate of ``types[u]`` at ``mates[g, u]``; NaN where none stood within ``radius``.
    """
    types = tuple(sorted(others))
    mates = np.full((points.shape[0], len(types), 2), np.nan)
    blocks = [np.asarray(others[name], dtype=np.float64).reshape(-1, 2) for name in types]
    if points.shape[0] == 0 or not any(b.shape[0] for b in blocks):
        return types, mates
    every = np.concatenate(blocks)
    d2 = ((points[:, None, :] - every[None, :, :]) ** 2).sum(axis=2)  # (n, all other rows), one call
    rows = np.arange(points.shape[0])
    start = 0
    for u, block in enumerate(blocks):
        stop = start + block.shape[0]
        if stop > start:
            near = start + np.argmin(d2[:, start:stop], axis=1)
            found = d2[rows, near] <= radius * radius
            mates[found, u] = every[near[found]]
        start = stop
    return types, mates


@dataclass(frozen=True, eq=False)
class SharedRows:
    """A shared type's training rows, and their mates, prepared once for :func:`shared_answer`.

    A query then costs a few vector operations over the rows, with nothing rebuilt per call. Make it with
    :meth:`of`.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
        The training positions.
    labels : ndarray of int, shape (n,)
        The component each row belongs to.
    xs, ys : ndarray, shape (n,)
        The columns of ``points``, contiguous.
    size : int
        One more than the largest label (0 without rows).
    masks : tuple of ndarray of bool, shape (n,) each
        ``labels == j`` for ``j`` in ``range(size)``.
    types : tuple of str
        The mates' types (:func:`shared_mates`); empty without mates.
    index : Mapping of str to int
        The position of each of ``types``.
    mate_x, mate_y, missing : tuple of ndarray, shape (n,) each
        Per mate type: the x and y of each row's mate, and whether the row has none (its x or y is NaN).
    mate_pairs : tuple of tuple of (float, float) or None
        The same as plain floats, per mate type and row (None: no mate).
    mate_columns : tuple of (tuple of float, tuple of float, tuple of int)
        Per mate type, the mates' x and y as plain floats (NaN where a row has none) and the rows without a
        mate: what :func:`_shared_kernel_few` loops over for groups of few rows (:data:`FEW_ROWS`), where a
        loop over floats is cheaper than numpy's per-call cost.
    block_labels : ndarray of int, shape (3 n,)
        ``labels``, ``labels + size`` and ``labels + 2 size``: one ``bincount`` over them sums a weight
        vector times 1, x and y (:attr:`ones_xs_ys`) per component, each sum in row order, as three would.
    ones_xs_ys : ndarray, shape (3, n)
        Rows 1, ``xs`` and ``ys``.
    """

    points: npt.NDArray[np.float64]
    labels: npt.NDArray[np.int64]
    xs: npt.NDArray[np.float64]
    ys: npt.NDArray[np.float64]
    size: int
    masks: tuple[npt.NDArray[np.bool_], ...]
    types: tuple[str, ...] = ()
    index: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    mate_x: tuple[npt.NDArray[np.float64], ...] = ()
    mate_y: tuple[npt.NDArray[np.float64], ...] = ()
    missing: tuple[npt.NDArray[np.bool_], ...] = ()
    mate_pairs: tuple[tuple[tuple[float, float] | None, ...], ...] = ()
    mate_columns: tuple[tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...]], ...] = ()
    block_labels: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ones_xs_ys: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 0)))

    @classmethod
    def of(
        cls,
        points: npt.NDArray[np.float64],
        labels: npt.NDArray[np.int64],
        kernel: tuple[tuple[str, ...], npt.NDArray[np.float64]] | None = None,
    ) -> SharedRows:
        """Prepare the rows ``points`` (n, 2) with their ``labels`` (n,) and, if given, their mates (``kernel``).

        ``kernel`` is what :func:`shared_mates` returns for these rows: the mate types and the mates,
        shape (n, U, 2), NaN where a row has none.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        labels = np.asarray(labels)
        size = int(labels.max()) + 1 if len(labels) else 0
        masks = tuple(labels == j for j in range(size))
        xs, ys = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
        block_labels = np.concatenate([labels, labels + size, labels + 2 * size]).astype(np.int64)
        ones_xs_ys = np.stack([np.ones_like(xs), xs, ys])
        if kernel is None:
            return cls(points, labels, xs, ys, size, masks, block_labels=block_labels, ones_xs_ys=ones_xs_ys)
        types, mates = kernel
        mate_x = tuple(np.ascontiguousarray(mates[:, u, 0]) for u in range(len(types)))
        mate_y = tuple(np.ascontiguousarray(mates[:, u, 1]) for u in range(len(types)))
        missing = tuple(np.isnan(x) | np.isnan(y) for x, y in zip(mate_x, mate_y, strict=True))
        index = MappingProxyType({t: u for u, t in enumerate(types)})
        pairs = tuple(
            tuple(None if gone else (x, y) for x, y, gone in zip(mx.tolist(), my.tolist(), miss.tolist(), strict=True))
            for mx, my, miss in zip(mate_x, mate_y, missing, strict=True)
        )
        columns = tuple(
            (tuple(mx.tolist()), tuple(my.tolist()), tuple(np.flatnonzero(miss).tolist()))
            for mx, my, miss in zip(mate_x, mate_y, missing, strict=True)
        )
        return cls(
            points,
            labels,
            xs,
            ys,
            size,
            masks,
            tuple(types),
            index,
            mate_x,
            mate_y,
            missing,
            pairs,
            columns,
            block_labels,
            ones_xs_ys,
        )

    @property
    def has_mates(self) -> bool:
        """Whether the rows were prepared with their mates (the setting kernel)."""
        return bool(self.types)


_SEQUENTIAL_SUM = 8
"""numpy sums fewer than this many values along a contiguous axis one after the other (above, pairwise)."""

FEW_ROWS = 64
"""Up to this many training rows, :func:`_shared_kernel` loops over plain floats instead of calling numpy."""


def _shared_kernel(
    rows: SharedRows,
    placed: Sequence[PlacedInSeat],
    bandwidth: float,
    radius: float = NEIGHBOUR_RADIUS,
) -> npt.NDArray[np.float64] | None:
    """Weights (n,) of a shared type's training rows, by how alike their mates are to the placed objects.

    ``w_g = exp(-sum_u d_gu^2 / (2 h^2))`` over the placed types ``u`` the rows have mates of, ``d_gu`` the
    distance from row ``g``'s mate of type ``u`` to the nearest placed object of that type (``radius`` when
    ``g`` had none), scaled so the largest is 1. None when no placed type is one of the mates' types.

    Computed per placed type over the prepared columns; the sum over the types is taken in the order (and
    so with the rounding) of numpy's sum over a row of them, so the weights equal those of the one-array
    form bit for bit.
    """
    index = rows.index
    found = sorted([(index[p.object_type], p.x, p.y) for p in placed if p.object_type in index])
    if not found or rows.points.shape[0] == 0:
        return None
    r2 = radius * radius
    groups = len({f[0] for f in found})
    if rows.points.shape[0] <= FEW_ROWS and groups < _SEQUENTIAL_SUM:
        return _shared_kernel_few(rows, found, bandwidth, r2, distinct=groups == len(found))
    columns: list[npt.NDArray[np.float64]] = []
    i = 0
    while i < len(found):
        u = found[i][0]
        mx, my = rows.mate_x[u], rows.mate_y[u]
        nearest: npt.NDArray[np.float64] | None = None
        while i < len(found) and found[i][0] == u:
            dx = mx - found[i][1]
            dy = my - found[i][2]
            d2 = dx * dx + dy * dy
            nearest = d2 if nearest is None else np.minimum(nearest, d2)
            i += 1
        assert nearest is not None
        columns.append(np.where(rows.missing[u], r2, nearest))
    if len(columns) < _SEQUENTIAL_SUM:
        total = columns[0]
        for column in columns[1:]:
            total = total + column
    else:
        total = np.stack(columns, axis=1).sum(axis=1)
    logs = -total / (2.0 * bandwidth * bandwidth)
    return np.asarray(np.exp(logs - logs.max()), dtype=np.float64)


def _shared_kernel_few(
    rows: SharedRows,
    found: Sequence[tuple[int, float, float]],
    bandwidth: float,
    r2: float,
    *,
    distinct: bool | None = None,
) -> npt.NDArray[np.float64]:
    """:func:`_shared_kernel` in plain floats, for few rows and fewer than 8 placed types: the same operations
    in the same order (IEEE arithmetic gives the same bits), with only the final exp left to numpy.

    Each placed type's squared distances are taken over all rows (NaN for a row without a mate of that type,
    :attr:`SharedRows.mate_columns`), and those rows are then set as the one-array form has them (``r2``).
    When every placed type has one placed object (the usual request; ``distinct``, worked out when not
    given), up to three types are summed in one pass over the rows, left to right as the one-array form sums
    them.
    """
    columns = rows.mate_columns
    if distinct is None:
        distinct = len({f[0] for f in found}) == len(found)
    if distinct:
        totals = _distinct_totals(columns, found, r2)
    else:
        totals = _nearest_totals(columns, found, r2)
    scale = 2.0 * bandwidth * bandwidth
    # max(-t / scale) is -min(t) / scale: a division by a positive number, rounded, keeps the order.
    top = -min(totals) / scale
    weights: npt.NDArray[np.float64] = np.exp(np.array([-t / scale - top for t in totals], dtype=np.float64))
    return weights


_Columns = tuple[tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...]], ...]


def _nearest_totals(columns: _Columns, found: Sequence[tuple[int, float, float]], r2: float) -> list[float]:
    """Per row, the sum over the placed types of the squared distance from its mate to the nearest placed one."""
    totals: list[float] = []
    n = len(found)
    i = 0
    while i < n:
        u, px, py = found[i]
        xs, ys, gone = columns[u]
        i += 1
        if i < n and found[i][0] == u:  # several placed objects of this type: the nearest counts
            nearest = [(dx := x - px) * dx + (dy := y - py) * dy for x, y in zip(xs, ys, strict=True)]
            while i < n and found[i][0] == u:
                _, px, py = found[i]
                nearest = [
                    min(d, (dx := x - px) * dx + (dy := y - py) * dy) for d, x, y in zip(nearest, xs, ys, strict=True)
                ]
                i += 1
            for g in gone:
                nearest[g] = r2
            totals = nearest if not totals else [t + d for t, d in zip(totals, nearest, strict=True)]
        elif not totals:
            totals = [(dx := x - px) * dx + (dy := y - py) * dy for x, y in zip(xs, ys, strict=True)]
            for g in gone:
                totals[g] = r2
        else:
            summed = [t + ((dx := x - px) * dx + (dy := y - py) * dy) for t, x, y in zip(totals, xs, ys, strict=True)]
            for g in gone:
                summed[g] = totals[g] + r2
            totals = summed
    return totals


def _distinct_totals(columns: _Columns, found: Sequence[tuple[int, float, float]], r2: float) -> list[float]:
    """:func:`_nearest_totals` when each placed type has one placed object: up to three types a pass."""
    totals: list[float] | None = None
    for k in range(0, len(found), 3):
        chunk = found[k : k + 3]
        cols = [columns[u] for u, _, _ in chunk]
        if len(chunk) == 3:
            (_, ax, ay), (_, bx, by), (_, cx, cy) = chunk
            (x0, y0, _), (x1, y1, _), (x2, y2, _) = cols
            summed = (
                [
                    (dx := a - ax) * dx
                    + (dy := b - ay) * dy
                    + ((dx := c - bx) * dx + (dy := d - by) * dy)
                    + ((dx := e - cx) * dx + (dy := f - cy) * dy)
                    for a, b, c, d, e, f in zip(x0, y0, x1, y1, x2, y2, strict=True)
                ]
                if totals is None
                else [
                    t
                    + ((dx := a - ax) * dx + (dy := b - ay) * dy)
                    + ((dx := c - bx) * dx + (dy := d - by) * dy)
                    + ((dx := e - cx) * dx + (dy := f - cy) * dy)
                    for t, a, b, c, d, e, f in zip(totals, x0, y0, x1, y1, x2, y2, strict=True)
                ]
            )
        elif len(chunk) == 2:
            (_, ax, ay), (_, bx, by) = chunk
            (x0, y0, _), (x1, y1, _) = cols
            summed = (
                [
                    (dx := a - ax) * dx + (dy := b - ay) * dy + ((dx := c - bx) * dx + (dy := d - by) * dy)
                    for a, b, c, d in zip(x0, y0, x1, y1, strict=True)
                ]
                if totals is None
                else [
                    t + ((dx := a - ax) * dx + (dy := b - ay) * dy) + ((dx := c - bx) * dx + (dy := d - by) * dy)
                    for t, a, b, c, d in zip(totals, x0, y0, x1, y1, strict=True)
                ]
            )
        else:
            (_, ax, ay) = chunk[0]
            x0, y0, _ = cols[0]
            summed = (
                [(dx := a - ax) * dx + (dy := b - ay) * dy for a, b in zip(x0, y0, strict=True)]
                if totals is None
                else [t + ((dx := a - ax) * dx + (dy := b - ay) * dy) for t, a, b in zip(totals, x0, y0, strict=True)]
            )
        # Rows without a mate of a chunk's type are NaN here: redone one term at a time, with r2 for it.
        gone = {g for col in cols for g in col[2]}
        for g in gone:
            v = None if totals is None else totals[g]
            for (_, px, py), (xs, ys, missing) in zip(chunk, cols, strict=True):
                d = r2 if g in missing else (dx := xs[g] - px) * dx + (dy := ys[g] - py) * dy
                v = d if v is None else v + d
            assert v is not None
            summed[g] = v
        totals = summed
    assert totals is not None
    return totals


def shared_answer(
    object_type: str,
    components: Sequence[Component],
    occupied: set[int],
    placed: Sequence[PlacedInSeat],
    placed_components: Sequence[int],
    *,
    equal_weights: bool = False,
    reach: float = SHARED_REACH,
    points: npt.NDArray[np.float64] | None = None,
    labels: npt.NDArray[np.int64] | None = None,
    local_reach: float = LOCAL_REACH,
    kernel: tuple[tuple[str, ...], npt.NDArray[np.float64]] | None = None,
    bandwidth: float | None = None,
    rows: SharedRows | None = None,
    group: str = "",
) -> SettingsAnswer:
    """The answer for a shared type (cereal, milk, juice) of a group with seats, given placed objects.

    Shared items are placed relative to the settings in use, not per seat: every free component (none that a
    placed ``object_type`` falls into) is weighted by its fitted weight times how close it is to the placed
    objects of other types, ``sum_i exp(-|x_i - mean_j|^2 / (2 reach^2))``, so the highest-weight component
    is the one beside the objects already on the table (``Step.RELATIONAL``; the relations say which placed
    objects' components drew it). With no other placed object it is the cut (``Step.CUT``).

    Where a shared item stands depends on what it stands beside, so, given the training rows (``points`` and
    their components ``labels``), each returned component's mean moves towards the demonstrations of it
    that stood beside the placed objects: to their mean weighted by ``w_n = sum_i exp(-|x_i - p_n|^2 / (2
    local_reach^2))``, by the share ``W / (W + 1)`` with ``W = sum_n w_n`` (one pseudo-demonstration at the
    component's mean).

    When the group's next objects follow the setting kernel (its ``bandwidth`` h, chosen by the fit's inner
    cross-validation over the setting items) and the training rows' mates are known (``kernel``, from
    :func:`shared_mates`), the shared type follows the same kernel instead: each training row is weighted by
    how alike its mates are to the placed objects (:func:`_shared_kernel`), each free component moves to the
    weighted mean of its own rows, and it is weighted by their summed weight, so the highest-weight component
    is where the shared type stood beside layouts most like the one on the table.

    Parameters
    ----------
    object_type : str
    components : sequence of Component
        The type's destination components.
    occupied : set of int
        Components a placed ``object_type`` falls into.
    placed : sequence of PlacedInSeat
        Placed objects of known types other than ``object_type``.
    placed_components : sequence of int
        The component of its own type each of ``placed`` falls into.
    equal_weights : bool
    reach : float
        See :data:`SHARED_REACH`.
    points, labels : ndarray, optional
        The type's training positions (n, 2) and the component of each (n,).
    local_reach : float
        See :data:`LOCAL_REACH`.
    kernel : (types, mates), optional
        The rows' mates (:func:`shared_mates`).
    bandwidth : float, optional
        The group's setting-kernel bandwidth, metres; None when its inner CV chose the shift.
    rows : SharedRows, optional
        ``points``, ``labels`` and ``kernel`` prepared once (:meth:`SharedRows.of`), as the queries pass them;
        then those three are not read.
    group : str
        The group's name (``kitchen/human/table/context``), for the "no free placement" message.

    Raises
    ------
    NoFreePlacementError
        If every component is occupied.
    """
    if rows is None and points is not None and labels is not None:
        rows = SharedRows.of(points, labels, kernel)
    free = [j for j in range(len(components)) if j not in occupied]
    if not free:
        raise NoFreePlacementError(
            f"no free placement left for {object_type}{_in(group)}: all {len(components)} of its places are taken "
            "by placed objects of that type"
        )
    weights = None
    # Per free component (in the order of ``free``), how far its mean moves.
    moves: list[tuple[float, float]]
    if placed and rows is not None and rows.has_mates and bandwidth is not None:
        weights = _shared_kernel(rows, placed, bandwidth)
    if weights is not None and rows is not None:
        size = max(len(components), rows.size)
        if size == rows.size and len(rows.block_labels) == 3 * len(rows.labels):
            # One bincount of the weights times 1, x and y (w * 1 is w): the same sums, in the same row order.
            sums = np.bincount(rows.block_labels, (weights * rows.ones_xs_ys).ravel(), minlength=3 * size).tolist()
            evidence, sum_x, sum_y = sums[:size], sums[size : 2 * size], sums[2 * size :]
        else:
            evidence = np.bincount(rows.labels, weights, minlength=size).tolist()
            sum_x = np.bincount(rows.labels, weights * rows.xs, minlength=size).tolist()
            sum_y = np.bincount(rows.labels, weights * rows.ys, minlength=size).tolist()
        scores = []
        moves = []
        for j in free:
            c = components[j]
            mx, my = c.mean
            e = evidence[j]
            scores.append(e + 1e-12 * c.weight)
            moves.append((sum_x[j] / e - mx, sum_y[j] / e - my) if e > 0.0 else (0.0, 0.0))
        step = Step.RELATIONAL
    elif not placed:
        scores = [components[j].weight for j in free]
        moves = [(0.0, 0.0)] * len(free)
        step = Step.CUT
    else:
        scale = -0.5 / (reach * reach)
        scores = []
        for j in free:
            mx, my = components[j].mean
            near = sum(math.exp(scale * ((p.x - mx) ** 2 + (p.y - my) ** 2)) for p in placed)
            scores.append(components[j].weight * (near + 1e-12))
        moves = [(0.0, 0.0)] * len(free)
        step = Step.RELATIONAL
    total = sum(scores)
    if weights is None and placed and rows is not None and len(rows.points):
        points = rows.points
        xy = np.array([(p.x, p.y) for p in placed])
        d2 = ((points[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2)
        near_rows = np.exp(-0.5 * d2 / (local_reach * local_reach)).sum(axis=1)
        for i, j in enumerate(free):
            w = near_rows * (rows.masks[j] if j < rows.size else rows.labels == j)
            evidence = float(w.sum())
            if evidence > 1e-9:
                local = (w[:, None] * points).sum(axis=0) / evidence
                share = evidence / (evidence + 1.0)
                moves[i] = (
                    float(local[0] - components[j].mean[0]) * share,
                    float(local[1] - components[j].mean[1]) * share,
                )
    chosen_list = []
    for j, score, (dx, dy) in zip(free, scores, moves, strict=True):  # _shifted, inline: a query's few components
        c = components[j]
        box = c.box
        chosen_list.append(
            Component(
                c.index,
                (c.mean[0] + dx, c.mean[1] + dy),
                c.covariance,
                1.0 / len(free) if equal_weights else score / total,
                tuple.__new__(Box, (box.x + dx, box.y + dy, box.width, box.height)),
                c.orientation,
            )
        )
    chosen = tuple(chosen_list)
    relations: tuple[Relation, ...] = ()
    if placed:
        best = free[scores.index(max(scores))]  # the first of the highest
        # The distinct (type, component) pairs in order: the order of the relations, which share the rest.
        pairs = sorted({(p.object_type, c) for p, c in zip(placed, placed_components, strict=True)})
        relations = tuple([tuple.__new__(Relation, (t, c, object_type, best)) for t, c in pairs])
    return SettingsAnswer(step, chosen, relations)
