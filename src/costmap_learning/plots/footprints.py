"""Nominal footprints of tableware, so that placed objects are drawn at their size rather than as points.

The demonstrations record only where an object's centre went, not its size, so every type gets a nominal
footprint from :data:`FOOTPRINTS`: the first keyword found in its (planner or VR) name decides, e.g.
``PlateClassic28`` and ``PLATE`` are both plates. Types no keyword matches get :data:`DEFAULT_FOOTPRINT`.
Box footprints are drawn rotated by the object's yaw, ``length`` along its x axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from matplotlib.patches import Ellipse, Patch, Rectangle

__all__ = ["DEFAULT_FOOTPRINT", "FOOTPRINTS", "Footprint", "footprint_of", "footprint_patch"]


@dataclass(frozen=True)
class Footprint:
    """An object's outline seen from above, metres.

    Attributes
    ----------
    kind : str
        What it is, for legends ("plate", "knife", ...).
    shape : {"disc", "box"}
        A disc of diameter ``length`` or a ``length`` x ``width`` rectangle.
    length, width : float
        Along and across the object's yaw; equal for a disc.
    """

    kind: str
    shape: Literal["disc", "box"]
    length: float
    width: float


FOOTPRINTS: tuple[tuple[str, Footprint], ...] = (
    ("plate", Footprint("plate", "disc", 0.27, 0.27)),
    ("bowl", Footprint("bowl", "disc", 0.16, 0.16)),
    ("cup", Footprint("cup", "disc", 0.09, 0.09)),
    ("mug", Footprint("cup", "disc", 0.09, 0.09)),
    ("glass", Footprint("glass", "disc", 0.075, 0.075)),
    ("dessert", Footprint("dessert spoon", "box", 0.15, 0.03)),
    ("spoon", Footprint("spoon", "box", 0.19, 0.04)),
    ("knife", Footprint("knife", "box", 0.22, 0.025)),
    ("fork", Footprint("fork", "box", 0.19, 0.025)),
    ("cereal", Footprint("cereal box", "box", 0.19, 0.07)),
    ("nougat", Footprint("cereal box", "box", 0.19, 0.07)),
    ("muesli", Footprint("cereal box", "box", 0.19, 0.07)),
    ("milk", Footprint("milk carton", "box", 0.07, 0.07)),
    ("milch", Footprint("milk carton", "box", 0.07, 0.07)),
    ("juice", Footprint("juice bottle", "disc", 0.085, 0.085)),
    ("orange", Footprint("juice bottle", "disc", 0.085, 0.085)),
    ("bottle", Footprint("bottle", "disc", 0.08, 0.08)),
)
"""Keyword (lower case, searched in the type name) and the footprint it gives, in the order tried."""

DEFAULT_FOOTPRINT = Footprint("unknown object", "box", 0.08, 0.08)
"""The footprint of a type no keyword matches."""


def footprint_of(*names: str) -> Footprint:
    """The footprint of the first keyword of :data:`FOOTPRINTS` found in any of ``names`` (case-insensitive).

    Examples
    --------
    >>> footprint_of("SPOON", "SpoonDessert").kind
    'dessert spoon'
    >>> footprint_of("TEAPOT").kind
    'unknown object'
    """
    folded = [n.casefold() for n in names]
    for keyword, footprint in FOOTPRINTS:
        if any(keyword in n for n in folded):
            return footprint
    return DEFAULT_FOOTPRINT


def footprint_patch(footprint: Footprint, x: float, y: float, yaw: float = 0.0, **style: Any) -> Patch:
    """A patch of ``footprint`` centred on (``x``, ``y``), a box turned by ``yaw`` (rad)."""
    if footprint.shape == "disc":
        return Ellipse((x, y), footprint.length, footprint.width, **style)
    return Rectangle(
        (x - footprint.length / 2.0, y - footprint.width / 2.0),
        footprint.length,
        footprint.width,
        angle=math.degrees(yaw),
        rotation_point="center",
        **style,
    )
