"""Set a breakfast table one object at a time, the way a planner would use the query API.

Each object asks for a costmap given what is already placed, samples a pose from it and "places" the object
there. Setting items (dishes, then cutlery, then cups) are placed until the model has no free placement left
for them; shared items once each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import NoFreePlacementError
from costmap_learning.query.answer import Step
from costmap_learning.query.placements import Placements

__all__ = ["SETTING_ORDER", "SHARED_ORDER", "PlacementStep", "TableSetting", "set_table"]

SETTING_ORDER = ("PLATE", "BOWL", "SPOON", "KNIFE", "CUP")
"""Planner types placed once per free component, in this order: dishes, cutlery, cups."""

SHARED_ORDER = ("BREAKFAST-CEREAL", "MILK", "BOTTLE")
"""Planner types placed once each, after the settings."""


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


@dataclass(frozen=True)
class TableSetting:
    """The finished table: the group, every placement in order, and why each type stopped."""

    group: GroupKey
    steps: tuple[PlacementStep, ...]
    stopped: tuple[tuple[str, str], ...]

    def placed(self) -> list[tuple[str, float, float]]:
        """The placed objects as (type, x, y)."""
        return [(s.object_type, s.x, s.y) for s in self.steps]


def _ordered_types(placements: Placements, key: GroupKey) -> tuple[list[str], list[str]]:
    known = list(placements.model.groups[key].items)
    vocab = placements.vocabulary
    used: set[str] = set()

    def expand(planner_types: tuple[str, ...]) -> list[str]:
        out = []
        for p in planner_types:
            for vr in vocab.candidates(p):
                if vr in known and vr not in used:
                    used.add(vr)
                    out.append(vr)
        return out

    setting = expand(SETTING_ORDER)
    shared = expand(SHARED_ORDER)
    shared += [t for t in known if t not in used]
    return setting, shared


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
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    setting, shared = _ordered_types(placements, key)
    rng = np.random.default_rng(seed)
    steps: list[PlacementStep] = []
    stopped: list[tuple[str, str]] = []
    group = placements.model.groups[key]
    for otype in setting + shared:
        repeats = group.items[otype].destination.n_components if otype in setting else 1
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
            except NoFreePlacementError as exc:
                stopped.append((otype, str(exc)))
                break
            poses, components = answer.sample_with_components(1, int(rng.integers(2**32)))
            x, y, yaw = (float(v) for v in poses[0])
            steps.append(PlacementStep(otype, answer.step, answer.indices, int(components[0]), x, y, yaw))
        else:
            stopped.append((otype, "placed once" if otype in shared else "placed once per component"))
    return TableSetting(key, tuple(steps), tuple(stopped))
