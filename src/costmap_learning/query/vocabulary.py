"""The two object type vocabularies (SPEC 2.2): the planner's coarse types and the VR data's fine ones.

A request may name a type in either. A planner type stands for its VR types in order; the first one that
the model knows is used. The mapping can be replaced by a TOML file with one table::

    [types]
    BOWL = ["BowlLarge"]
    SPOON = ["SpoonSoup", "SpoonDessert"]
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from costmap_learning.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["DEFAULT_TYPES", "Vocabulary"]

DEFAULT_TYPES: Mapping[str, tuple[str, ...]] = {
    "BOWL": ("BowlLarge",),
    "SPOON": ("SpoonSoup", "SpoonDessert"),
    "KNIFE": ("KnifeTable",),
    "PLATE": ("PlateClassic28",),
    "CUP": ("Cup", "GlassRound", "GlassTall"),
    "BREAKFAST-CEREAL": ("JaNougatBits", "KoellnMuesliKnusperHonigNuss", "KoellnMuesliCranberry"),
    "MILK": ("BaerenMarkeFrischeAlpenmilch38",),
    "BOTTLE": ("HohesCOrange",),
}


def _default_types() -> dict[str, tuple[str, ...]]:
    return dict(DEFAULT_TYPES)


@dataclass(frozen=True)
class Vocabulary:
    """Planner type → VR types, the first VR type being the default. Matching ignores case.

    Parameters
    ----------
    types : Mapping of str to tuple of str
    """

    types: Mapping[str, tuple[str, ...]] = field(default_factory=_default_types)

    def __post_init__(self) -> None:
        lookup = {planner.casefold(): tuple(vr) for planner, vr in self.types.items()}
        object.__setattr__(self, "_lookup", lookup)

    @classmethod
    def from_file(cls, path: str | Path) -> Vocabulary:
        """Read a ``[types]`` table from a TOML file.

        Raises
        ------
        ConfigError
            If the file is unreadable, not TOML, or its table is not planner type → list of VR types.
        """
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read vocabulary file {path}: {exc.strerror or exc}") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise ConfigError(f"vocabulary file {path} is not valid TOML: {exc}") from exc
        types = data.get("types")
        if not isinstance(types, dict) or not types:
            raise ConfigError(f"vocabulary file {path}: expected a non-empty [types] table")
        for planner, vr in types.items():
            if not isinstance(vr, list) or not vr or not all(isinstance(v, str) and v for v in vr):
                raise ConfigError(
                    f"vocabulary file {path}: {planner} must map to a non-empty list of VR type names, got {vr!r}"
                )
        return cls({planner: tuple(vr) for planner, vr in types.items()})

    def candidates(self, name: str) -> tuple[str, ...]:
        """The VR type names ``name`` may stand for, in order of preference (itself when it is no planner type)."""
        lookup: dict[str, tuple[str, ...]] = self._lookup  # type: ignore[attr-defined]
        return lookup.get(name.casefold(), (name,))

    def resolve(self, name: str, known: Mapping[str, str]) -> str | None:
        """The VR type of ``known`` that ``name`` means, or None.

        Parameters
        ----------
        name : str
            A planner or VR type.
        known : Mapping of str to str
            Case-folded VR type → VR type as the model spells it.
        """
        for candidate in self.candidates(name):
            found = known.get(candidate.casefold())
            if found is not None:
                return found
        return None

    def planner_types(self, vr_types: Iterable[str]) -> list[str]:
        """The planner types that stand for at least one of ``vr_types``."""
        present = {v.casefold() for v in vr_types}
        return [p for p, vr in self.types.items() if any(v.casefold() in present for v in vr)]
