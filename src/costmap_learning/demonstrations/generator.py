"""Synthetic table-setting demonstrations in the KnowRob export format (SPEC 2.1).

The generator seats a few people around the table of each (kitchen, human, context) group, and in every
episode it lays a full place setting in front of each seat plus the shared breakfast items in the middle of
the table. Every object is taken from its own storage drawer. All positions are in the map frame, metres;
all yaws are in radians, wrapped into (-pi, pi].

Frames
------
A seat's frame has its origin at the seat's point on the table edge. *Forward* points into the table, along
the seat's ``facing`` yaw; *left* is the seated person's left, ``facing + pi/2``. A place-setting offset
``(forward, left)`` in the seat frame maps to the map frame as::

    x = seat.x + forward * cos(facing) - left * sin(facing)
    y = seat.y + forward * sin(facing) + left * cos(facing)

and an item's map yaw is ``facing + relative_yaw``, wrapped. Cutlery has ``relative_yaw = pi``: it points
back towards the person, which gives a yaw near 0 on the near long side, near +-pi on the far long side and
near -pi/2 at the bottom short side, as in the real data (SPEC 6).

Options for harder data (all off by default, and then the output is unchanged): ``table_pose`` moves the
whole table with everything on it to another pose in the map (the seats and the table rectangle are then in
the table's own frame), ``skip_probability`` and ``skipped_types`` make people leave items out of a setting,
and ``seat_use`` sets seats unevenly (each seat only in a share of the episodes).

The same config always gives byte-identical CSV text: the only source of randomness is one
``numpy.random.default_rng(config.seed)``, consumed in a fixed order (an option that is off draws nothing).
"""

from __future__ import annotations

import csv
import io
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from costmap_learning.config import ColumnNames, TableRect
from costmap_learning.errors import ConfigError, UnknownObjectTypeError

__all__ = [
    "COLUMNS",
    "DRAWERS",
    "SETTING_OFFSETS",
    "SETTING_TYPES",
    "SHARED_TYPES",
    "DemonstrationRow",
    "Drawer",
    "GeneratedDemonstrations",
    "GeneratorConfig",
    "Seat",
    "SettingOffset",
    "expected_setting",
    "expected_shared",
    "generate_demonstrations",
    "large_generator_config",
    "seat_capacity",
    "table_to_map",
]

logger = logging.getLogger(__name__)

SeatKey = tuple[str, str, str, str]
"""(kitchen, human, table_name, context): one group of the model hierarchy."""

_NAMES = ColumnNames()
COLUMNS: tuple[str, ...] = (
    _NAMES.kitchen,
    _NAMES.human,
    _NAMES.context,
    _NAMES.object_type,
    _NAMES.from_location,
    _NAMES.from_x,
    _NAMES.from_y,
    _NAMES.from_yaw,
    _NAMES.to_location,
    _NAMES.to_x,
    _NAMES.to_y,
    _NAMES.to_yaw,
    _NAMES.arm,
    _NAMES.table,
    _NAMES.episode,
)
"""The CSV header, in the KnowRob export's order, with the default column names of :class:`ColumnNames`."""

SIDES: tuple[str, ...] = ("near", "far", "bottom", "top")
"""Table sides a seat can be on: near long side (x = x_max, towards the sink), far long side (x = x_min),
bottom short side (y = y_min), top short side (y = y_max)."""

_FACING: Mapping[str, float] = MappingProxyType(
    {"near": math.pi, "far": 0.0, "bottom": math.pi / 2.0, "top": -math.pi / 2.0}
)

MIN_SEAT_SPACING = 0.6
"""Minimum distance in metres between two seats on the same side."""

SHORT_SIDE_CORNER_MARGIN = 0.35
"""Minimum distance in metres of a short-side seat from a table corner."""

LONG_SIDE_CORNER_MARGIN = 0.5
"""Minimum distance in metres of a long-side seat from a table corner. It is larger than the short sides'
margin so that a long-side setting stays clear of a bottom or top setting."""

MIN_SAME_TYPE_DISTANCE = 0.45
"""Minimum noise-free distance in metres between two setting items of the same type at different seats."""

_MAX_SEAT_DRAWS = 100


@dataclass(frozen=True)
class SettingOffset:
    """Noise-free pose of one place-setting item in the seat frame.

    Attributes
    ----------
    forward, left : float
        Offset from the seat's edge point, metres (forward = into the table, left = the person's left).
    yaw : float
        Yaw relative to the seat's ``facing``, radians.
    """

    forward: float
    left: float
    yaw: float


SETTING_OFFSETS: Mapping[str, SettingOffset] = MappingProxyType(
    {
        "PlateClassic28": SettingOffset(0.14, 0.00, 0.0),
        "BowlLarge": SettingOffset(0.15, 0.05, 0.0),
        "GlassRound": SettingOffset(0.16, 0.17, 0.0),
        "KnifeTable": SettingOffset(0.12, -0.14, math.pi),
        "SpoonSoup": SettingOffset(0.12, -0.19, math.pi),
        "Cup": SettingOffset(0.16, -0.27, -math.pi / 2.0),
    }
)
"""Place setting in the seat frame: the bowl on the plate (a little to the left), knife and spoon to the right,
the cup beyond them and the glass on the left. Forward offsets stay below 0.17 m so that settings on opposite
long sides of a 0.8 m table are more than 0.45 m apart."""

SETTING_TYPES: tuple[str, ...] = tuple(SETTING_OFFSETS)
"""VR types laid once per seat and episode."""

_SHARED_SPOTS: Mapping[str, tuple[float, float, float]] = MappingProxyType(
    {
        "JaNougatBits": (0.00, -0.25, math.pi / 2.0),
        "BaerenMarkeFrischeAlpenmilch38": (0.05, 0.00, 0.0),
        "HohesCOrange": (-0.05, 0.25, math.pi),
    }
)
"""Shared items: (dx, dy) from the table's centre in the map frame, and a base yaw."""

SHARED_TYPES: tuple[str, ...] = tuple(_SHARED_SPOTS)
"""VR types laid once per episode near the table's centre."""


@dataclass(frozen=True)
class Drawer:
    """A storage location: its OWL instance name and the noise-free centre pose of what is taken from it.

    Attributes
    ----------
    name : str
        The ``from-location`` value, with an instance suffix as in the real data.
    x, y : float
        Centre in the map frame, metres.
    yaw : float
        Storage yaw, radians.
    """

    name: str
    x: float
    y: float
    yaw: float


DRAWERS: Mapping[str, Drawer] = MappingProxyType(
    {
        "PlateClassic28": Drawer("IslandDrawerBottomMiddle_3qfz", -0.40, 1.75, 0.0),
        "BowlLarge": Drawer("IslandDrawerBottomLeft_nhwy", -0.40, 1.25, 0.0),
        "SpoonSoup": Drawer("SinkDrawerLeftTop_05qp", 0.97, 0.84, 3.11),
        "KnifeTable": Drawer("SinkDrawerLeftTop_05qp", 0.97, 0.84, 3.11),
        "Cup": Drawer("SinkDrawerLeftMiddle_r7kd", 0.98, 0.80, 3.05),
        "GlassRound": Drawer("SinkDrawerLeftMiddle_r7kd", 0.98, 0.80, 3.05),
        "BaerenMarkeFrischeAlpenmilch38": Drawer("FridgeDoorBottomShelf_m2ta", 1.15, -0.55, 1.57),
        "HohesCOrange": Drawer("FridgeDoorBottomShelf_m2ta", 1.15, -0.55, 1.57),
        "JaNougatBits": Drawer("OvenDrawerRight_wq8c", 1.40, 2.45, -3.10),
    }
)
"""Storage drawer of every generated type; the same in every kitchen. Island drawers sit just off the
table's near edge, the others across the kitchen."""


@dataclass(frozen=True)
class Seat:
    """A place at the table.

    Attributes
    ----------
    x, y : float
        The seat's point on the table edge, map frame, metres.
    facing : float
        Map-frame yaw from the seat into the table, radians: pi (near), 0 (far), pi/2 (bottom), -pi/2 (top).
    side : str
        One of ``"near"``, ``"far"``, ``"bottom"``, ``"top"``.
    shift : tuple of float
        The person's own (forward, left) shift of the whole setting in the seat frame, metres.
    """

    x: float
    y: float
    facing: float
    side: str
    shift: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class DemonstrationRow:
    """One CSV row: one object moved in one episode. Fields follow :data:`COLUMNS`."""

    kitchen: str
    human: str
    context: str
    object_type: str
    from_location: str
    from_x: float
    from_y: float
    from_yaw: float
    to_location: str
    to_x: float
    to_y: float
    to_yaw: float
    arm: str
    table_name: str
    episode: str

    def as_strings(self) -> tuple[str, ...]:
        """The row's cells in :data:`COLUMNS` order, numbers with 5 decimals."""
        return (
            self.kitchen,
            self.human,
            self.context,
            self.object_type,
            self.from_location,
            _fmt(self.from_x),
            _fmt(self.from_y),
            _fmt(self.from_yaw),
            self.to_location,
            _fmt(self.to_x),
            _fmt(self.to_y),
            _fmt(self.to_yaw),
            self.arm,
            self.table_name,
            self.episode,
        )


def seat_capacity(table: TableRect) -> Mapping[str, int]:
    """How many seats fit on each side of ``table``.

    Parameters
    ----------
    table : TableRect
        The table, map frame.

    Returns
    -------
    Mapping of str to int
        Seats per side (``near``, ``far``, ``bottom``, ``top``), honouring :data:`MIN_SEAT_SPACING` and the
        corner margins.
    """
    long_free = (table.y_max - table.y_min) - 2.0 * LONG_SIDE_CORNER_MARGIN
    short_free = (table.x_max - table.x_min) - 2.0 * SHORT_SIDE_CORNER_MARGIN
    n_long = int(long_free // MIN_SEAT_SPACING) + 1 if long_free >= 0.0 else 0
    n_short = int(short_free // MIN_SEAT_SPACING) + 1 if short_free >= 0.0 else 0
    return MappingProxyType({"near": n_long, "far": n_long, "bottom": n_short, "top": n_short})


@dataclass(frozen=True)
class GeneratorConfig:
    """What to generate.

    Parameters
    ----------
    table : TableRect
        The destination table; its name is written as ``to-location``.
    kitchens, humans, contexts : tuple of str
        Every combination is one group with its own seats.
    table_name : str
        The ``table_name`` column.
    seats_per_group : int
        Seats per group. With 3 or more, the first three are one each on the near, far and bottom sides.
    episodes_per_group : int
        Episodes per group; each sets the table for every seat of the group.
    position_sigma : float
        Standard deviation of destination positions of setting items, metres.
    shared_position_sigma : float
        Standard deviation of destination positions of shared items, metres.
    storage_position_sigma : float
        Standard deviation of storage positions around the drawer centre, metres.
    yaw_sigma : float
        Standard deviation of every yaw, radians.
    human_shift : float
        Half-width of the uniform per-human lateral shift of the setting, metres (the forward shift is at
        most half of it, towards the person).
    allow_top : bool
        Whether seats beyond the first three may be placed on the top short side.
    table_pose : tuple of float
        ``(x, y, yaw)`` of the table in the map, metres and radians: every destination pose is generated in
        the table's own frame (``table`` is its rectangle there) and moved by this rigid transform. The
        default ``(0, 0, 0)`` leaves the table where ``table`` says.
    skip_probability : float
        Chance, in [0, 1), that a person leaves one setting item out of one setting.
    skipped_types : tuple of str
        Setting types nobody in this config uses (they are never laid).
    seat_use : tuple of float
        Per seat, in the order the seats are drawn, the chance in (0, 1] that it is set in an episode; empty
        (the default): every seat in every episode. Shorter than the seats: the missing ones are always set.
    seed : int
        Seed of the one random generator.

    Raises
    ------
    ConfigError
        If a value is out of range, a name list is empty or repeats a name, or the table cannot hold
        ``seats_per_group`` seats.
    """

    table: TableRect = field(default_factory=TableRect)
    kitchens: tuple[str, ...] = ("KITCHEN",)
    humans: tuple[str, ...] = ("ALICE", "BOB")
    contexts: tuple[str, ...] = ("BREAKFAST", "BRUNCH")
    table_name: str = "rectangular_table"
    seats_per_group: int = 3
    episodes_per_group: int = 12
    position_sigma: float = 0.025
    shared_position_sigma: float = 0.06
    storage_position_sigma: float = 0.03
    yaw_sigma: float = 0.08
    human_shift: float = 0.04
    allow_top: bool = True
    table_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    skip_probability: float = 0.0
    skipped_types: tuple[str, ...] = ()
    seat_use: tuple[float, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        for label, names in (
            ("kitchens", self.kitchens),
            ("humans", self.humans),
            ("contexts", self.contexts),
        ):
            if not isinstance(names, tuple) or not names:
                raise ConfigError(f"{label} must be a non-empty tuple of names, got {names!r}")
            if not all(isinstance(n, str) and n.strip() for n in names):
                raise ConfigError(f"{label} must hold non-empty strings, got {names!r}")
            if len(set(names)) != len(names):
                raise ConfigError(f"{label} must not repeat a name, got {names!r}")
        if not isinstance(self.table_name, str) or not self.table_name.strip():
            raise ConfigError(f"table_name must be a non-empty string, got {self.table_name!r}")
        for label, count in (
            ("seats_per_group", self.seats_per_group),
            ("episodes_per_group", self.episodes_per_group),
        ):
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                raise ConfigError(f"{label} must be an integer >= 1, got {count!r}")
        for label, value in (
            ("position_sigma", self.position_sigma),
            ("shared_position_sigma", self.shared_position_sigma),
            ("storage_position_sigma", self.storage_position_sigma),
            ("yaw_sigma", self.yaw_sigma),
            ("human_shift", self.human_shift),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < math.inf:
                raise ConfigError(f"{label} must be a finite number >= 0, got {value!r}")
        if self.human_shift > 0.1:
            raise ConfigError(f"human_shift must be at most 0.1 m so settings stay apart, got {self.human_shift}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        pose = self.table_pose
        if not (
            isinstance(pose, tuple)
            and len(pose) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pose)
        ):
            raise ConfigError(f"table_pose must be a tuple (x, y, yaw) of finite numbers, got {pose!r}")
        p = self.skip_probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p < 1.0:
            raise ConfigError(f"skip_probability must be a number in [0, 1), got {p!r}")
        if not isinstance(self.skipped_types, tuple) or any(t not in SETTING_OFFSETS for t in self.skipped_types):
            raise ConfigError(
                f"skipped_types must be a tuple of setting types {list(SETTING_OFFSETS)}, got {self.skipped_types!r}"
            )
        if len(set(self.skipped_types)) >= len(SETTING_OFFSETS):
            raise ConfigError("skipped_types must leave at least one setting type in use")
        if not isinstance(self.seat_use, tuple) or not all(
            isinstance(u, (int, float)) and not isinstance(u, bool) and 0.0 < u <= 1.0 for u in self.seat_use
        ):
            raise ConfigError(f"seat_use must be a tuple of chances in (0, 1], got {self.seat_use!r}")
        if len(self.seat_use) > self.seats_per_group:
            raise ConfigError(
                f"seat_use has {len(self.seat_use)} entries for seats_per_group={self.seats_per_group} seats"
            )
        capacity = seat_capacity(self.table)
        if self.seats_per_group >= 3:
            missing = [side for side in ("near", "far", "bottom") if capacity[side] < 1]
            if missing:
                raise ConfigError(
                    f"table {self.table.name!r} ({self._size()}) has no room for a seat on side(s) "
                    f"{missing}; "
                    "with seats_per_group >= 3 every group needs one seat each on near, far and bottom. "
                    "Use a larger table or fewer seats."
                )
        total = sum(n for side, n in capacity.items() if self.allow_top or side != "top")
        if self.seats_per_group > total:
            raise ConfigError(
                f"seats_per_group={self.seats_per_group} is too many seats for table {self.table.name!r} "
                f"({self._size()}): at most {total} fit with seats {MIN_SEAT_SPACING} m apart and "
                f"{SHORT_SIDE_CORNER_MARGIN}/{LONG_SIDE_CORNER_MARGIN} m from the corners. "
                "Lower seats_per_group or use a larger table."
            )

    def _size(self) -> str:
        width = self.table.x_max - self.table.x_min
        length = self.table.y_max - self.table.y_min
        return f"{width:.3f} m x {length:.3f} m"

    @property
    def groups(self) -> tuple[tuple[str, str, str], ...]:
        """Every (kitchen, human, context), in generation order."""
        return tuple((k, h, c) for k in self.kitchens for h in self.humans for c in self.contexts)


@dataclass(frozen=True)
class GeneratedDemonstrations:
    """The generator's output.

    Attributes
    ----------
    rows : tuple of DemonstrationRow
        Every row, in generation order.
    seats : Mapping of (kitchen, human, table_name, context) to tuple of Seat
        The noise-free seats of each group, in the table's own frame (the map frame unless
        ``config.table_pose`` moves the table).
    config : GeneratorConfig
        The config that made them.
    row_seats : tuple of int
        Per row, the index of its seat in its group's ``seats``; -1 for a shared item.
    """

    rows: tuple[DemonstrationRow, ...]
    seats: Mapping[SeatKey, tuple[Seat, ...]]
    config: GeneratorConfig
    row_seats: tuple[int, ...] = ()

    def to_csv_text(self) -> str:
        """The rows as CSV text with the :data:`COLUMNS` header and ``\\n`` line ends."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(COLUMNS)
        writer.writerows(row.as_strings() for row in self.rows)
        return buffer.getvalue()

    def write_csv(self, path: str | Path) -> Path:
        """Write :meth:`to_csv_text` to ``path`` (UTF-8) and return the path.

        Raises
        ------
        ConfigError
            If the file cannot be written.
        """
        path = Path(path)
        try:
            path.write_text(self.to_csv_text(), encoding="utf-8", newline="")
        except OSError as exc:
            raise ConfigError(f"cannot write demonstrations to {path}: {exc.strerror or exc}") from exc
        logger.info("wrote %d demonstration rows to %s", len(self.rows), path)
        return path

    def true_components(self) -> dict[tuple[SeatKey, str], int]:
        """The true number of destination modes per (group, object type) of the generated rows.

        A setting type has one mode per seat of its group, a shared type one (its spot near the centre).
        Only (group, type) pairs that occur in :attr:`rows` are listed.
        """
        used: dict[tuple[SeatKey, str], set[int]] = {}
        for i, r in enumerate(self.rows):
            seat = self.row_seats[i] if self.row_seats else -1
            used.setdefault(((r.kitchen, r.human, r.table_name, r.context), r.object_type), set()).add(seat)
        return {(key, otype): (1 if otype in SHARED_TYPES else len(used[(key, otype)])) for key, otype in sorted(used)}


def expected_setting(seat: Seat, object_type: str) -> tuple[float, float, float]:
    """Noise-free map-frame pose of a place-setting item at a seat.

    Parameters
    ----------
    seat : Seat
        The seat, including its person's shift.
    object_type : str
        One of :data:`SETTING_TYPES`.

    Returns
    -------
    tuple of float
        ``(x, y, yaw)``: metres, metres, radians in (-pi, pi].

    Raises
    ------
    UnknownObjectTypeError
        If ``object_type`` is not a setting type.
    """
    offset = SETTING_OFFSETS.get(object_type)
    if offset is None:
        raise UnknownObjectTypeError(
            f"{object_type!r} is not a place-setting type; expected one of {list(SETTING_TYPES)}"
        )
    forward = offset.forward + seat.shift[0]
    left = offset.left + seat.shift[1]
    cos_f, sin_f = math.cos(seat.facing), math.sin(seat.facing)
    x = seat.x + forward * cos_f - left * sin_f
    y = seat.y + forward * sin_f + left * cos_f
    return x, y, _wrap(seat.facing + offset.yaw)


def expected_shared(table: TableRect, object_type: str) -> tuple[float, float, float]:
    """Noise-free map-frame pose of a shared item near the table's centre.

    Parameters
    ----------
    table : TableRect
        The table.
    object_type : str
        One of :data:`SHARED_TYPES`.

    Returns
    -------
    tuple of float
        ``(x, y, yaw)``: metres, metres, radians in (-pi, pi].

    Raises
    ------
    UnknownObjectTypeError
        If ``object_type`` is not a shared type.
    """
    spot = _SHARED_SPOTS.get(object_type)
    if spot is None:
        raise UnknownObjectTypeError(f"{object_type!r} is not a shared type; expected one of {list(SHARED_TYPES)}")
    dx, dy, yaw = spot
    return (table.x_min + table.x_max) / 2.0 + dx, (table.y_min + table.y_max) / 2.0 + dy, _wrap(yaw)


def generate_demonstrations(config: GeneratorConfig | None = None) -> GeneratedDemonstrations:
    """Generate the demonstrations that ``config`` describes.

    Per group (kitchen, human, context), in :attr:`GeneratorConfig.groups` order, the generator draws the
    group's seats, then for each episode lays all of :data:`SETTING_TYPES` at every seat and
    :data:`SHARED_TYPES` once. Destinations are clipped to stay on the table.

    Parameters
    ----------
    config : GeneratorConfig, optional
        Defaults to ``GeneratorConfig()``.

    Returns
    -------
    GeneratedDemonstrations

    Raises
    ------
    ConfigError
        If no seat arrangement with same-type setting items at least :data:`MIN_SAME_TYPE_DISTANCE` apart
        is found on the table.
    """
    config = GeneratorConfig() if config is None else config
    rng = np.random.default_rng(config.seed)
    shifts = {
        human: (
            float(rng.uniform(-config.human_shift / 2.0, 0.0)),
            float(rng.uniform(-config.human_shift, config.human_shift)),
        )
        for human in config.humans
    }
    rows: list[DemonstrationRow] = []
    row_seats: list[int] = []
    seats: dict[SeatKey, tuple[Seat, ...]] = {}
    setting_types = [t for t in SETTING_TYPES if t not in config.skipped_types]
    for kitchen, human, context in config.groups:
        group_seats = _draw_seats(config, rng, shifts[human])
        seats[(kitchen, human, config.table_name, context)] = group_seats
        for episode in range(1, config.episodes_per_group + 1):
            label = f"{human}-{context}-{episode:03d}"
            if len(config.kitchens) > 1:
                label = f"{kitchen}-{label}"
            header = (kitchen, human, context, label)
            for index, seat in enumerate(group_seats):
                if index < len(config.seat_use) and rng.random() >= config.seat_use[index]:
                    continue
                for object_type in setting_types:
                    if config.skip_probability > 0.0 and rng.random() < config.skip_probability:
                        continue
                    pose = expected_setting(seat, object_type)
                    rows.append(_row(config, rng, header, object_type, pose, config.position_sigma))
                    row_seats.append(index)
            for object_type in SHARED_TYPES:
                pose = expected_shared(config.table, object_type)
                rows.append(_row(config, rng, header, object_type, pose, config.shared_position_sigma))
                row_seats.append(-1)
    logger.debug("generated %d rows in %d groups", len(rows), len(seats))
    return GeneratedDemonstrations(
        rows=tuple(rows), seats=MappingProxyType(seats), config=config, row_seats=tuple(row_seats)
    )


def large_generator_config(n_groups: int, seed: int = 0) -> GeneratorConfig:
    """A config with about ``n_groups`` (kitchen, human, context) groups, for benchmarks.

    100 groups are 2 kitchens x 5 humans x 10 contexts. In general there are 2 kitchens from 4 groups on
    (else 1), and humans x contexts is the smallest grid of at least ``n_groups / kitchens`` with about
    twice as many contexts as humans.

    Parameters
    ----------
    n_groups : int
        Wanted number of groups, >= 1.
    seed : int
        The generator's seed.

    Raises
    ------
    ConfigError
        If ``n_groups`` < 1.
    """
    if isinstance(n_groups, bool) or not isinstance(n_groups, int) or n_groups < 1:
        raise ConfigError(f"n_groups must be an integer >= 1, got {n_groups!r}")
    n_kitchens = 2 if n_groups >= 4 else 1
    per_kitchen = math.ceil(n_groups / n_kitchens)
    n_humans = max(1, round(math.sqrt(per_kitchen / 2.0)))
    n_contexts = math.ceil(per_kitchen / n_humans)
    return GeneratorConfig(
        kitchens=tuple(f"KITCHEN{i}" for i in range(1, n_kitchens + 1)),
        humans=tuple(f"HUMAN{i:02d}" for i in range(1, n_humans + 1)),
        contexts=tuple(f"CONTEXT{i:02d}" for i in range(1, n_contexts + 1)),
        seed=seed,
    )


def _draw_seats(config: GeneratorConfig, rng: np.random.Generator, shift: tuple[float, float]) -> tuple[Seat, ...]:
    """Draw one group's seats: sides first, then positions along each side; retry until settings are apart."""
    capacity = dict(seat_capacity(config.table))
    if not config.allow_top:
        capacity["top"] = 0
    for _ in range(_MAX_SEAT_DRAWS):
        sides = _draw_sides(config.seats_per_group, capacity, rng)
        seats: list[Seat] = []
        for side in SIDES:
            count = sides.count(side)
            if count:
                seats.extend(_seats_on_side(config.table, side, count, rng, shift))
        if _settings_apart(seats):
            return tuple(seats)
    raise ConfigError(
        f"found no arrangement of {config.seats_per_group} seats on table {config.table.name!r} with setting "
        f"items of the same type {MIN_SAME_TYPE_DISTANCE} m apart in {_MAX_SEAT_DRAWS} draws; "
        "lower seats_per_group or use a larger table."
    )


def _draw_sides(n_seats: int, capacity: Mapping[str, int], rng: np.random.Generator) -> list[str]:
    """Sides of ``n_seats`` seats: near, far and bottom first when there are 3 or more, then at random."""
    left = dict(capacity)
    if n_seats >= 3:
        sides = ["near", "far", "bottom"]
    else:
        primary = [s for s in ("near", "far", "bottom") if left[s] > 0]
        picked = rng.permutation(len(primary))[: min(n_seats, len(primary))]
        sides = [primary[int(i)] for i in picked]
    for side in sides:
        left[side] -= 1
    while len(sides) < n_seats:
        open_sides = [s for s in SIDES if left[s] > 0]
        side = open_sides[int(rng.integers(len(open_sides)))]
        left[side] -= 1
        sides.append(side)
    return sides


def _seats_on_side(
    table: TableRect, side: str, count: int, rng: np.random.Generator, shift: tuple[float, float]
) -> list[Seat]:
    """``count`` seats on one side, at least MIN_SEAT_SPACING apart and clear of the corners, sorted."""
    if side in ("near", "far"):
        low, high = table.y_min + LONG_SIDE_CORNER_MARGIN, table.y_max - LONG_SIDE_CORNER_MARGIN
    else:
        low, high = table.x_min + SHORT_SIDE_CORNER_MARGIN, table.x_max - SHORT_SIDE_CORNER_MARGIN
    slack = (high - low) - (count - 1) * MIN_SEAT_SPACING
    offsets = np.sort(rng.uniform(0.0, slack, size=count))
    along = [low + float(u) + i * MIN_SEAT_SPACING for i, u in enumerate(offsets)]
    edge = {"near": table.x_max, "far": table.x_min, "bottom": table.y_min, "top": table.y_max}[side]
    facing = _FACING[side]
    if side in ("near", "far"):
        return [Seat(x=edge, y=a, facing=facing, side=side, shift=shift) for a in along]
    return [Seat(x=a, y=edge, facing=facing, side=side, shift=shift) for a in along]


def _settings_apart(seats: list[Seat]) -> bool:
    """Whether same-type setting items of different seats are at least MIN_SAME_TYPE_DISTANCE apart."""
    for object_type in SETTING_TYPES:
        points = [expected_setting(seat, object_type)[:2] for seat in seats]
        for i, (xi, yi) in enumerate(points):
            for xj, yj in points[i + 1 :]:
                if math.hypot(xi - xj, yi - yj) < MIN_SAME_TYPE_DISTANCE:
                    return False
    return True


def _row(
    config: GeneratorConfig,
    rng: np.random.Generator,
    header: tuple[str, str, str, str],
    object_type: str,
    pose: tuple[float, float, float],
    sigma: float,
) -> DemonstrationRow:
    """One row with noise on every value; the destination is clipped 1 cm inside the table."""
    kitchen, human, context, episode = header
    drawer = DRAWERS[object_type]
    table = config.table
    margin = min(0.01, (table.x_max - table.x_min) / 4.0, (table.y_max - table.y_min) / 4.0)
    from_xy = rng.normal((drawer.x, drawer.y), config.storage_position_sigma)
    from_yaw = drawer.yaw + float(rng.normal(0.0, config.yaw_sigma))
    to_xy = rng.normal(pose[:2], sigma)
    to_yaw = pose[2] + float(rng.normal(0.0, config.yaw_sigma))
    to_x = float(np.clip(to_xy[0], table.x_min + margin, table.x_max - margin))
    to_y = float(np.clip(to_xy[1], table.y_min + margin, table.y_max - margin))
    if config.table_pose != (0.0, 0.0, 0.0):
        to_x, to_y, to_yaw = table_to_map(config.table_pose, to_x, to_y, to_yaw)
    arm = "LEFT" if rng.random() < 0.5 else "RIGHT"
    return DemonstrationRow(
        kitchen=kitchen,
        human=human,
        context=context,
        object_type=object_type,
        from_location=drawer.name,
        from_x=float(from_xy[0]),
        from_y=float(from_xy[1]),
        from_yaw=_wrap(from_yaw),
        to_location=table.name,
        to_x=to_x,
        to_y=to_y,
        to_yaw=_wrap(to_yaw),
        arm=arm,
        table_name=config.table_name,
        episode=episode,
    )


def table_to_map(pose: tuple[float, float, float], x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """A pose in the frame of a table at ``pose`` = (x, y, yaw) in the map, as a map pose (yaw wrapped)."""
    tx, ty, tyaw = pose
    c, s = math.cos(tyaw), math.sin(tyaw)
    return tx + c * x - s * y, ty + s * x + c * y, _wrap(yaw + tyaw)


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped <= -math.pi else wrapped


def _fmt(value: float) -> str:
    """``value`` with 5 decimals, never ``-0.00000`` (adding 0.0 turns a rounded -0.0 into 0.0)."""
    return f"{round(value, 5) + 0.0:.5f}"
