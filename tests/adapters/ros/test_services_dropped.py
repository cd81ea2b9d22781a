"""GetCostmap says in the log when an answer dropped components for footprints (issue 11 §3).

The wire format has no field for dropped components, so the service handler logs one info line per such
answer, naming the type, the dropped indices and their reasons; answers without drops log nothing.
"""

from __future__ import annotations

import logging
from typing import Any

import pytest

pytestmark = pytest.mark.ros

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")

from costmap_learning.adapters.ros.services import PlacementServices  # noqa: E402
from costmap_learning.objects import Footprint  # noqa: E402
from costmap_learning.query.answer import Box, Component, CostmapAnswer, Orientation, Step  # noqa: E402
from costmap_learning.query.footprints import FootprintExclusion, PlacedFootprint, exclude_blocked  # noqa: E402
from costmap_learning.srv import GetCostmapRequest  # noqa: E402

LOGGER = "costmap_learning.adapters.ros.services"
PLATE = Footprint.disc(0.28)


def _component(index: int, mean: tuple[float, float], sigma: float = 0.02) -> Component:
    box = Box(mean[0] - 3 * sigma, mean[1] - 3 * sigma, 6 * sigma, 6 * sigma)
    return Component(index, mean, ((sigma**2, 0.0), (0.0, sigma**2)), 1 / 3, box, Orientation(0.0, 0.01))


def _answer() -> CostmapAnswer:
    return CostmapAnswer(
        "PlateClassic28",
        ("KITCHEN", "ALICE", "TABLE", "BREAKFAST"),
        Step.ALL,
        (_component(0, (0.0, 0.0)), _component(1, (1.0, 0.0)), _component(2, (2.0, 0.0))),
    )


class _Placements:
    """Answers every costmap query with ``answer``, excluded by plates placed at ``plates``."""

    def __init__(self, plates: list[tuple[float, float]]) -> None:
        self.plates = plates

    def costmap(self, object_type: str, **_: Any) -> CostmapAnswer:
        placed = tuple(PlacedFootprint("PlateClassic28", PLATE, x, y, 0.0) for x, y in self.plates)
        return exclude_blocked(_answer(), FootprintExclusion(object_type, PLATE, placed))


def _request() -> Any:
    return GetCostmapRequest(object_type="PlateClassic28", name="ALICE", context="BREAKFAST")


def _logged(plates: list[tuple[float, float]], caplog: pytest.LogCaptureFixture) -> tuple[Any, list[str]]:
    services = PlacementServices(_Placements(plates))  # type: ignore[arg-type]
    caplog.clear()
    with caplog.at_level(logging.INFO, logger=LOGGER):
        response = services.get_costmap(_request())
    return response, [r.getMessage() for r in caplog.records if r.name == LOGGER and "dropped" in r.getMessage()]


def test_an_answer_with_dropped_components_is_logged_once_naming_type_indices_and_reasons(
    caplog: pytest.LogCaptureFixture,
) -> None:
    response, messages = _logged([(0.0, 0.0), (2.0, 0.0)], caplog)
    assert len(messages) == 1, messages
    message = messages[0]
    assert "'PlateClassic28'" in message and "KITCHEN/ALICE/TABLE/BREAKFAST" in message
    assert "dropped component(s) 0, 2:" in message
    assert "0: " in message and "overlaps the PlateClassic28 placed at (0.000, 0.000)" in message
    assert "overlaps the PlateClassic28 placed at (2.000, 0.000)" in message
    # The wire answer itself is unchanged in form: only the kept component is sent.
    assert list(response.weights) == pytest.approx([1.0])
    assert list(response.means) == pytest.approx([1.0, 0.0])


def test_an_answer_without_drops_logs_no_drop_line(caplog: pytest.LogCaptureFixture) -> None:
    response, messages = _logged([(0.5, 3.0)], caplog)
    assert messages == []
    assert len(response.weights) == 3
