"""Answer the planner's questions from a fitted model (SPEC 4): symbolic locations and costmaps.

The costmap algorithm (SPEC 4.2) for a requested type o, given the placed objects:

1. nothing (usable) is placed → every destination component of o (``Step.ALL``);
2. every usable placed object is an o → *cut*: drop the components a placed o falls into (``Step.CUT``);
3. otherwise *relational*: the base types (the other placed types) are tried one at a time, in a fixed
   order: the type whose components lie nearest, on average, to the o components they relate to comes
   first (it is the most tightly coupled to o, e.g. bowls for spoons); ties go to the alphabetically first
   name. For a base type, every placed object of that type contributes the o component its own component
   relates to; the components a placed o falls into are dropped; the first base type that leaves any
   component gives the answer (``Step.RELATIONAL``);
4. otherwise the cut of step 2, counting only placed o (``Step.FALLBACK``);
5. nothing left → :class:`~costmap_learning.errors.NoFreePlacementError`.

A placed object *falls into* the component of its type's destination mixture that is most probable at its
position. Placed objects of a type the group does not know are ignored and listed in the answer.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from numbers import Real
from typing import Any, NamedTuple

import numpy as np

from costmap_learning.config import MAX_ABS_COORDINATE
from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import (
    NoFreePlacementError,
    QueryError,
    UnknownNameError,
    UnknownObjectTypeError,
    clip,
    did_you_mean,
)
from costmap_learning.geometry import TableFrame
from costmap_learning.model.records import CostmapParams, Group, Item, PlacementModel
from costmap_learning.objects import Footprint, ObjectCatalogue
from costmap_learning.query.answer import (
    Box,
    Component,
    CostmapAnswer,
    IgnoredObject,
    Orientation,
    Relation,
    Step,
)
from costmap_learning.query.footprints import (
    FootprintExclusion,
    PlacedFootprint,
    exclude_blocked,
    kept_components,
    may_stack,
    table_of_placements,
)
from costmap_learning.query.group_index import GroupNameIndex, LazyPrepared
from costmap_learning.query.settings import PlacedInSeat, PreparedSeats, SharedRows, settings_answer, shared_answer
from costmap_learning.query.vocabulary import Vocabulary

__all__ = ["MAX_ABS_COORDINATE", "URDF_LINKS", "PlacedObject", "Placements"]

_log = logging.getLogger(__name__)

_MEMO_NAME_CHARS = 256
"""Requests whose names are longer than this in total are answered without memoising the names."""

_MEMO_ENTRIES = 4096

_new = tuple.__new__
"""Makes a NamedTuple from the tuple of its fields, as its own ``__new__`` does, without that Python frame (the
hot path makes a dozen a query)."""

_UNRESOLVED = "\x00unresolved"
"""Marks a placed type not yet looked up in :attr:`Placements._type_memo` (no type has this name)."""

URDF_LINKS: Mapping[str, str] = {
    "SinkDrawerLeftTop": "sink_area_left_upper_drawer_main",
    "SinkDrawerLeftMiddle": "sink_area_left_bottom_drawer_main",
    "IslandDrawerBottomLeft": "kitchen_island_left_lower_drawer_main",
    "IslandDrawerBottomMiddle": "kitchen_island_middle_lower_drawer_main",
    "OvenDrawerRight": "oven_area_area_right_drawer_main",
    "FridgeDoorBottomShelf": "iai_fridge_main",
    "FridgeGlassShelf": "iai_fridge_main",
}
"""CRAM's map from OWL furniture names to URDF links of the IAI kitchen (SPEC 2.2)."""


class _Parts(NamedTuple):
    """An answer's parts before it is made: :meth:`Placements._placed_answer` gives them to ``costmap``."""

    step: Step
    components: tuple[Component, ...]
    relations: tuple[Relation, ...]
    ignored: tuple[IgnoredObject, ...]


class PlacedObject(NamedTuple):
    """An object already on the table: its type as the request named it, and its position (data frame)."""

    object_type: str
    x: float
    y: float


def components_of(params: CostmapParams) -> tuple[Component, ...]:
    """The components of a fitted costmap, with their fitted weights and 3-sigma boxes."""
    out = []
    for j in range(params.n_components):
        mx, my = (float(v) for v in params.means[j])
        cov = params.covariances[j]
        half_w = 3.0 * math.sqrt(float(cov[0, 0]))
        half_h = 3.0 * math.sqrt(float(cov[1, 1]))
        out.append(
            Component(
                index=j,
                mean=(mx, my),
                covariance=((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))),
                weight=float(params.weights[j]),
                box=Box(mx - half_w, my - half_h, 2.0 * half_w, 2.0 * half_h),
                orientation=Orientation(float(params.orientation_means[j]), float(params.orientation_variances[j])),
            )
        )
    return tuple(out)


def log_density_terms(params: CostmapParams) -> tuple[tuple[float, float, float, float, float, float], ...]:
    """Per component (mean x, mean y, inverse-covariance a, b, c, log(weight) - log normaliser).

    The log posterior of component j at (x, y), up to a constant, is
    ``const_j - 0.5 * (a dx^2 + 2 b dx dy + c dy^2)`` with ``(dx, dy) = (x, y) - mean_j``.
    """
    terms = []
    for j in range(params.n_components):
        cov = params.covariances[j]
        inv = np.linalg.inv(cov)
        const = math.log(max(float(params.weights[j]), 1e-300)) - 0.5 * math.log(float(np.linalg.det(cov)))
        terms.append(
            (
                float(params.means[j, 0]),
                float(params.means[j, 1]),
                float(inv[0, 0]),
                float(0.5 * (inv[0, 1] + inv[1, 0])),
                float(inv[1, 1]),
                const,
            )
        )
    return tuple(terms)


def most_probable_component(
    terms: Sequence[tuple[float, float, float, float, float, float]], x: float, y: float
) -> int:
    """The index of the component with the highest posterior at (x, y); ties go to the lower index.

    Far from every component (beyond about 1e100 m) the squared distances would overflow to infinity and
    every score would tie; there the scores are compared divided by the squared scale of the point, which
    keeps their order.
    """
    scale = max(abs(x), abs(y))
    if scale > 1e100:
        return _most_probable_far(terms, x / scale, y / scale, scale)
    best, best_score = 0, -math.inf
    for j, (mx, my, a, b, c, const) in enumerate(terms):
        dx, dy = x - mx, y - my
        score = const - 0.5 * (a * dx * dx + 2.0 * b * dx * dy + c * dy * dy)
        if score > best_score:
            best, best_score = j, score
    return best


def _most_probable_far(
    terms: Sequence[tuple[float, float, float, float, float, float]], u: float, v: float, scale: float
) -> int:
    """:func:`most_probable_component` at ``(u, v) * scale``, with every score divided by ``scale**2``."""
    best, best_score = 0, -math.inf
    for j, (mx, my, a, b, c, const) in enumerate(terms):
        du, dv = u - mx / scale, v - my / scale
        score = const / scale / scale - 0.5 * (a * du * du + 2.0 * b * du * dv + c * dv * dv)
        if score > best_score:
            best, best_score = j, score
    return best


@dataclass(frozen=True, eq=False)
class _PreparedItem:
    item: Item
    destination: tuple[Component, ...]
    storage: tuple[Component, ...]
    terms: tuple[tuple[float, float, float, float, float, float], ...]
    storage_names: frozenset[str]
    yaws: tuple[float, ...] = ()
    """The destination components' orientation means."""


@dataclass(frozen=True, eq=False)
class _PreparedGroup:
    group: Group
    items: Mapping[str, _PreparedItem]
    known: Mapping[str, str]
    base_order: Mapping[str, tuple[str, ...]]
    seats: PreparedSeats | None = None
    shared_rows: Mapping[str, SharedRows] = field(default_factory=dict)
    """Per shared type of a group with seats, its training rows and their mates, for :func:`shared_answer`."""
    name: str = ""
    """``kitchen/human/table/context``, for messages."""


def _storage_names(location: str) -> frozenset[str]:
    prefix = location.split("_", 1)[0]
    names = {location, prefix}
    if prefix in URDF_LINKS:
        names.add(URDF_LINKS[prefix])
    return frozenset(n.casefold() for n in names)


def _prepare(group: Group) -> _PreparedGroup:
    items = {
        t: _PreparedItem(
            item=it,
            destination=components_of(it.destination),
            storage=components_of(it.storage),
            terms=log_density_terms(it.destination),
            storage_names=_storage_names(it.storage_location),
            yaws=tuple(float(v) for v in it.destination.orientation_means),
        )
        for t, it in group.items.items()
    }
    base_order: dict[str, tuple[str, ...]] = {}
    for o in group.items:
        spread = {}
        for t in group.items:
            if t == o:
                continue
            links = np.asarray(group.relations[(t, o)], dtype=np.intp)
            # The mean distance from each component of t to the component of o it links to.
            d = group.items[t].destination.means[: len(links)] - group.items[o].destination.means[links]
            spread[t] = float(np.sqrt((d * d).sum(axis=1)).mean())
        base_order[o] = tuple(sorted(spread, key=lambda t: (spread[t], t)))
    points = {t: it.destination.points for t, it in group.items.items()}
    seats = None if group.seats is None else PreparedSeats.of(group.seats, list(group.items), points)
    shared_rows = {}
    if seats is not None:
        for t, it in group.items.items():
            if not seats.is_setting(t):
                shared_rows[t] = SharedRows.of(it.destination.points, it.destination.labels, seats.shared.get(t))
    known = {t.casefold(): t for t in group.items}
    return _PreparedGroup(group, items, known, base_order, seats, shared_rows, "/".join(group.key))


_LEVELS = ("kitchen", "human", "table", "context")


def _unknown_name(name: str, members: Sequence[str], level: str) -> str:
    """The message for a name that matches no member: the known ones, and the nearest as "did you mean"."""
    return f"unknown {level} {clip(name)}: the model's {level}s are {list(members)}{did_you_mean(name, members)}"


def _level(name: str, members: Iterable[str], level: str, lenient: bool) -> tuple[str, bool]:
    """The member ``name`` means at one level, and whether it was an unknown name taken leniently.

    An empty name means the only member; a non-empty name must match a member (case-insensitively), unless
    ``lenient`` and the level has one member, which is then taken.
    """
    members = sorted(set(members))
    folded = name.casefold()
    for m in members:
        if m.casefold() == folded:
            return m, False
    if not name:
        if len(members) == 1:
            return members[0], False
        raise UnknownNameError(f"no {level} given; the model has several, choose one of {members}")
    if lenient and len(members) == 1:
        return members[0], True
    raise UnknownNameError(_unknown_name(name, members, level))


def _text(value: Any, what: str) -> str:
    if value is None:
        return ""
    if not isinstance(value, str):
        raise QueryError(f"{what} must be a string, got {type(value).__name__} {clip(value)}")
    return value.strip()


def _coordinate(value: Any, i: int, otype: str, axis: str, bound: float) -> float:
    kind = type(value)
    if kind is not float and kind is not int and (isinstance(value, bool) or not isinstance(value, Real)):
        raise QueryError(
            f"placed[{i}] ({clip(otype)}) {axis} must be a number (metres in the data's frame), got {clip(value)}"
        )
    f = float(value)
    if not math.isfinite(f):
        raise QueryError(
            f"placed[{i}] ({clip(otype)}) {axis} must be a finite number (metres in the data's frame), got {f}"
        )
    if abs(f) > bound:
        raise QueryError(
            f"placed[{i}] ({clip(otype)}) {axis} = {f:g} m is not a physical position: expected metres in the "
            f"data's frame, at most {bound:g} in absolute value"
        )
    return f


def parse_placed(
    placed: Iterable[Any] | None, *, max_abs_coordinate: float = MAX_ABS_COORDINATE
) -> tuple[PlacedObject, ...]:
    """Validate placed objects given as ``(type, x, y)`` sequences or :class:`PlacedObject`.

    Parameters
    ----------
    placed : iterable of (type, x, y), optional
    max_abs_coordinate : float
        Coordinates beyond this absolute value, in metres, are refused as not physical.

    Raises
    ------
    QueryError
        If an entry is not a (type, x, y) triple, the type is not a non-empty string, or a coordinate is
        not a finite number within ``max_abs_coordinate``.
    """
    if placed is None:
        return ()
    if isinstance(placed, (str, bytes)) or not isinstance(placed, Iterable):
        raise QueryError(f"placed must be a list of (type, x, y), got {type(placed).__name__}")
    out = []
    low, high = -max_abs_coordinate, max_abs_coordinate
    for i, entry in enumerate(placed):
        # Plain tuples and lists, the usual case, skip the slower abstract-base-class checks.
        kind = type(entry)
        if kind is tuple and len(entry) == 3:
            otype, x, y = entry
            # The usual request: a clean name and two floats in range (NaN fails the comparisons).
            if type(otype) is str and type(x) is float and type(y) is float and low <= x <= high and low <= y <= high:
                stripped = otype.strip()
                if stripped:
                    out.append(_new(PlacedObject, (stripped, x, y)))
                    continue
        if not (kind is tuple or kind is list or kind is PlacedObject) and (
            isinstance(entry, (str, bytes)) or not isinstance(entry, Sequence)
        ):
            raise QueryError(f"placed[{i}] must be a (type, x, y) triple, got {clip(entry)}")
        if len(entry) != 3:
            raise QueryError(f"placed[{i}] must be a (type, x, y) triple, got {clip(entry)}")
        otype = entry[0]
        if type(otype) is not str:
            otype = _text(otype, f"placed[{i}] type")
        otype = otype.strip()
        if not otype:
            raise QueryError(f"placed[{i}] has an empty type; expected an object type such as BOWL")
        x = _coordinate(entry[1], i, otype, "x", max_abs_coordinate)
        out.append(PlacedObject(otype, x, _coordinate(entry[2], i, otype, "y", max_abs_coordinate)))
    return tuple(out)


def placed_from_arrays(types: Sequence[Any], xs: Sequence[Any], ys: Sequence[Any]) -> list[tuple[Any, Any, Any]]:
    """Placed objects given as three parallel arrays (the ROS request's layout) as (type, x, y) triples.

    Raises
    ------
    QueryError
        When the arrays do not have one entry per placed object each. (The original treated untyped points
        as the requested type.)
    """
    if not len(types) == len(xs) == len(ys):
        raise QueryError(
            "placed_object_types, placed_x_object_positions and placed_y_object_positions must hold one "
            f"entry per placed object, got {len(types)}, {len(xs)} and {len(ys)} entries; send three arrays "
            "of equal length"
        )
    return list(zip(types, xs, ys, strict=True))


class Placements:
    """The query API over a fitted :class:`PlacementModel`.

    Parameters
    ----------
    model : PlacementModel
    vocabulary : Vocabulary, optional
        Planner-to-VR type mapping; the SPEC 2.2 default when omitted.
    lenient_names : bool
        A non-empty kitchen, human, table or context that matches no member is an
        :class:`~costmap_learning.errors.UnknownNameError` (a typo must not silently give another person's
        costmap). With ``lenient_names``, at a level with a single member, that member is taken instead and
        one warning per distinct unknown name is logged; for planners that hard-code names.
    max_abs_coordinate : float
        Placed objects beyond this absolute coordinate, in metres, are refused as not physical.
    footprints : bool
        Leave out poses where the object's footprint would overlap a placed object's or hang off the table
        (:mod:`costmap_learning.query.footprints`): in rasters and samples, and as dropped components. Off
        gives the seed behaviour.
    catalogue : ObjectCatalogue, optional
        The footprints; the default catalogue when omitted.
    tables : mapping of str to TableFrame, optional
        The tables by the name the groups carry (the ``table_name`` level), in the model's frame. A group
        whose table is not given uses the rectangle that holds
        every demonstrated object's footprint (:func:`~costmap_learning.query.footprints.table_of_placements`).

    Notes
    -----
    Everything a query needs is precomputed here, so a query touches no file and fits nothing. The model
    and the prepared parameters never change after construction. The only mutable state is bounded memo
    dicts of pure results (group names, reweighted components, the component a placed object falls into,
    whole answers given placed objects) and the set of unknown names already warned about; their
    single-key reads and writes are atomic in CPython, so instances are safe to share between threads.
    Only short names are memoised, so distinct long names sent by a client do not accumulate.
    """

    def __init__(
        self,
        model: PlacementModel,
        vocabulary: Vocabulary | None = None,
        *,
        lenient_names: bool = False,
        max_abs_coordinate: float = MAX_ABS_COORDINATE,
        footprints: bool = True,
        catalogue: ObjectCatalogue | None = None,
        tables: Mapping[str, TableFrame] | None = None,
    ) -> None:
        bound = max_abs_coordinate
        if not (isinstance(bound, Real) and not isinstance(bound, bool) and 0 < bound < math.inf):
            raise QueryError(f"max_abs_coordinate must be a positive finite number of metres, got {bound!r}")
        self.model: PlacementModel = model
        self.vocabulary: Vocabulary = vocabulary or Vocabulary()
        self.lenient_names: bool = bool(lenient_names)
        self.max_abs_coordinate: float = float(max_abs_coordinate)
        self._warned: set[tuple[str, str]] = set()
        # Groups are prepared on first use, and names resolved through an index of the keys: a model of
        # thousands of (lazily decoded) groups is ready at once, and a query pays for its own group only.
        self._groups: Mapping[GroupKey, _PreparedGroup] = LazyPrepared(model.groups, _prepare)
        self._names: GroupNameIndex = GroupNameIndex(model.groups)
        self._resolved: dict[tuple[str, str, str, str], GroupKey] = {}
        # Keyed by the id of a prepared component tuple, which lives as long as this object.
        self._reweighted_memo: dict[tuple[int, tuple[int, ...], bool], tuple[Component, ...]] = {}
        self._falls_memo: dict[tuple[GroupKey, str, float, float], tuple[str | None, int]] = {}
        # (group, requested type as sent) -> its prepared item; (group, placed type as sent) -> its VR type in
        # the group, None if unknown.
        self._target_memo: dict[tuple[GroupKey, str], _PreparedItem] = {}
        self._type_memo: dict[tuple[GroupKey, str], str | None] = {}
        self._answer_memo: dict[tuple[GroupKey, str, tuple[PlacedObject, ...], bool, int | None], CostmapAnswer] = {}
        self.footprints: bool = bool(footprints)
        self.catalogue: ObjectCatalogue = catalogue or ObjectCatalogue()
        self.tables: Mapping[str, TableFrame] = dict(tables or {})
        self._table_memo: dict[GroupKey, TableFrame] = {}
        self._exclusion_memo: dict[tuple[GroupKey, str], FootprintExclusion] = {}
        # (requested VR type, placed type) -> the placed one's VR type, footprint and whether the requested may
        # rest on it or under it: the catalogue is fixed, and a planner places the same types again and again.
        self._footprint_memo: dict[tuple[str, str], tuple[str, Footprint | None, bool]] = {}

    # -- resolution -------------------------------------------------------------------------------------

    def resolve_group(self, *, kitchen: str = "", human: str = "", table: str = "", context: str = "") -> GroupKey:
        """The group a request means, with SPEC 4.2's one-member defaults.

        An empty name picks the only member of its level. A non-empty name must match a member
        (case-insensitively), unless the instance is ``lenient_names`` and the level has one member.

        Raises
        ------
        UnknownNameError
            When a non-empty name matches no member (the message lists the known names and the nearest
            one), or a name is empty at a level with several members.
        QueryError
            When a name is not a string.
        """
        raw = (kitchen, human, table, context)
        plain = type(kitchen) is str and type(human) is str and type(table) is str and type(context) is str
        if plain:  # the usual request: answered from the memo, unvalidated
            hit = self._resolved.get(raw)
            if hit is not None:
                return hit
        asked = (
            _text(kitchen, "kitchen"),
            _text(human, "human"),
            _text(table, "table"),
            _text(context, "context"),
        )
        hit = self._resolved.get(asked)
        if hit is None:
            hit = self._resolve(asked)
        if sum(len(v) for v in asked) <= _MEMO_NAME_CHARS and len(self._resolved) < _MEMO_ENTRIES:
            self._resolved[asked] = hit
            if plain and sum(len(v) for v in raw) <= _MEMO_NAME_CHARS:
                self._resolved[raw] = hit
        return hit

    def _resolve(self, asked: Sequence[str]) -> GroupKey:
        hit = self._names.exact(asked)
        if hit is not None:
            return hit
        chosen: list[str] = []
        for name, label in zip(asked, _LEVELS, strict=True):
            node = self._names.node(chosen)
            value = node.folded.get(name.casefold()) if name else None
            if value is None:
                value, lenient = _level(name, node.members, label, self.lenient_names)
                if lenient:
                    self._warn_unknown(label, name, value)
            chosen.append(value)
        return (chosen[0], chosen[1], chosen[2], chosen[3])

    def _warn_unknown(self, level: str, name: str, taken: str) -> None:
        """Log once per distinct unknown name that lenient resolution replaced by the only member."""
        seen = (level, name if len(name) <= _MEMO_NAME_CHARS else clip(name))
        if seen in self._warned:
            return
        if len(self._warned) < _MEMO_ENTRIES:
            self._warned.add(seen)
        _log.warning("unknown %s %s taken as the only %s %r (lenient names)", level, clip(name), level, taken)

    def matching_groups(
        self, *, kitchen: str = "", human: str = "", table: str = "", context: str = ""
    ) -> list[GroupKey]:
        """Every group whose names match the given ones (empty names match all).

        When nothing matches, the names are resolved as a query would (one-member defaults), which raises
        :class:`UnknownNameError` for an unknown name at a level with several members.
        """
        asked = [
            _text(v, n) for v, n in ((kitchen, "kitchen"), (human, "human"), (table, "table"), (context, "context"))
        ]
        keys = [
            k
            for k in self._groups
            if all(not name or name.casefold() == k[i].casefold() for i, name in enumerate(asked))
        ]
        return keys or [self.resolve_group(kitchen=kitchen, human=human, table=table, context=context)]

    def resolve_item(self, key: GroupKey, object_type: str) -> Item:
        """The fitted item that ``object_type`` means in group ``key``, resolved as in any query.

        Parameters
        ----------
        key : GroupKey
            A group of the model, as :meth:`resolve_group` returns it.
        object_type : str
            Planner or VR type.

        Returns
        -------
        Item

        Raises
        ------
        UnknownObjectTypeError
            If the group has no such type; the message lists the known ones.
        QueryError
            If ``object_type`` is not a string.
        """
        return self._item(self._groups[key], object_type).item

    def _falls_into(self, key: GroupKey, group: _PreparedGroup, p: PlacedObject) -> tuple[str | None, int]:
        """The VR type of a placed object (None if unknown) and the component it falls into; memoised.

        A planner setting a table sends every object placed so far with each request, so the same placed
        objects come back again and again.
        """
        memo_key = (key, p.object_type, p.x, p.y)
        hit = self._falls_memo.get(memo_key)
        if hit is not None:
            return hit
        name = p.object_type
        type_key = (key, name)
        t = self._type_memo.get(type_key, _UNRESOLVED)
        if t is _UNRESOLVED:
            t = self.vocabulary.resolve(name, group.known)
            if len(name) <= _MEMO_NAME_CHARS and len(self._type_memo) < _MEMO_ENTRIES:
                self._type_memo[type_key] = t
        result = (t, -1) if t is None else (t, most_probable_component(group.items[t].terms, p.x, p.y))
        if len(name) > _MEMO_NAME_CHARS:
            return result
        if len(self._falls_memo) >= 65536:
            self._falls_memo.clear()
        self._falls_memo[memo_key] = result
        return result

    def _falls_all(
        self, key: GroupKey, group: _PreparedGroup, objects: tuple[PlacedObject, ...]
    ) -> list[tuple[str | None, int]]:
        """:meth:`_falls_into` of each of ``objects``: a memo hit costs a look-up, a known type one scoring."""
        memo = self._falls_memo
        types = self._type_memo
        items = group.items
        out = []
        for p in objects:
            name = p.object_type
            memo_key = (key, name, p.x, p.y)
            hit = memo.get(memo_key)
            if hit is None:
                t = types.get((key, name), _UNRESOLVED)
                if t is _UNRESOLVED or t is None or len(name) > _MEMO_NAME_CHARS or len(memo) >= 65536:
                    hit = self._falls_into(key, group, p)  # resolve the name, or clear a full memo, there
                else:
                    x, y = p.x, p.y
                    if abs(x) > 1e100 or abs(y) > 1e100:
                        hit = (t, most_probable_component(items[t].terms, x, y))
                    else:  # most_probable_component, inline
                        best, best_score = 0, -math.inf
                        for k, (mx, my, a, b, c, const) in enumerate(items[t].terms):
                            dx, dy = x - mx, y - my
                            score = const - 0.5 * (a * dx * dx + 2.0 * b * dx * dy + c * dy * dy)
                            if score > best_score:
                                best, best_score = k, score
                        hit = (t, best)
                    memo[memo_key] = hit
            out.append(hit)
        return out

    def _reweighted(
        self, components: tuple[Component, ...], chosen: tuple[int, ...], equal_weights: bool
    ) -> tuple[Component, ...]:
        """The chosen components with weights renormalised over them (or equal); memoised, as they are pure."""
        memo_key = (id(components), chosen, equal_weights)
        hit = self._reweighted_memo.get(memo_key)
        if hit is not None:
            return hit
        picked = [components[j] for j in chosen]
        if equal_weights:
            weights = [1.0 / len(picked)] * len(picked)
        else:
            total = sum(c.weight for c in picked)
            weights = [c.weight / total for c in picked]
        out = tuple(
            Component(c.index, c.mean, c.covariance, w, c.box, c.orientation)
            for c, w in zip(picked, weights, strict=True)
        )
        if len(self._reweighted_memo) < 65536:
            self._reweighted_memo[memo_key] = out
        return out

    def component_of(
        self,
        object_type: str,
        x: float,
        y: float,
        *,
        kitchen: str = "",
        human: str = "",
        table: str = "",
        context: str = "",
    ) -> int:
        """The destination component of ``object_type`` that an object at (x, y) falls into (SPEC 4.2)."""
        group = self._groups[self.resolve_group(kitchen=kitchen, human=human, table=table, context=context)]
        placed = parse_placed([(object_type, x, y)], max_abs_coordinate=self.max_abs_coordinate)[0]
        return most_probable_component(self._item(group, object_type).terms, placed.x, placed.y)

    def _item(self, group: _PreparedGroup, object_type: Any) -> _PreparedItem:
        name = _text(object_type, "object_type")
        resolved = self.vocabulary.resolve(name, group.known) if name else None
        if resolved is None:
            known = sorted(group.items)
            planner = self.vocabulary.planner_types(known)
            raise UnknownObjectTypeError(
                f"unknown object type {clip(name)} in {'/'.join(group.group.key)}; known are {planner} "
                f"(planner vocabulary) and {known} (VR vocabulary){did_you_mean(name, [*planner, *known])}"
            )
        return group.items[resolved]

    # -- queries ----------------------------------------------------------------------------------------

    def symbolic_location(
        self,
        object_type: str,
        *,
        context: str = "",
        human: str = "",
        kitchen: str = "",
        table: str = "",
        storage: bool = False,
    ) -> str:
        """The item's symbolic storage location (``storage=True``) or its destination (SPEC 4.1)."""
        group = self._groups[self.resolve_group(kitchen=kitchen, human=human, table=table, context=context)]
        item = self._item(group, object_type).item
        return item.storage_location if storage else item.destination_location

    def costmap(
        self,
        object_type: str,
        *,
        context: str = "",
        human: str = "",
        kitchen: str = "",
        table: str = "",
        location: str | None = None,
        placed: Iterable[Any] | None = None,
        equal_weights: bool = False,
        seat: int | None = None,
    ) -> CostmapAnswer:
        """A costmap for ``object_type`` given the objects already ``placed`` (SPEC 4.2).

        Parameters
        ----------
        object_type : str
            Planner or VR type.
        context, human, kitchen, table : str
            The group; an empty name resolves to the only member of a one-member level (see
            :meth:`resolve_group`).
        location : str, optional
            When it names the item's storage location (full OWL name, its prefix before ``_``, or CRAM's URDF
            link), the storage costmap is returned and ``placed`` plays no part.
        placed : iterable of (type, x, y)
            Objects already placed, in the data's frame.
        equal_weights : bool
            Give every returned component the same weight instead of the renormalised fitted ones.
        seat : int, optional
            With a model fitted by ``place_settings``: answer a setting type for this seat only (see
            :mod:`costmap_learning.query.settings`); shared types are placed relative to the table, so it
            plays no part for them. A model without seats refuses it.

        Raises
        ------
        UnknownObjectTypeError, UnknownNameError, QueryError, NoFreePlacementError
        """
        key = self.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
        group = self._groups[key]
        target = self._target_memo.get((key, object_type)) if type(object_type) is str else None
        if target is None:
            target = self._item(group, object_type)
            if type(object_type) is str and len(object_type) <= _MEMO_NAME_CHARS:
                if len(self._target_memo) >= _MEMO_ENTRIES:
                    self._target_memo.clear()
                self._target_memo[(key, object_type)] = target
        o = target.item.object_type
        objects = parse_placed(placed, max_abs_coordinate=self.max_abs_coordinate)
        loc = "" if location is None else _text(location, "location")
        if loc and loc.casefold() in target.storage_names:
            return self._answer(o, key, Step.STORAGE, target.storage, range(len(target.storage)), equal_weights, (), ())

        if seat is not None:
            if group.seats is None:
                raise QueryError(
                    f"a seat was asked for, but {'/'.join(key)} has no seats: fit the model with method "
                    "place_settings (config [fit] method, --method), or leave the seat out"
                )
            if not group.seats.is_setting(o):
                seat = None
        if not objects and seat is None:
            n = len(target.destination)
            answer = self._answer(o, key, Step.ALL, target.destination, range(n), equal_weights, (), ())
            return self._with_footprints(key, group, answer, objects) if self.footprints else answer
        # A planner setting a table asks the same question again and again (after a failed grasp or
        # placement, or from several of its components), so whole answers are memoised too.
        memo_key = (key, o, objects, bool(equal_weights), seat)
        hit = self._answer_memo.get(memo_key)
        if hit is not None:
            return hit
        falls = self._falls_all(key, group, objects)
        parts = self._placed_answer(key, group, target, objects, falls, equal_weights, seat)
        step, components, relations, ignored = parts
        if self.footprints:
            # The exclusion's kept components straight into the one answer (exclude_blocked's work, one answer made).
            exclusion = self._exclusion(key, group, o, objects, falls)
            kept, dropped = kept_components(o, key, components, (), exclusion)
            answer = CostmapAnswer(o, key, step, kept, relations, ignored, self.model.version, dropped, exclusion)
        else:
            answer = CostmapAnswer(o, key, step, components, relations, ignored, self.model.version)
        names = 0
        for p in objects:
            names += len(p.object_type)
        if names <= _MEMO_NAME_CHARS:
            if len(self._answer_memo) >= _MEMO_ENTRIES:
                self._answer_memo.clear()
            self._answer_memo[memo_key] = answer
        return answer

    def table_of(self, key: GroupKey) -> TableFrame:
        """The table a group's objects must stay on: ``tables[key's table]``, else its destinations' rectangle."""
        hit = self._table_memo.get(key)
        if hit is None:
            hit = self.tables.get(key[2])
            if hit is None:
                group = self.model.groups[key]
                hit = table_of_placements(
                    key[2],
                    [
                        (self.catalogue.get(t).footprint, it.destination.points, it.destination.yaws)
                        for t, it in group.items.items()
                    ],
                )
            self._table_memo[key] = hit
        return hit

    def _with_footprints(
        self,
        key: GroupKey,
        group: _PreparedGroup,
        answer: CostmapAnswer,
        objects: tuple[PlacedObject, ...],
        falls: Sequence[tuple[str | None, int]] = (),
    ) -> CostmapAnswer:
        """``answer`` with the footprint exclusion of its placed objects; blocked components dropped.

        ``falls`` holds :meth:`_falls_into` of each of ``objects``, when the caller has it already.
        """
        o = answer.object_type
        if not objects:
            exclusion = self._exclusion_memo.get((key, o))
            if exclusion is None:
                exclusion = FootprintExclusion(o, self.catalogue.get(o).footprint, (), self.table_of(key))
                if len(self._exclusion_memo) < _MEMO_ENTRIES:
                    self._exclusion_memo[(key, o)] = exclusion
            return exclude_blocked(answer, exclusion, drop=False)
        return exclude_blocked(answer, self._exclusion(key, group, o, objects, falls))

    def _exclusion(
        self,
        key: GroupKey,
        group: _PreparedGroup,
        o: str,
        objects: tuple[PlacedObject, ...],
        falls: Sequence[tuple[str | None, int]] = (),
    ) -> FootprintExclusion:
        """The footprint exclusion of an answer for ``o`` given the (non-empty) placed ``objects``.

        ``falls`` holds :meth:`_falls_into` of each of ``objects``, when the caller has it already.
        """
        placed = []
        info = self.catalogue.get(o)
        memo = self._footprint_memo
        if len(falls) != len(objects):
            falls = [self._falls_into(key, group, p) for p in objects]
        for p, (t, j) in zip(objects, falls, strict=True):
            yaw = group.items[t].yaws[j] if t is not None else 0.0
            name = t or p.object_type
            known = memo.get((o, name))
            if known is None:
                other = self.catalogue.get(name)
                known = (other.object_type, other.footprint, may_stack(info, other))
                if len(memo) < _MEMO_ENTRIES and len(name) <= _MEMO_NAME_CHARS:
                    memo[(o, name)] = known
            placed.append(_new(PlacedFootprint, (known[0], known[1], p.x, p.y, yaw, known[2])))
        return FootprintExclusion(o, info.footprint, tuple(placed), self.table_of(key))

    def _placed_answer(
        self,
        key: GroupKey,
        group: _PreparedGroup,
        target: _PreparedItem,
        objects: tuple[PlacedObject, ...],
        falls: Sequence[tuple[str | None, int]],
        equal_weights: bool,
        seat: int | None = None,
    ) -> _Parts:
        """Steps 1 to 5 of SPEC 4.2 for ``target`` given the (validated, non-empty) placed ``objects``.

        ``falls`` holds :meth:`_falls_into` of each of ``objects``. Returns the answer's parts; the caller
        makes the answer (with its footprint exclusion).

        A setting type of a group with seats is answered from its seats instead (:func:`settings_answer`).
        """
        o = target.item.object_type
        seats = group.seats
        ignored: list[IgnoredObject] = []
        if seats is not None:
            setting = seats.means
            in_seats: list[PlacedInSeat] = []
            in_components: list[int] = []
            own: set[int] = set()
            for p, (t, j) in zip(objects, falls, strict=True):
                if t is None:
                    ignored.append(IgnoredObject(p.object_type, p.x, p.y, "object type not known in this group"))
                    continue
                in_seats.append(_new(PlacedInSeat, (t, j if t in setting else -1, p.x, p.y)))
                in_components.append(j)
                if t == o:
                    own.add(j)
            if o in setting:
                chosen = settings_answer(
                    seats, o, target.destination, in_seats, seat=seat, equal_weights=equal_weights, group=group.name
                )
            else:
                others = [p for p in in_seats if p.object_type != o]
                chosen = shared_answer(
                    o,
                    target.destination,
                    own,
                    others,
                    [c for p, c in zip(in_seats, in_components, strict=True) if p.object_type != o],
                    equal_weights=equal_weights,
                    bandwidth=seats.seats.neighbour_bandwidth,
                    rows=group.shared_rows[o],
                    group=group.name,
                )
            return _Parts(chosen.step, chosen.components, chosen.relations, tuple(ignored))
        own = set()
        base: dict[str, list[int]] = {}
        for p, (t, j) in zip(objects, falls, strict=True):
            if t is None:
                ignored.append(IgnoredObject(p.object_type, p.x, p.y, "object type not known in this group"))
            elif t == o:
                own.add(j)
            else:
                base.setdefault(t, []).append(j)
        n = len(target.destination)
        if not own and not base:
            return self._parts(Step.ALL, target.destination, range(n), equal_weights, (), ignored)
        tried: list[Relation] = []
        for t in group.base_order[o]:
            if t not in base:
                continue
            links = group.group.relations[(t, o)]
            followed = tuple(Relation(t, i, o, links[i]) for i in sorted(set(base[t])))
            free = sorted({r.target_component for r in followed} - own)
            if free:
                return self._parts(Step.RELATIONAL, target.destination, free, equal_weights, followed, ignored)
            tried.extend(followed)
        free = [j for j in range(n) if j not in own]
        if not free:
            raise NoFreePlacementError(
                f"no free placement left for {o} in {'/'.join(key)}: all {n} of its components are occupied "
                "by placed objects of that type"
            )
        # A fallback answer lists the relations that were followed and led only to occupied components.
        return self._parts(
            Step.FALLBACK if base else Step.CUT, target.destination, free, equal_weights, tuple(tried), ignored
        )

    def _parts(
        self,
        step: Step,
        components: tuple[Component, ...],
        chosen: Iterable[int],
        equal_weights: bool,
        relations: tuple[Relation, ...],
        ignored: Iterable[IgnoredObject],
    ) -> _Parts:
        return _Parts(step, self._reweighted(components, tuple(chosen), equal_weights), relations, tuple(ignored))

    def _answer(
        self,
        object_type: str,
        key: GroupKey,
        step: Step,
        components: tuple[Component, ...],
        chosen: Iterable[int],
        equal_weights: bool,
        relations: tuple[Relation, ...],
        ignored: Iterable[IgnoredObject],
    ) -> CostmapAnswer:
        return CostmapAnswer(
            object_type=object_type,
            group=key,
            step=step,
            components=self._reweighted(components, tuple(chosen), equal_weights),
            relations=relations,
            ignored=tuple(ignored),
            model_version=self.model.version,
        )
