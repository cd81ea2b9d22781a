"""get_costmap_grid's optional seat (place_settings models): the handler, without a running node."""

from __future__ import annotations

import pytest

rospy = pytest.importorskip("rospy", reason="rospy is not importable; install Debian's python3-rospy (SPEC 5.1)")
pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")

from costmap_learning.adapters.ros.services import PlacementServices, grid_seat  # noqa: E402
from costmap_learning.config import FitConfig  # noqa: E402
from costmap_learning.demonstrations.csv_loader import load_demonstrations  # noqa: E402
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations  # noqa: E402
from costmap_learning.errors import QueryError  # noqa: E402
from costmap_learning.model.fitting import fit_model  # noqa: E402
from costmap_learning.query import Placements  # noqa: E402
from costmap_learning.srv import GetCostmapGridRequest  # noqa: E402


@pytest.fixture(scope="module")
def services(tmp_path_factory: pytest.TempPathFactory) -> PlacementServices:
    generated = generate_demonstrations(GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",)))
    demos, _ = load_demonstrations(generated.write_csv(tmp_path_factory.mktemp("grid_seat") / "demos.csv"))
    return PlacementServices(Placements(fit_model(demos, FitConfig(method="place_settings", n_jobs=1))))


def test_the_seat_field_is_parsed() -> None:
    assert grid_seat("") is None
    assert grid_seat(" 2 ") == 2
    for bad in ("-1", "two", "1.5", "²"):
        with pytest.raises(QueryError, match="seat must be empty or a seat number"):
            grid_seat(bad)


def test_a_grid_for_one_seat(services: PlacementServices) -> None:
    every = services.get_costmap_grid(GetCostmapGridRequest(object_type="CUP", resolution=0.02))
    assert len(every.weights) == 3
    one = services.get_costmap_grid(GetCostmapGridRequest(object_type="CUP", resolution=0.02, seat="1"))
    assert list(one.weights) == [1.0]
    assert one.rows * one.columns < every.rows * every.columns
    with pytest.raises(QueryError, match=r"seat must be an integer in 0\.\.2"):
        services.get_costmap_grid(GetCostmapGridRequest(object_type="CUP", resolution=0.02, seat="5"))
