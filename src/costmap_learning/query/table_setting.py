"""Set a breakfast table one object at a time, the way a planner would use the query API.

Each object asks for a costmap given what is already placed, samples a pose from it and "places" the object
there. Setting items (dishes, then cutlery, then cups) are placed until every place learned for them is taken,
which ends their turn: that is how the demo knows the table is complete, not a failure. Poses come from the
answer's samples, so no object overlaps a placed one (unless it may rest on it, like a bowl on a plate) or
hangs off the table (:mod:`costmap_learning.query.footprints`). With a model fitted by
``place_settings`` every place is a seat, so every seat gets one complete setting of the types the person used
(any type the seats know counts as a setting type). Shared items (cereal,
milk, juice) are placed once each. :attr:`TableSetting.stopped` says, per type, why it stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import NoFreePlacementError, QueryError
from costmap_learning.query.answer import CostmapAnswer, Step
from costmap_learning.query.footprints import FootprintExclusion, PlacedFootprint, may_stack
from costmap_learning.query.placements import Placements

__all__ = ["SETTING_ORDER", "SHARED_ORDER", "PlacementStep", "Stop", "StopReason", "TableSetting", "set_table"]

SETTING_ORDER = ("PLATE", "BOWL", "SPOON", "KNIFE", "CUP")
"""Planner types placed once per free component, in this order: dishes, cutlery, cups."""

SHARED_ORDER = ("BREAKFAST-CEREAL", "MILK", "BOTTLE")
"""Planner types placed once each, after the settings."""

POSES_PER_TRY = 20
"""Poses sampled per placement; the first that falls into the component it was drawn from is used."""


@dataclass(frozen=True)
class PlacementStep:
    """One object placed by :func:`set_table`."""

    object_type: str
    step: Step
    candidates: tuple[int, ...]
    component: int
    x: float
    y: float
    yaw: float


class StopReason(Enum):
    """Why :func:`set_table` placed no more objects of a type. None of them is an error."""

    ALL_PLACES_TAKEN = "every place learned for it is taken"
    """A setting item was placed once per free component; the model answered "no free placement"."""
    PLACED_ONCE = "shared items are placed once"
    """Cereal, milk, juice and types outside the setting order are placed once per table."""
    LIMIT = "reached the demo's limit of two placements per learned place"
    """A guard against a model that keeps answering; a fitted model never reaches it."""


class Stop(NamedTuple):
    """Why one object type stopped, after how many placements.

    Attributes
    ----------
    object_type : str
        The VR type.
    placed : int
        How many objects of the type the demo placed.
    reason : StopReason
    detail : str
        The query's own words, e.g. the ``NoFreePlacementError`` message; empty otherwise.
    """

    object_type: str
    placed: int
    reason: StopReason
    detail: str = ""


@dataclass(frozen=True)
class TableSetting:
    """The finished table: the group, every placement in order, and why each type stopped.

    Attributes
    ----------
    group : GroupKey
    steps : tuple of PlacementStep
        In the order the objects were placed.
    stopped : tuple of Stop
        One per object type, in the order the types were placed.
    """

    group: GroupKey
    steps: tuple[PlacementStep, ...]
    stopped: tuple[Stop, ...]

    @property
    def complete(self) -> bool:
        """Whether every type stopped because its places were taken or it is placed once (not at the limit)."""
        return all(s.reason is not StopReason.LIMIT for s in self.stopped)

    def placed(self) -> list[tuple[str, float, float]]:
        """The placed objects as (type, x, y)."""
        return [(s.object_type, s.x, s.y) for s in self.steps]


def _ordered_types(placements: Placements, key: GroupKey) -> tuple[list[str], list[str]]:
    known = list(placements.model.groups[key].items)
    folded = {t.casefold(): t for t in known}
    used: set[str] = set()

    def expand(planner_types: tuple[str, ...]) -> list[str]:
        out = []
        for p in planner_types:
            for candidate in placements.vocabulary.candidates(p):
                vr = folded.get(candidate.casefold())
                if vr is not None and vr not in used:
                    used.add(vr)
                    out.append(vr)
        return out

    setting = expand(SETTING_ORDER)
    shared = expand(SHARED_ORDER)
    shared += [t for t in known if t not in used]
    seats = placements.model.groups[key].seats
    if seats is not None:  # place_settings: every setting type is laid once per seat, whatever its name
        setting += [t for t in shared if t in seats.offsets]
        shared = [t for t in shared if t not in seats.offsets]
    return setting, shared


FOOTPRINT_RETRIES = 10
"""Rounds of :data:`POSES_PER_TRY` samples the demo draws before it gives up on a type whose answer has no pose
clear of the objects placed (with the yaws they were placed at)."""


def _pick_pose(
    placements: Placements,
    answer: CostmapAnswer,
    otype: str,
    steps: list[PlacementStep],
    names: dict[str, str],
    rng: np.random.Generator,
) -> tuple[int, npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """The pose to place ``otype`` at: (index into poses, poses, their components).

    Like a planner checking its pose, it prefers a sample that falls into the component it was drawn from, so
    that it occupies that component and no other, and of those the one nearest its component's mean
    (Mahalanobis), so that an object takes its own place and leaves its neighbours' free. The answer assumed
    each placed object's component's mean yaw; the demo knows the yaws it placed with, so it checks them too.

    Raises
    ------
    NoFreePlacementError
        If no sample of :data:`FOOTPRINT_RETRIES` rounds is clear of the placed objects.
    """
    for _ in range(FOOTPRINT_RETRIES if placements.footprints else 1):
        poses, components = answer.sample_with_components(POSES_PER_TRY, int(rng.integers(2**32)))
        free = ~_blocked_by_placed(placements, otype, steps, poses) if placements.footprints else None
        fits = [
            i
            for i in range(POSES_PER_TRY)
            if placements.component_of(otype, float(poses[i, 0]), float(poses[i, 1]), **names) == components[i]
        ]
        clear = [i for i in range(POSES_PER_TRY) if free is None or free[i]]
        good = [i for i in fits if i in clear] or clear
        if good:
            return min(good, key=lambda i: _mahalanobis(answer, int(components[i]), poses[i])), poses, components
    raise NoFreePlacementError(
        f"no free placement left for {otype}: none of {FOOTPRINT_RETRIES * POSES_PER_TRY} poses drawn from its "
        "answer is clear of the objects placed"
    )


def _mahalanobis(answer: CostmapAnswer, index: int, pose: npt.NDArray[np.float64]) -> float:
    """Squared Mahalanobis distance of ``pose``'s position from the answer's component ``index``."""
    c = next(c for c in answer.components if c.index == index)
    d = np.asarray(pose[:2], dtype=np.float64) - np.asarray(c.mean)
    return float(d @ np.linalg.solve(np.asarray(c.covariance), d))


def _blocked_by_placed(
    placements: Placements, object_type: str, steps: list[PlacementStep], poses: npt.NDArray[np.float64]
) -> npt.NDArray[np.bool_]:
    """Whether ``poses`` (n, 3) of ``object_type`` overlap an object already placed, at the yaw it was placed."""
    info = placements.catalogue.get(object_type)
    placed = tuple(
        PlacedFootprint(
            s.object_type,
            placements.catalogue.get(s.object_type).footprint,
            s.x,
            s.y,
            s.yaw,
            may_stack(info, placements.catalogue.get(s.object_type)),
        )
        for s in steps
    )
    return FootprintExclusion(object_type, info.footprint, placed).blocked(poses)


def set_table(
    placements: Placements,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    seed: int = 0,
) -> TableSetting:
    """Set the table of one group.

    Parameters
    ----------
    placements : Placements
    kitchen, human, table, context : str
        The group, resolved as in any query.
    seed : int
        Seed of the pose samples; the same seed sets the same table.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise QueryError(f"seed must be a non-negative integer below 2**63, got {seed!r}")
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    setting, shared = _ordered_types(placements, key)
    rng = np.random.default_rng(seed)
    steps: list[PlacementStep] = []
    stopped: list[Stop] = []
    group = placements.model.groups[key]
    names = {"kitchen": key[0], "human": key[1], "table": key[2], "context": key[3]}
    for otype in setting + shared:
        # Setting items are placed until no free placement is left; each placement occupies one more
        # component, so the bound only guards against a model that keeps answering.
        repeats = 2 * group.items[otype].destination.n_components if otype in setting else 1
        placed = 0
        for _ in range(repeats):
            try:
                answer = placements.costmap(
                    otype,
                    kitchen=key[0],
                    human=key[1],
                    table=key[2],
                    context=key[3],
                    placed=[(s.object_type, s.x, s.y) for s in steps],
                )
                # The answer's samples avoid the placed objects' footprints and the table's edge; a place
                # they leave no room in is taken too.
                pick, poses, components = _pick_pose(placements, answer, otype, steps, names, rng)
            except NoFreePlacementError as exc:
                stopped.append(Stop(otype, placed, StopReason.ALL_PLACES_TAKEN, str(exc)))
                break
            x, y, yaw = (float(v) for v in poses[pick])
            steps.append(PlacementStep(otype, answer.step, answer.indices, int(components[pick]), x, y, yaw))
            placed += 1
        else:
            stopped.append(Stop(otype, placed, StopReason.PLACED_ONCE if otype in shared else StopReason.LIMIT))
    return TableSetting(key, tuple(steps), tuple(stopped))
