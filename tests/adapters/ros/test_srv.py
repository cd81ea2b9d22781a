"""The generated service types are wire-compatible with the original node (SPEC 5.1)."""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

pytest.importorskip("genpy", reason="genpy is not importable; install Debian's python3-genpy (SPEC 5.1)")
pytest.importorskip("genmsg", reason="genmsg is not importable; install Debian's python3-genmsg")
pytest.importorskip(
    "geometry_msgs.msg", reason="geometry_msgs is not importable; install Debian's python3-geometry-msgs"
)

from costmap_learning import srv  # noqa: E402

SRC_DIR = Path(__file__).resolve().parents[3] / "src"

GET_COSTMAP_REQUEST = [
    "object_type",
    "placed_x_object_positions",
    "placed_y_object_positions",
    "placed_object_types",
    "context",
    "name",
    "kitchen",
    "table_id",
    "location",
]
GET_COSTMAP_RESPONSE = ["means", "covs", "weights", "bottem_lefts", "widths", "heights", "angles"]
GET_SYMBOLIC_LOCATION_REQUEST = ["object_type", "context", "name", "kitchen", "table_id", "storage"]


def round_trip(message):  # type: ignore[no-untyped-def]
    buffer = io.BytesIO()
    message.serialize(buffer)
    copy = type(message)()
    copy.deserialize(buffer.getvalue())
    return copy


def test_md5_sums_match_the_original_node() -> None:
    assert srv.GetCostmap._md5sum == "fa8128cd0094d2afeddab2bff5c491ff"
    assert srv.GetSymbolicLocation._md5sum == "f99e5ce592d1f9719ae5bfd0ede0ea32"


def test_type_names() -> None:
    assert srv.GetCostmap._type == "costmap_learning/GetCostmap"
    assert srv.GetCostmapRequest._type == "costmap_learning/GetCostmapRequest"
    assert srv.GetCostmapResponse._type == "costmap_learning/GetCostmapResponse"
    assert srv.GetSymbolicLocation._type == "costmap_learning/GetSymbolicLocation"
    assert srv.GetSymbolicLocationResponse._type == "costmap_learning/GetSymbolicLocationResponse"
    assert srv.GetCostmapGrid._type == "costmap_learning/GetCostmapGrid"
    assert srv.GetCostmap._request_class is srv.GetCostmapRequest
    assert srv.GetCostmap._response_class is srv.GetCostmapResponse


def test_fields_and_their_order_are_those_of_spec_5_1() -> None:
    assert srv.GetCostmapRequest.__slots__ == GET_COSTMAP_REQUEST
    assert srv.GetCostmapResponse.__slots__ == GET_COSTMAP_RESPONSE
    assert srv.GetCostmapResponse._slot_types[3] == "geometry_msgs/Point[]"
    assert srv.GetSymbolicLocationRequest.__slots__ == GET_SYMBOLIC_LOCATION_REQUEST
    assert srv.GetSymbolicLocationRequest._slot_types == ["string"] * 5 + ["bool"]
    assert srv.GetSymbolicLocationResponse.__slots__ == ["location"]


def test_grid_service_extends_the_costmap_request() -> None:
    assert srv.GetCostmapGridRequest.__slots__ == [*GET_COSTMAP_REQUEST, "resolution", "seat"]
    assert srv.GetCostmapGridResponse.__slots__ == [
        "resolution",
        "bottom_left",
        "rows",
        "columns",
        "values",
        "angles",
        "weights",
        "step",
    ]


def test_costmap_messages_survive_serialisation() -> None:
    from geometry_msgs.msg import Point

    request = srv.GetCostmapRequest(
        object_type="SPOON",
        placed_x_object_positions=[-0.7, -1.1],
        placed_y_object_positions=[1.2, 2.5],
        placed_object_types=["BOWL", "CUP"],
        context="TABLE-SETTING",
        name="THOMAS",
        kitchen="KITCHEN",
        table_id="rectangular_table",
        location="",
    )
    copy = round_trip(request)
    for field in GET_COSTMAP_REQUEST:
        assert list(getattr(copy, field)) == list(getattr(request, field)) or getattr(copy, field) == getattr(
            request, field
        )
    response = srv.GetCostmapResponse(
        means=[-0.7, 1.2],
        covs=[0.01, 0.001, 0.001, 0.02],
        weights=[1.0],
        bottem_lefts=[Point(x=-1.0, y=0.8, z=0.0)],
        widths=[0.6],
        heights=[0.85],
        angles=[math.pi, 0.05],
    )
    copy = round_trip(response)
    assert list(copy.means) == [-0.7, 1.2]
    assert list(copy.covs) == [0.01, 0.001, 0.001, 0.02]
    assert list(copy.angles) == [math.pi, 0.05]
    assert (copy.bottem_lefts[0].x, copy.bottem_lefts[0].y, copy.bottem_lefts[0].z) == (-1.0, 0.8, 0.0)


def test_symbolic_location_messages_survive_serialisation() -> None:
    request = srv.GetSymbolicLocationRequest("BOWL", "TABLE-SETTING", "THOMAS", "KITCHEN", "table", True)
    copy = round_trip(request)
    assert [getattr(copy, f) for f in GET_SYMBOLIC_LOCATION_REQUEST] == [
        "BOWL",
        "TABLE-SETTING",
        "THOMAS",
        "KITCHEN",
        "table",
        True,
    ]
    assert round_trip(srv.GetSymbolicLocationResponse(location="SinkDrawerLeftTop")).location == ("SinkDrawerLeftTop")


def test_grid_messages_survive_serialisation() -> None:
    from geometry_msgs.msg import Point

    response = srv.GetCostmapGridResponse(
        resolution=0.01,
        bottom_left=Point(x=-1.3, y=0.6, z=0.0),
        rows=2,
        columns=3,
        values=[0.0, 0.5, 1.0, 0.25, 0.75, 0.1],
        angles=[0.0, 0.1],
        weights=[1.0],
        step="all",
    )
    copy = round_trip(response)
    assert (copy.rows, copy.columns, list(copy.values), copy.step) == (2, 3, list(response.values), "all")


def test_generation_is_cached_and_safe_under_concurrent_first_imports(tmp_path: Path) -> None:
    env = dict(os.environ, COSTMAP_LEARNING_GENPY_CACHE=str(tmp_path), PYTHONPATH=str(SRC_DIR))
    code = (
        "import sys; from costmap_learning import srv; "
        "assert srv.GetCostmap._md5sum == 'fa8128cd0094d2afeddab2bff5c491ff'; "
        "assert 'sklearn' not in sys.modules, 'costmap_learning.srv must stay light'; "
        "print(srv.GetCostmap.__module__, srv._generated_dir())"
    )
    processes = [
        subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for _ in range(6)
    ]
    outputs = [process.communicate(timeout=120) for process in processes]
    assert [process.returncode for process in processes] == [0] * 6, [err.decode() for _, err in outputs]
    generated = [path for path in tmp_path.iterdir() if not path.name.startswith(".")]
    assert len(generated) == 1
    assert sorted(p.name for p in generated[0].iterdir()) == [
        "COMPLETE",
        "_AddDemonstrations.py",
        "_GetCostmap.py",
        "_GetCostmapGrid.py",
        "_GetSymbolicLocation.py",
        "_ModelInfo.py",
    ]
    assert not [path for path in tmp_path.iterdir() if path.name.startswith(".")], "staging dirs left behind"
    assert {out.decode().split()[0] for out, _ in outputs} == {"costmap_learning.srv._GetCostmap"}
