"""The object catalogue: what each VR object type is (its class), how big it is, and whether its yaw matters.

Every VR type of SPEC 2.2 has an entry in :data:`DEFAULT_OBJECTS`. A vocabulary file (the TOML file of the
``[types]`` table, see :mod:`costmap_learning.query.vocabulary`) may add or replace entries with
``[objects.<VRType>]`` tables::

    [objects.PlateClassic28]
    class = "dishes"                                   # dishes, cutlery, drinkware, shared food or other
    symmetric = true                                   # rotationally symmetric: its yaw carries no meaning
    footprint = {shape = "disc", diameter = 0.28}      # metres

    [objects.KnifeTable]
    class = "cutlery"
    footprint = {shape = "rectangle", length = 0.22, width = 0.02}   # length along the object's own x axis

A table replaces the whole default entry of its type; keys left out take the values of an unknown type
(class ``"other"``, no footprint, not symmetric). A table for a type that is neither a known VR type (the
defaults below) nor named in the same file's ``[types]`` is kept, but logged as a warning with the nearest
known type ("did you mean 'BowlLarge'?"), since a typo there would otherwise leave the real type's entry
unchanged without a word; name a new type in ``[types]`` to declare it.

Default sizes
-------------
The defaults are the real objects' sizes, rounded to the centimetre (half a centimetre for thin ones), from the
product names and the usual sizes of such tableware and packaging (the demonstrations record only poses):

=================================  ===========  ============================  ==========================================
type                               class        footprint                     source
=================================  ===========  ============================  ==========================================
PlateClassic28                     dishes       disc 0.28                     the name: a 28 cm dinner plate
BowlLarge                          dishes       disc 0.16                     a large cereal bowl, 16 cm across
Cup                                drinkware    disc 0.09                     a coffee mug, 8-9 cm body (handle not in)
GlassRound                         drinkware    disc 0.08                     a tumbler, 8 cm across
GlassTall                          drinkware    disc 0.07                     a tall drinking glass, 7 cm across
SpoonSoup                          cutlery      rectangle 0.19 x 0.04         a table (soup) spoon, 19 cm, bowl 4 cm
SpoonDessert                       cutlery      rectangle 0.15 x 0.03         a dessert spoon, 15 cm, bowl 3 cm
KnifeTable                         cutlery      rectangle 0.22 x 0.02         a table knife, 22 cm, blade 2 cm
JaNougatBits                       shared food  rectangle 0.19 x 0.07         a 375-500 g cereal box's base
KoellnMuesliKnusperHonigNuss       shared food  rectangle 0.19 x 0.07         a 500 g muesli box's base
KoellnMuesliCranberry              shared food  rectangle 0.19 x 0.07         a 500 g muesli box's base
BaerenMarkeFrischeAlpenmilch38     shared food  rectangle 0.07 x 0.07         a 1 l gable-top milk carton, 7 x 7 cm
HohesCOrange                       shared food  rectangle 0.09 x 0.065        a 1 l juice carton's base
=================================  ===========  ============================  ==========================================

Symmetry: plates, bowls and glasses are round, so their yaw is arbitrary: declared symmetric. A cup with a
handle is declared symmetric too, for placement: its yaw says where the handle points, and the real
demonstrations show that this is not a choice of the person's. The cups' map-frame yaw is about 2.3 rad at
*every* seat, near side and far side alike (so the handle points the same way in the room, however the
person sits: the cup keeps the yaw it came out of the cupboard with), and it spreads by about 0.8 rad
(mean resultant length 0.73 over 62 rows). A learned cup yaw would tell a robot nothing about the table
setting, so it may put a cup down in any yaw (and turn the handle for its own grasp). Cutlery and packaging
are not symmetric: their yaw follows the seat (SPEC 6).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

from costmap_learning.errors import ConfigError, clip, did_you_mean

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["DEFAULT_OBJECTS", "OBJECT_CLASSES", "Footprint", "ObjectCatalogue", "ObjectInfo"]

logger = logging.getLogger(__name__)

_WARNED_LIMIT = 256
_warned_unknown: set[tuple[str, str]] = set()
"""(file, type) pairs already warned about, so a file read by every command of a process warns once."""

OBJECT_CLASSES: tuple[str, ...] = ("dishes", "cutlery", "drinkware", "shared food", "other")
"""The classes an object type may belong to."""


@dataclass(frozen=True)
class Footprint:
    """An object's outline seen from above, in metres.

    Attributes
    ----------
    shape : {"disc", "rectangle"}
    length : float
        A disc's diameter; a rectangle's side along the object's own x axis (the axis its yaw turns).
    width : float
        A disc's diameter again; a rectangle's side across its x axis.
    """

    shape: Literal["disc", "rectangle"]
    length: float
    width: float

    def __post_init__(self) -> None:
        if self.shape not in ("disc", "rectangle"):
            raise ConfigError(f"footprint shape must be 'disc' or 'rectangle', got {clip(self.shape)}")
        for name in ("length", "width"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value < math.inf:
                raise ConfigError(f"footprint {name} must be a positive number of metres, got {clip(value)}")
        if self.shape == "disc" and self.length != self.width:
            raise ConfigError(f"a disc footprint has length == width (its diameter), got {self.length}, {self.width}")

    @classmethod
    def disc(cls, diameter: float) -> Footprint:
        """A disc of ``diameter`` metres."""
        return cls("disc", diameter, diameter)

    @classmethod
    def rectangle(cls, length: float, width: float) -> Footprint:
        """A ``length`` x ``width`` rectangle, ``length`` along the object's x axis."""
        return cls("rectangle", length, width)


@dataclass(frozen=True)
class ObjectInfo:
    """What the package knows about one VR object type besides its demonstrations.

    Attributes
    ----------
    object_type : str
        The VR type name, e.g. ``PlateClassic28``.
    object_class : str
        One of :data:`OBJECT_CLASSES`.
    footprint : Footprint or None
        Its outline; ``None`` when unknown.
    symmetric : bool
        Rotationally symmetric: its yaw is arbitrary, so a uniform yaw model fits it.
    """

    object_type: str
    object_class: str = "other"
    footprint: Footprint | None = None
    symmetric: bool = False

    def __post_init__(self) -> None:
        if self.object_class not in OBJECT_CLASSES:
            raise ConfigError(
                f"object class of {self.object_type!r} must be one of {list(OBJECT_CLASSES)}, "
                f"got {clip(self.object_class)}"
            )
        if not isinstance(self.symmetric, bool):
            raise ConfigError(f"symmetric of {self.object_type!r} must be true or false, got {clip(self.symmetric)}")


def _info(object_type: str, object_class: str, footprint: Footprint, symmetric: bool = False) -> ObjectInfo:
    return ObjectInfo(object_type, object_class, footprint, symmetric)


DEFAULT_OBJECTS: Mapping[str, ObjectInfo] = {
    info.object_type: info
    for info in (
        _info("PlateClassic28", "dishes", Footprint.disc(0.28), symmetric=True),
        _info("BowlLarge", "dishes", Footprint.disc(0.16), symmetric=True),
        _info("Cup", "drinkware", Footprint.disc(0.09), symmetric=True),
        _info("GlassRound", "drinkware", Footprint.disc(0.08), symmetric=True),
        _info("GlassTall", "drinkware", Footprint.disc(0.07), symmetric=True),
        _info("SpoonSoup", "cutlery", Footprint.rectangle(0.19, 0.04)),
        _info("SpoonDessert", "cutlery", Footprint.rectangle(0.15, 0.03)),
        _info("KnifeTable", "cutlery", Footprint.rectangle(0.22, 0.02)),
        _info("JaNougatBits", "shared food", Footprint.rectangle(0.19, 0.07)),
        _info("KoellnMuesliKnusperHonigNuss", "shared food", Footprint.rectangle(0.19, 0.07)),
        _info("KoellnMuesliCranberry", "shared food", Footprint.rectangle(0.19, 0.07)),
        _info("BaerenMarkeFrischeAlpenmilch38", "shared food", Footprint.rectangle(0.07, 0.07)),
        _info("HohesCOrange", "shared food", Footprint.rectangle(0.09, 0.065)),
    )
}
"""Every VR type of SPEC 2.2; see the module docstring for the sizes and where they come from."""


def _default_objects() -> dict[str, ObjectInfo]:
    return dict(DEFAULT_OBJECTS)


@dataclass(frozen=True)
class ObjectCatalogue:
    """VR object type → :class:`ObjectInfo`. Lookups are exact (VR type names as the data spells them).

    Parameters
    ----------
    objects : Mapping of str to ObjectInfo
        Defaults to :data:`DEFAULT_OBJECTS`.
    """

    objects: Mapping[str, ObjectInfo] = field(default_factory=_default_objects)

    def get(self, object_type: str) -> ObjectInfo:
        """The entry of ``object_type``; an unknown type is class ``"other"``, no footprint, not symmetric."""
        found = self.objects.get(object_type)
        return found if found is not None else ObjectInfo(object_type)

    def __contains__(self, object_type: object) -> bool:
        return object_type in self.objects

    def fingerprint(self) -> str:
        """A stable text of every entry, for cache keys: equal catalogues give equal fingerprints."""
        entries = {t: dataclasses.asdict(info) for t, info in sorted(self.objects.items())}
        return json.dumps(entries, sort_keys=True)

    @classmethod
    def from_file(cls, path: str | Path) -> ObjectCatalogue:
        """The defaults, with the ``[objects.<VRType>]`` tables of a vocabulary TOML file merged over them.

        A file without an ``[objects]`` table gives the defaults.

        Raises
        ------
        ConfigError
            If the file is unreadable or not TOML, or an entry has an unknown key or a bad value; the message
            names the table and the key.
        """
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read vocabulary file {path}: {exc.strerror or exc}") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise ConfigError(f"vocabulary file {path} is not valid TOML: {exc}") from exc
        return cls.from_tables(data.get("objects", {}), where=str(path), named=_named_vr_types(data.get("types")))

    @classmethod
    def from_tables(cls, tables: Any, *, where: str = "vocabulary", named: Iterable[str] = ()) -> ObjectCatalogue:
        """The defaults with ``tables`` (VR type → ``{class, symmetric, footprint}``, as TOML reads them) merged in.

        An entry for a type that is neither a default (a known VR type) nor in ``named`` (the VR types of the
        same file's ``[types]``) is kept, and logged as a warning once per ``where`` with the nearest known
        type: ``[objects.BowlLarg]`` is most likely a typo of ``BowlLarge``.

        Raises
        ------
        ConfigError
            Naming ``[objects.<VRType>]`` and the key of a bad entry.
        """
        if not isinstance(tables, dict):
            raise ConfigError(f"{where}: [objects] must be a table of [objects.<VRType>] tables, got {clip(tables)}")
        objects = _default_objects()
        declared = set(named)
        for object_type, table in tables.items():
            objects[object_type] = _parse_entry(object_type, table, f"{where} [objects.{object_type}]")
            if object_type not in DEFAULT_OBJECTS and object_type not in declared:
                _warn_unknown(object_type, where, [*DEFAULT_OBJECTS, *sorted(declared)])
        return cls(objects)


def _named_vr_types(types: Any) -> list[str]:
    """The VR types a ``[types]`` table names (planner type → list of VR types); its errors are Vocabulary's."""
    if not isinstance(types, dict):
        return []
    return [v for values in types.values() if isinstance(values, list) for v in values if isinstance(v, str)]


def _warn_unknown(object_type: str, where: str, known: list[str]) -> None:
    if (where, object_type) in _warned_unknown:
        return
    if len(_warned_unknown) >= _WARNED_LIMIT:
        _warned_unknown.clear()
    _warned_unknown.add((where, object_type))
    logger.warning(
        "%s [objects.%s]: %s is not a known VR type and not named in this file's [types]; its entry applies only "
        "to rows of that exact type%s (name it in [types] to declare a new type)",
        where,
        object_type if len(object_type) <= 64 else clip(object_type),
        clip(object_type),
        did_you_mean(object_type, known) or f"; known types are {', '.join(known)}",
    )


_ENTRY_KEYS = ("class", "footprint", "symmetric")


def _parse_entry(object_type: str, table: Any, where: str) -> ObjectInfo:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table with keys {list(_ENTRY_KEYS)}, got {clip(table)}")
    unknown = sorted(set(table) - set(_ENTRY_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {list(_ENTRY_KEYS)}")
    object_class = table.get("class", "other")
    if object_class not in OBJECT_CLASSES:
        raise ConfigError(f"{where}.class: expected one of {list(OBJECT_CLASSES)}, got {clip(object_class)}")
    symmetric = table.get("symmetric", False)
    if not isinstance(symmetric, bool):
        raise ConfigError(f"{where}.symmetric: expected true or false, got {clip(symmetric)}")
    footprint = _parse_footprint(table["footprint"], f"{where}.footprint") if "footprint" in table else None
    return ObjectInfo(object_type, cast(str, object_class), footprint, symmetric)


def _length(table: dict[str, Any], key: str, where: str) -> float:
    if key not in table:
        raise ConfigError(f"{where}: missing key {key!r} (metres)")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value < math.inf:
        raise ConfigError(f"{where}.{key}: expected a positive number of metres, got {clip(value)}")
    return float(value)


def _parse_footprint(table: Any, where: str) -> Footprint:
    if not isinstance(table, dict):
        raise ConfigError(
            f'{where}: expected {{shape = "disc", diameter = D}} or '
            f'{{shape = "rectangle", length = L, width = W}}, got {clip(table)}'
        )
    shape = table.get("shape")
    keys = {"disc": ("shape", "diameter"), "rectangle": ("shape", "length", "width")}
    if shape not in keys:
        raise ConfigError(f"{where}.shape: expected 'disc' or 'rectangle', got {clip(shape)}")
    unknown = sorted(set(table) - set(keys[shape]))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown} for a {shape}; known keys are {list(keys[shape])}")
    if shape == "disc":
        return Footprint.disc(_length(table, "diameter", where))
    return Footprint.rectangle(_length(table, "length", where), _length(table, "width", where))
