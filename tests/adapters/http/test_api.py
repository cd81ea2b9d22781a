"""The HTTP API (issue 13 §1, contract C7): FastAPI's TestClient over the bundled model, and a live uvicorn."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import re
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from costmap_learning.adapters.cli import main
from costmap_learning.adapters.http import ModelSource, create_app
from costmap_learning.adapters.http.app import raster_window
from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.csv_loader import DEFAULT_DATA
from costmap_learning.errors import ConfigError
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements
from costmap_learning.query.table_setting import set_table

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema is in the [test] extra")

SCHEMA_PATH = Path(__file__).resolve().parents[3] / "docs" / "query.schema.json"
ALICE = {"human": "ALICE", "context": "BREAKFAST"}
BOWL = {"object_type": "BOWL", "x": -0.65, "y": 2.22}


@pytest.fixture(scope="module")
def source(bundled_model: PlacementModel) -> ModelSource:
    return ModelSource.from_model(bundled_model)


@pytest.fixture(scope="module")
def placements(source: ModelSource) -> Placements:
    """A Python API of its own over the served model (version 1)."""
    return Placements(source.placements().model)


@pytest.fixture(scope="module")
def client(source: ModelSource) -> Iterator[TestClient]:
    with TestClient(create_app(source)) as c:
        yield c


@pytest.fixture(scope="module")
def answer_schema() -> Any:
    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    return {"$schema": schema["$schema"], "$defs": schema["$defs"], "$ref": "#/$defs/costmap_answer"}


def costmap(client: TestClient | httpx.Client, **body: Any) -> httpx.Response:
    return client.post("/api/costmap", json=body)


# -- reads ------------------------------------------------------------------------------------------------


def test_health_reports_the_model_version_and_groups(client: TestClient, bundled_model: PlacementModel) -> None:
    assert client.get("/api/health").json() == {"status": "ok", "model_version": 1, "groups": len(bundled_model.groups)}


def test_groups_list_every_group_its_items_the_methods_and_the_table(
    client: TestClient, bundled_model: PlacementModel
) -> None:
    data = client.get("/api/groups").json()
    assert [(g["kitchen"], g["human"], g["table"], g["context"]) for g in data["groups"]] == list(bundled_model.groups)
    first = data["groups"][0]
    group = next(iter(bundled_model.groups.values()))
    assert first["items"] == [{"object_type": t, "n_samples": it.n_samples} for t, it in group.items.items()]
    assert data["methods"] == [bundled_model.fit_config.method]
    assert data["table"] == {"name": "IslandArea", "x_min": -1.32, "x_max": -0.515, "y_min": 0.565, "y_max": 3.02}


def test_model_gives_each_types_components_and_footprints(client: TestClient, bundled_model: PlacementModel) -> None:
    data = client.get("/api/model", params=ALICE).json()
    key = ("KITCHEN", "ALICE", "rectangular_table", "BREAKFAST")
    group = bundled_model.groups[key]
    assert data["group"] == dict(zip(("kitchen", "human", "table", "context"), key, strict=True))
    assert sorted(data["items"]) == sorted(group.items)
    spoon = group.items["SpoonSoup"].destination
    components = data["items"]["SpoonSoup"]["components"]
    assert len(components) == spoon.n_components
    assert components[0]["mean"] == spoon.means[0].tolist()
    assert components[0]["covariance"] == spoon.covariances[0].tolist()
    assert components[0]["weight"] == float(spoon.weights[0])
    assert components[0]["orientation_mean"] == float(spoon.orientation_means[0])
    assert components[0]["orientation_variance"] == float(spoon.orientation_variances[0])
    assert data["footprints"]["PlateClassic28"] == {"shape": "disc", "length": 0.28, "width": 0.28}
    assert data["footprints"]["KnifeTable"]["shape"] == "rectangle"
    assert isinstance(data["seats"], list)
    assert data["table"]["name"] == "IslandArea"
    assert data["model_version"] == 1


def test_location_equals_the_python_api(client: TestClient, placements: Placements) -> None:
    for storage in (True, False):
        data = client.post("/api/location", json={"object_type": "spoon", "storage": storage, **ALICE}).json()
        assert data["location"] == placements.symbolic_location("spoon", storage=storage, **ALICE)
        assert data["requested_type"] == "spoon"
        assert data["object_type"] == "SpoonSoup"
        assert data["storage"] is storage


@pytest.mark.parametrize(
    "body",
    [
        pytest.param({"object_type": "SPOON"}, id="all"),
        pytest.param({"object_type": "SPOON", "placed": [BOWL]}, id="relational"),
        pytest.param({"object_type": "SPOON", "placed": [{"object_type": "SPOON", "x": -0.63, "y": 2.45}]}, id="cut"),
        pytest.param({"object_type": "CUP", "placed": [{"object_type": "TEAPOT", "x": 0.0, "y": 0.0}]}, id="ignored"),
        pytest.param({"object_type": "BOWL", "location": "IslandDrawerBottomMiddle"}, id="storage"),
        pytest.param({"object_type": "MILK", "placed": [BOWL], "equal_weights": True}, id="equal-weights"),
    ],
)
def test_costmap_equals_the_python_api_and_validates_against_the_schema(
    client: TestClient, placements: Placements, answer_schema: Any, body: dict[str, Any]
) -> None:
    response = costmap(client, **body, **ALICE)
    assert response.status_code == 200, response.text
    data = response.json()
    expected = placements.costmap(
        body["object_type"],
        placed=[(p["object_type"], p["x"], p["y"]) for p in body.get("placed", [])],
        location=body.get("location"),
        equal_weights=body.get("equal_weights", False),
        **ALICE,
    ).to_dict()
    assert data == {"requested_type": body["object_type"], **expected}
    jsonschema.Draft202012Validator(answer_schema).validate(data)


def _resolve(openapi: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    """An OpenAPI schema with its $ref (and an Optional's anyOf) followed."""
    while True:
        if "$ref" in schema:
            schema = openapi["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
        elif "anyOf" in schema:
            schema = next(s for s in schema["anyOf"] if s.get("type") != "null")
        elif schema.get("type") == "array" and "items" in schema and "properties" not in schema:
            schema = schema["items"]
        else:
            return schema


def _json_schema_fields(defs: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while True:
        if "$ref" in schema:
            schema = defs[schema["$ref"].rsplit("/", 1)[1]]
        elif schema.get("type") == "array" and "items" in schema:
            schema = schema["items"]
        else:
            return schema


def _compare(
    openapi: dict[str, Any], ours: dict[str, Any], defs: dict[str, Any], theirs: dict[str, Any], where: str
) -> None:
    ours = _resolve(openapi, ours)
    theirs = _json_schema_fields(defs, theirs)
    if "properties" not in theirs:
        return
    wanted = {k for k in theirs["properties"] if k not in ("raster", "samples")}  # the CLI's --raster/--samples
    # The same field set and required set, and neither allows others.
    assert wanted == set(ours.get("properties", {})), where
    assert set(ours.get("required", [])) == set(theirs.get("required", [])) & wanted, where
    assert ours.get("additionalProperties") is theirs.get("additionalProperties") is False, where
    for name in wanted:
        _compare(openapi, ours["properties"][name], defs, theirs["properties"][name], f"{where}.{name}")


def test_openapi_costmap_response_has_the_fields_of_the_json_schema(client: TestClient) -> None:
    openapi = client.get("/openapi.json").json()
    response = openapi["paths"]["/api/costmap"]["post"]["responses"]["200"]["content"]["application/json"]["schema"]
    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    _compare(openapi, response, schema["$defs"], schema["$defs"]["costmap_answer"], "costmap_answer")
    # every endpoint of the contract is described
    assert {
        "/api/health",
        "/api/groups",
        "/api/model",
        "/api/location",
        "/api/costmap",
        "/api/raster",
        "/api/raster.png",
        "/api/samples",
        "/api/demo",
        "/api/evaluate",
        "/api/demonstrations",
    } <= set(openapi["paths"])
    placed = _resolve(openapi, openapi["components"]["schemas"]["CostmapRequest"]["properties"]["placed"])
    assert set(placed["properties"]) == {"object_type", "x", "y"}


def test_openapi_describes_every_property_and_parameter(client: TestClient) -> None:
    openapi = client.get("/openapi.json").json()
    undescribed = [
        f"{name}.{prop}"
        for name, schema in openapi["components"]["schemas"].items()
        if name not in ("HTTPValidationError", "ValidationError")  # FastAPI's own
        for prop, field in schema.get("properties", {}).items()
        if not field.get("description")
    ]
    assert undescribed == []
    parameters = [
        f"{method.upper()} {path} {p['name']}"
        for path, ops in openapi["paths"].items()
        for method, op in ops.items()
        for p in op.get("parameters", [])
        if not p.get("description")
    ]
    assert parameters == []
    names = {p["name"] for p in openapi["paths"]["/api/demo"]["get"]["parameters"]}
    assert {"kitchen", "human", "table", "context", "method", "seed"} <= names


def test_openapi_copies_the_json_schemas_constraints(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    component = schemas["AnswerComponent"]["properties"]
    assert (component["covariance"]["minItems"], component["covariance"]["maxItems"]) == (2, 2)
    assert component["weight"]["exclusiveMinimum"] == 0 and component["weight"]["maximum"] == 1
    assert component["index"]["minimum"] == 0
    answer = schemas["CostmapAnswer"]["properties"]
    assert answer["components"]["minItems"] == 1
    assert answer["model_version"]["minimum"] == 0


def test_evaluate_has_a_response_model(client: TestClient) -> None:
    openapi = client.get("/openapi.json").json()
    schema = openapi["paths"]["/api/evaluate"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
    report = _resolve(openapi, schema)
    assert {"source", "n_rows", "folds", "held_out", "notes", "methods"} <= set(report["properties"])
    method = _resolve(openapi, report["properties"]["methods"])
    assert {"method", "log_likelihood", "coverage", "next_object", "per_type"} <= set(method["properties"])


def test_an_undocumented_answer_field_is_refused_not_passed_on(bundled_model: PlacementModel) -> None:
    class Extra(ModelSource):
        def placements(self, method: str | None = None) -> Placements:
            real = super().placements(method)

            class P:
                model = real.model

                @staticmethod
                def costmap(*args: Any, **kwargs: Any) -> Any:
                    answer = real.costmap(*args, **kwargs)

                    class A:
                        @staticmethod
                        def to_dict() -> dict[str, Any]:
                            return {**answer.to_dict(), "surprise": 1}

                    return A()

            return P()  # type: ignore[return-value]

    source = Extra(lambda _c, _p: bundled_model, methods=(bundled_model.fit_config.method,))
    with TestClient(create_app(source), raise_server_exceptions=False) as c:
        assert c.post("/api/costmap", json={"object_type": "SPOON", **ALICE}).status_code == 500


def test_docs_are_served_without_a_network_when_swagger_ui_bundle_is_installed(client: TestClient) -> None:
    pytest.importorskip("swagger_ui_bundle", reason="the PyPI package swagger-ui-bundle is not installed")
    page = client.get("/docs")
    assert page.status_code == 200
    assert "cdn.jsdelivr.net" not in page.text
    for asset in ("/_swagger/swagger-ui-bundle.js", "/_swagger/swagger-ui.css"):
        assert asset in page.text
        response = client.get(asset)
        assert response.status_code == 200 and len(response.content) > 1000, asset


def test_raster_equals_the_answers_raster(client: TestClient, placements: Placements) -> None:
    data = client.post(
        "/api/raster", json={"object_type": "SPOON", "placed": [BOWL], "resolution": 0.02, **ALICE}
    ).json()
    raster = placements.costmap("SPOON", placed=[("BOWL", -0.65, 2.22)], **ALICE).raster(0.02).to_dict()
    assert {k: data[k] for k in raster} == raster
    assert data["step"] == "relational"
    assert data["object_type"] == "SpoonSoup"


def test_raster_window_keeps_the_cells_and_pads_with_zeros(client: TestClient, placements: Placements) -> None:
    table = {"x_min": -1.32, "x_max": -0.515, "y_min": 0.565, "y_max": 3.02}
    data = client.post("/api/raster", json={"object_type": "SPOON", "resolution": 0.05, **table, **ALICE}).json()
    raster = placements.costmap("SPOON", **ALICE).raster(0.05)
    x0, y0 = data["bottom_left"]
    r = data["resolution"]
    assert x0 <= table["x_min"] < x0 + r and y0 <= table["y_min"] < y0 + r
    assert x0 + data["columns"] * r >= table["x_max"] and y0 + data["rows"] * r >= table["y_max"]
    values = np.array(data["values"]).reshape(data["rows"], data["columns"])
    for row in range(data["rows"]):
        for col in range(data["columns"]):
            cx, cy = x0 + (col + 0.5) * r, y0 + (row + 0.5) * r
            rr, cc = raster.cell_of(cx, cy)
            inside = 0 <= rr < raster.rows and 0 <= cc < raster.columns
            assert values[row, col] == (raster.values[rr, cc] if inside else 0.0)
    assert values.max() == 1.0


def test_raster_window_by_hand() -> None:
    values = np.arange(6.0).reshape(2, 3)  # rows along +y from y=1, columns along +x from x=0, cells of 1 m
    bottom_left, out = raster_window((0.0, 1.0), values, 1.0, (1.5, 4.0, 0.0, 2.0))
    assert bottom_left == (1.0, 0.0)
    assert out.tolist() == [[0.0, 0.0, 0.0], [1.0, 2.0, 0.0]]


def test_png_is_a_png_of_the_rasters_size(client: TestClient, placements: Placements) -> None:
    response = client.post("/api/raster.png", json={"object_type": "SPOON", "resolution": 0.02, **ALICE})
    assert response.status_code == 200
    assert response.headers["content-type"] == "image/png"
    png = response.content
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert png[12:16] == b"IHDR"
    width, height = struct.unpack(">II", png[16:24])
    raster = placements.costmap("SPOON", **ALICE).raster(0.02)
    assert (width, height) == (raster.columns, raster.rows)
    x, y = (float(v) for v in response.headers["x-raster-bottom-left"].split(","))
    assert (x, y) == raster.bottom_left
    assert float(response.headers["x-raster-resolution"]) == 0.02


def test_png_top_row_is_the_largest_y_and_zero_is_transparent() -> None:
    from matplotlib.image import imread

    from costmap_learning.adapters.http.app import _png

    values = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]])  # row 0 is the lowest y
    image = imread(io.BytesIO(_png(values)), format="png")
    assert image.shape == (2, 3, 4)
    assert image[0, :, 3].tolist() == [1.0, 1.0, 0.0]  # the top image row is raster row 1
    assert image[1, :, 3].tolist() == [0.0, 0.0, 0.0]
    assert not np.array_equal(image[0, 0, :3], image[0, 1, :3])  # 1.0 and 0.5 get different colours


def test_samples_equal_the_answers_samples(client: TestClient, placements: Placements) -> None:
    data = client.post(
        "/api/samples", json={"object_type": "SPOON", "placed": [BOWL], "n": 25, "seed": 3, **ALICE}
    ).json()
    poses, components = placements.costmap("SPOON", placed=[("BOWL", -0.65, 2.22)], **ALICE).sample_with_components(
        25, 3
    )
    assert [[s["x"], s["y"], s["yaw"]] for s in data["samples"]] == poses.tolist()
    assert [s["component"] for s in data["samples"]] == components.tolist()


def test_demo_equals_set_table(client: TestClient, placements: Placements) -> None:
    data = client.get("/api/demo", params={**ALICE, "seed": 4}).json()
    setting = set_table(placements, seed=4, **ALICE)
    assert [(s["object_type"], s["x"], s["y"], s["yaw"], s["component"]) for s in data["steps"]] == [
        (s.object_type, s.x, s.y, s.yaw, s.component) for s in setting.steps
    ]
    assert data["complete"] is setting.complete
    assert [s["reason"] for s in data["stopped"]] == [s.reason.value for s in setting.stopped]


def test_api_paths_never_fall_through_to_the_viewer(client: TestClient) -> None:
    response = client.get("/api/costmap")  # a POST route
    assert response.status_code == 405
    assert response.headers["allow"] == "POST"
    assert "use POST" in response.json()["detail"]
    assert client.post("/api/health").status_code == 405
    response = client.get("/api/no-such-thing")
    assert response.status_code == 404
    assert response.headers["content-type"].startswith("application/json")
    assert "no API endpoint /api/no-such-thing" in response.json()["detail"]
    assert client.get("/api/health").status_code == 200
    assert client.get("/").status_code == 200


def test_static_viewer_is_served_at_the_root(client: TestClient) -> None:
    response = client.get("/")
    assert response.status_code == 200
    assert "text/html" in response.headers["content-type"]


# -- evaluate ---------------------------------------------------------------------------------------------


class _Report:
    def __init__(self, methods: Any) -> None:
        self.methods = list(methods)

    def to_dict(self, *, per_type: bool = False) -> dict[str, Any]:
        summary = {"n": 0, "mean": None, "median": None, "worst": None}
        nxt = {"n": 0, "unanswered": 0, "median_m": None, "p90_m": None, "within": {}}
        scores = {
            "log_likelihood": summary,
            "coverage": None,
            "yaw_log_likelihood": summary,
            "next_object": nxt,
        }
        method = {
            **scores,
            "yaw_log_likelihood_symmetric": summary,
            "k_recovery": None,
            "k_misses": [],
            "unscored": 0,
        }
        return {
            "source": "fake",
            "n_rows": 0,
            "folds": 5,
            "held_out": 0,
            "next_object_protocol": "episode",
            "nearby_radius_m": 0.35,
            "notes": [],
            "methods": [
                {**method, "method": m, "per_type": {"T": {**scores, "symmetric": False}} if per_type else {}}
                for m in self.methods
            ],
        }


def test_evaluate_is_computed_once_and_cached(bundled_model: PlacementModel) -> None:
    calls: list[Any] = []

    def evaluate(demos: Any, **kwargs: Any) -> _Report:
        calls.append((demos.n_rows, kwargs))
        return _Report(kwargs["methods"])

    source = ModelSource(lambda _c, _p: bundled_model, demonstrations=lambda: _demos())
    with TestClient(create_app(source, evaluate=evaluate)) as c:
        first = c.get("/api/evaluate").json()
        assert c.get("/api/evaluate").json() == first
    assert len(calls) == 1
    assert first == _Report(source.methods).to_dict(per_type=True)
    assert calls[0][1]["config"] is source.config


def _demos() -> Any:
    from costmap_learning.demonstrations.csv_loader import load_demonstrations

    return load_demonstrations(None)[0]


def test_evaluate_runs_the_packages_evaluate(bundled_model: PlacementModel) -> None:
    demos = _demos()
    one_group = demos.select((demos.human == "ALICE") & (demos.context == "BREAKFAST"))
    config = Config(fit=dataclasses.replace(Config().fit, method="thesis"))
    source = ModelSource(
        lambda _c, _p: bundled_model,
        config,
        methods=("thesis",),
        demonstrations=lambda: one_group,
        source_name="bundled demonstrations",
    )
    with TestClient(create_app(source)) as c:
        report = c.get("/api/evaluate").json()
    assert [m["method"] for m in report["methods"]] == ["thesis"]
    assert report["n_rows"] == one_group.n_rows
    assert report["folds"] == 5
    assert report["source"] == "bundled demonstrations"  # the source's name reaches the report
    assert "SpoonSoup" in report["methods"][0]["per_type"]


def test_evaluate_without_demonstrations_is_501(client: TestClient) -> None:
    response = client.get("/api/evaluate")
    assert response.status_code == 501
    assert "--data or --store" in response.json()["detail"]


# -- errors -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"object_type": "TEAPOT", **ALICE}, 404, "unknown object type 'TEAPOT'"),
        ({"object_type": "SPOON", "human": "ALICEE", "context": "BREAKFAST"}, 404, "did you mean 'ALICE'"),
        ({"object_type": "SPOON"}, 404, "no human given"),
        ({"object_type": "SPOON", "method": "bogus", **ALICE}, 400, "unknown method 'bogus'"),
        (
            {"object_type": "SPOON", "placed": [{"object_type": "BOWL", "x": 1e9, "y": 2.0}], **ALICE},
            400,
            "not a physical",
        ),
        ({"object_type": "SPOON", "placed": [{"object_type": "BOWL", "x": "a", "y": 2.0}], **ALICE}, 422, "placed.0.x"),
        (
            {"object_type": "SPOON", "placed": [{"object_type": "BOWL", "x": 1.0}], **ALICE},
            422,
            "placed.0.y: Field required",
        ),
        ({"object_type": "SPOON", "colour": "red", **ALICE}, 422, "colour"),
        ({"object_type": "", **ALICE}, 422, "object_type"),
        ({"object_type": "S" * 300, **ALICE}, 422, "object_type"),
        ({"object_type": "SPOON", "seat": 3, **ALICE}, 400, "seat must be an integer in 0..2 (the group has 3 seats)"),
        ({"object_type": "SPOON", "seat": -1, **ALICE}, 422, "seat"),
    ],
)
def test_bad_requests_get_the_packages_message(
    client: TestClient, body: dict[str, Any], status: int, message: str
) -> None:
    response = costmap(client, **body)
    assert response.status_code == status, response.text
    assert message in response.json()["detail"]


def test_a_model_without_seats_refuses_a_seat() -> None:
    from costmap_learning.model.cache import fit_from_file

    model, _ = fit_from_file(None, Config(fit=FitConfig(method="regularised")))
    with TestClient(create_app(ModelSource.from_model(model))) as c:
        assert costmap(c, object_type="SPOON", **ALICE).status_code == 200
        response = costmap(c, object_type="SPOON", seat=0, **ALICE)
    assert response.status_code == 400, response.text
    assert "has no seats" in response.json()["detail"]


def test_nan_coordinates_are_400(client: TestClient) -> None:
    text = (
        '{"object_type": "SPOON", "human": "ALICE", "context": "BREAKFAST", '
        '"placed": [{"object_type": "BOWL", "x": NaN, "y": 1}]}'
    )
    response = client.post("/api/costmap", content=text, headers={"content-type": "application/json"})
    assert response.status_code == 400
    assert "finite" in response.json()["detail"]


def test_not_json_is_422(client: TestClient) -> None:
    response = client.post("/api/costmap", content=b"{nope", headers={"content-type": "application/json"})
    assert response.status_code == 422
    assert "JSON" in response.json()["detail"]


def test_no_free_placement_is_409(client: TestClient, bundled_model: PlacementModel) -> None:
    means = (
        bundled_model.groups[("KITCHEN", "ALICE", "rectangular_table", "BREAKFAST")]
        .items["SpoonSoup"]
        .destination.means
    )
    placed = [{"object_type": "SPOON", "x": float(x), "y": float(y)} for x, y in means]
    response = costmap(client, object_type="SPOON", placed=placed, **ALICE)
    assert response.status_code == 409
    assert "no free placement left" in response.json()["detail"]


def test_unknown_group_in_model_is_404(client: TestClient) -> None:
    response = client.get("/api/model", params={"human": "CAROL", "context": "BREAKFAST"})
    assert response.status_code == 404
    assert "unknown human 'CAROL'" in response.json()["detail"]


def test_raster_cells_are_capped(bundled_model: PlacementModel) -> None:
    with TestClient(create_app(ModelSource.from_model(bundled_model), max_grid_cells=500)) as c:
        response = c.post("/api/raster", json={"object_type": "SPOON", "resolution": 0.01, **ALICE})
        assert response.status_code == 400
        assert "more than the server's cap of 500" in response.json()["detail"]
        assert "or coarser" in response.json()["detail"]
        window = {"x_min": -100.0, "x_max": 100.0, "y_min": -100.0, "y_max": 100.0}
        response = c.post("/api/raster.png", json={"object_type": "SPOON", "resolution": 0.5, **window, **ALICE})
        assert response.status_code == 400
        assert "the window" in response.json()["detail"]
        # a coarse grid fits
        assert c.post("/api/raster", json={"object_type": "SPOON", "resolution": 0.2, **ALICE}).status_code == 200


@pytest.mark.parametrize(
    "extra",
    [
        {"resolution": 1e-300},
        {"resolution": 5e-324},
        {"resolution": 1e-200, "x_min": -1.0, "x_max": 1.0, "y_min": -1.0, "y_max": 1.0},
    ],
    ids=["1e-300", "5e-324", "1e-200-window"],
)
def test_tiny_resolutions_are_400_not_an_overflow(client: TestClient, extra: dict[str, float]) -> None:
    for path in ("/api/raster", "/api/raster.png"):
        response = client.post(path, json={"object_type": "SPOON", **ALICE, **extra})
        assert response.status_code == 400, response.text
        detail = response.json()["detail"]
        assert "more than the server's cap" in detail
        assert "or coarser" in detail
    assert client.get("/api/health").status_code == 200


def test_the_advice_never_exceeds_the_coarsest_resolution(bundled_model: PlacementModel) -> None:
    with TestClient(create_app(ModelSource.from_model(bundled_model), max_grid_cells=500)) as c:
        window = {"x_min": -100.0, "x_max": 100.0, "y_min": -100.0, "y_max": 100.0}
        response = c.post("/api/raster", json={"object_type": "SPOON", "resolution": 0.01, **window, **ALICE})
        assert response.status_code == 400
        detail = response.json()["detail"]
        assert "too large for the cap even at 1 m" in detail, detail
        assert "or coarser" not in detail


def test_the_advised_resolution_fits_the_cap(bundled_model: PlacementModel) -> None:
    with TestClient(create_app(ModelSource.from_model(bundled_model), max_grid_cells=500)) as c:
        body = {"object_type": "SPOON", "resolution": 0.001, **ALICE}
        detail = c.post("/api/raster", json=body).json()["detail"]
        advised = float(re.search(r"ask for ([0-9.e+-]+) m or coarser", detail).group(1))  # type: ignore[union-attr]
        assert advised <= 1.0
        assert c.post("/api/raster", json={**body, "resolution": advised}).status_code == 200


def test_rasters_wait_for_a_free_slot_then_503(bundled_model: PlacementModel) -> None:
    app = create_app(ModelSource.from_model(bundled_model), max_concurrent_grids=1, grid_wait=0.2)
    with TestClient(app) as c:
        body = {"object_type": "SPOON", "resolution": 0.05, **ALICE}
        assert app.state.grid_slots.acquire(timeout=1)  # as if another raster were being computed
        try:
            response = c.post("/api/raster", json=body)
            assert response.status_code == 503
            assert "busy" in response.json()["detail"]
        finally:
            app.state.grid_slots.release()
        assert c.post("/api/raster", json=body).status_code == 200


def test_raster_window_needs_all_four_bounds(client: TestClient) -> None:
    response = client.post("/api/raster", json={"object_type": "SPOON", "x_min": 0.0, **ALICE})
    assert response.status_code == 400
    assert "all four" in response.json()["detail"]
    response = client.post(
        "/api/raster", json={"object_type": "SPOON", "x_min": 1, "x_max": 0, "y_min": 0, "y_max": 1, **ALICE}
    )
    assert response.status_code == 400


def test_samples_are_capped(client: TestClient) -> None:
    response = client.post("/api/samples", json={"object_type": "SPOON", "n": 10_001, **ALICE})
    assert response.status_code == 422
    assert "n: Input should be less than or equal to 10000" in response.json()["detail"]


def test_bodies_over_the_cap_are_413(bundled_model: PlacementModel) -> None:
    with TestClient(create_app(ModelSource.from_model(bundled_model), max_body_bytes=2000)) as c:
        placed = [BOWL] * 100
        response = costmap(c, object_type="SPOON", placed=placed, **ALICE)
        assert response.status_code == 413
        assert "larger than 2000 bytes" in response.json()["detail"]

        def chunks() -> Iterator[bytes]:  # no Content-Length: the body is counted as it arrives
            yield json.dumps({"object_type": "SPOON", **ALICE, "placed": placed}).encode()

        response = c.post("/api/costmap", content=chunks(), headers={"content-type": "application/json"})
        assert response.status_code == 413
        assert costmap(c, object_type="SPOON", placed=[BOWL], **ALICE).status_code == 200


def test_a_bug_is_a_500_and_the_app_keeps_serving(bundled_model: PlacementModel) -> None:
    class Broken(ModelSource):
        def placements(self, method: str | None = None) -> Placements:
            if method == "thesis":
                raise RuntimeError("boom")
            return super().placements(method)

    regularised = Config(fit=FitConfig(method="regularised"))
    source = Broken(lambda _c, _p: bundled_model, regularised, methods=("regularised", "thesis"))
    with TestClient(create_app(source), raise_server_exceptions=False) as c:
        response = costmap(c, object_type="SPOON", method="thesis", **ALICE)
        assert response.status_code == 500
        assert "internal error (RuntimeError)" in response.json()["detail"]
        assert costmap(c, object_type="SPOON", **ALICE).status_code == 200


# -- writes: token and store ------------------------------------------------------------------------------


def _rows(n: int) -> list[dict[str, str]]:
    with DEFAULT_DATA.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in row.items() if k != "episode"} for row in rows[:n]]


def test_writes_need_the_token(bundled_model: PlacementModel) -> None:
    with TestClient(create_app(ModelSource.from_model(bundled_model), token="s3cret-token")) as c:
        body = {"rows": _rows(1)}
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic s3cret-token"}):
            response = c.post("/api/demonstrations", json=body, headers=headers)
            assert response.status_code == 401, headers
            assert "Bearer" in response.json()["detail"]
        response = c.post("/api/demonstrations", json=body, headers={"Authorization": "Bearer s3cret-token"})
        assert response.status_code == 400  # authorised, but this server has no store
        assert "--store" in response.json()["detail"]
        # reads need no token
        assert costmap(c, object_type="SPOON", **ALICE).status_code == 200


def test_demonstrations_are_added_to_the_store_and_refitted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from costmap_learning.store import open_store

    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "cache"))
    config = Config()
    with open_store(f"sqlite:///{tmp_path / 'demos.db'}") as store:
        store.import_csv(DEFAULT_DATA)
        source = ModelSource.from_store(store, config)
        with contextlib.closing(source), TestClient(create_app(source, token="tok-tok-tok")) as c:
            auth = {"Authorization": "Bearer tok-tok-tok"}
            assert c.get("/api/health").json()["model_version"] == 1
            before = store.revision()
            rows: list[dict[str, Any]] = [dict(r) for r in _rows(3)]
            rows[0]["to-x"] = -0.66  # a number is taken as its decimal text
            response = c.post("/api/demonstrations", json={"rows": rows, "episode": "http-1"}, headers=auth)
            assert response.status_code == 200, response.text
            assert response.json() == {"added": 3, "revision": store.revision()}
            assert store.revision() > before
            assert source.wait_for_refit(timeout=300)
            assert c.get("/api/health").json()["model_version"] == 2
            assert costmap(c, object_type="SPOON", **ALICE).json()["model_version"] == 2

            bad = [dict(r) for r in _rows(2)]
            bad[1]["to-y"] = "north"
            revision = store.revision()
            response = c.post("/api/demonstrations", json={"rows": bad}, headers=auth)
            assert response.status_code == 400
            assert "row 1" in response.json()["detail"] and "to-y" in response.json()["detail"]
            assert store.revision() == revision  # all or nothing


# -- a live server ----------------------------------------------------------------------------------------


def test_live_server_answers_every_endpoint(live_server: Any, placements: Placements) -> None:
    with httpx.Client(base_url=live_server.url, timeout=120) as c:
        assert c.get("/api/health").json()["status"] == "ok"
        assert c.get("/api/groups").json()["methods"][0] == "place_settings"  # the default method first
        assert c.get("/api/model", params=ALICE).status_code == 200
        assert c.post("/api/location", json={"object_type": "BOWL", "storage": True, **ALICE}).status_code == 200
        data = costmap(c, object_type="SPOON", placed=[BOWL], **ALICE).json()
        expected = placements.costmap("SPOON", placed=[("BOWL", -0.65, 2.22)], **ALICE).to_dict()
        assert data == {"requested_type": "SPOON", **expected}
        assert c.post("/api/raster", json={"object_type": "SPOON", "resolution": 0.05, **ALICE}).status_code == 200
        assert c.post("/api/raster.png", json={"object_type": "SPOON", **ALICE}).content[:4] == b"\x89PNG"
        assert len(c.post("/api/samples", json={"object_type": "SPOON", "n": 3, **ALICE}).json()["samples"]) == 3
        assert c.get("/api/demo", params=ALICE).json()["complete"] is True
        assert c.get("/").status_code == 200
        assert c.get("/docs").status_code == 200
        assert c.post("/api/demonstrations", json={"rows": _rows(1)}).status_code == 400  # no store: told so
    log = live_server.log.read_text()
    assert "default_demonstrations.csv" in log  # the loader's one-line summary
    assert "serving 4 groups" in log


def test_live_server_survives_a_burst_of_bad_requests(live_server: Any) -> None:
    bad: list[dict[str, Any]] = [
        {"content": b"{not json"},
        {"content": b"\xff\xfe\x00garbage"},
        {"json": {"object_type": "TEAPOT", **ALICE}},
        {"json": {"object_type": "SPOON", "placed": [{"object_type": "BOWL", "x": 1e308, "y": 0}], **ALICE}},
        {"json": {"object_type": "SPOON", "placed": "BOWL", **ALICE}},
        {"json": [1, 2, 3]},
        {"content": b'{"object_type": "SPOON", "placed": [{"object_type": "BOWL", "x": NaN, "y": Infinity}]}'},
        {"content": b"[" * 100_000},
        {"content": b"x" * 1_100_000},
    ]
    errors: list[int] = []

    def burst() -> None:
        with httpx.Client(base_url=live_server.url, timeout=120) as c:
            for kwargs in bad * 3:
                headers = {"content-type": "application/json"}
                errors.append(c.post("/api/costmap", headers=headers, **kwargs).status_code)

    threads = [threading.Thread(target=burst) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(errors) == 4 * 3 * len(bad)
    assert all(400 <= code < 500 for code in errors), sorted(set(errors))
    assert 413 in errors
    with httpx.Client(base_url=live_server.url, timeout=120) as c:
        assert costmap(c, object_type="SPOON", **ALICE).status_code == 200
        assert c.get("/api/health").json()["status"] == "ok"


def test_live_server_with_a_model_file_and_a_token(
    tmp_path: Path, bundled_model: PlacementModel, live_server_factory: Any
) -> None:
    from costmap_learning.model.persistence import save_model

    path = save_model(bundled_model, tmp_path / "bundled.model.json")
    with live_server_factory("--model", str(path), env={"COSTMAP_LEARNING_TOKEN": "env-token-123"}) as server:
        with httpx.Client(base_url=server.url, timeout=120) as c:
            assert c.post("/api/demonstrations", json={"rows": _rows(1)}).status_code == 401
            ok = c.post(
                "/api/demonstrations", json={"rows": _rows(1)}, headers={"Authorization": "Bearer env-token-123"}
            )
            assert ok.status_code == 400  # authorised; a model file has no store
            assert c.get("/api/evaluate").status_code == 501


# -- the serve command ------------------------------------------------------------------------------------


def test_serve_binds_to_loopback_by_default() -> None:
    from costmap_learning.adapters.cli import build_parser

    args = build_parser().parse_args(["serve"])
    assert (args.host, args.port, args.token, args.store) == ("127.0.0.1", 8000, None, None)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--data", "a.csv", "--model", "b.json"], "give one of --data, --model and --store"),
        (["--data", "/nonexistent/demos.csv"], "/nonexistent/demos.csv"),
        (["--token", " "], "--token must not be empty"),
    ],
)
def test_serve_refuses_bad_arguments_with_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["serve", *argv, "--port", "0"]) == 2
    assert message in capsys.readouterr().err


def test_serve_refuses_an_unknown_method(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["serve", "--method", "thesiss"])
    assert exit_info.value.code == 2
    assert "did you mean 'thesis'?" in capsys.readouterr().err


def test_serve_help_lists_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["serve", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for option in ("--data", "--model", "--store", "--host", "--port", "--config", "--method", "--token"):
        assert option in text


# -- methods and seats ------------------------------------------------------------------------------------


def test_each_method_is_fitted_once_on_first_use(bundled_model: PlacementModel) -> None:
    fitted: list[str] = []

    def fit(config: Config, _progress: Any) -> PlacementModel:
        fitted.append(config.fit.method)
        return bundled_model

    source = ModelSource(fit, Config(fit=FitConfig(method="regularised")), methods=("regularised", "thesis"))
    with TestClient(create_app(source)) as c:
        assert c.get("/api/groups").json()["methods"] == ["regularised", "thesis"]
        assert fitted == ["regularised"]
        for _ in range(3):
            assert costmap(c, object_type="SPOON", method="THESIS", **ALICE).status_code == 200
        assert c.get("/api/model", params={**ALICE, "method": "thesis"}).json()["method"] == "thesis"
        assert c.get("/api/model", params=ALICE).json()["method"] == "regularised"
    assert fitted == ["regularised", "thesis"]


def test_the_default_method_must_be_served() -> None:
    with pytest.raises(ConfigError, match=r"default method 'place_settings' .* served methods \['regularised'\]"):
        ModelSource(lambda _c, _p: None, Config(), methods=("regularised",))  # type: ignore[arg-type,return-value]


def test_seats_of_a_place_settings_group_are_listed(source: ModelSource) -> None:
    from types import SimpleNamespace

    from costmap_learning.adapters.http.app import _seats

    seat = SimpleNamespace(x=-0.55, y=1.2, facing=3.14, side="near", n_settings=4, weight=0.5)
    group = SimpleNamespace(seats=SimpleNamespace(seats=(seat, seat)))
    assert _seats(group) == [
        {"name": f"near {i}", "x": -0.55, "y": 1.2, "facing": 3.14, "side": "near", "n_settings": 4, "weight": 0.5}
        for i in range(2)
    ]
    assert _seats(SimpleNamespace(seats=None)) == []


def _wait_for_version(client: httpx.Client, version: int, timeout: float = 300.0) -> int:
    deadline = time.monotonic() + timeout
    while True:
        current = int(client.get("/api/health").json()["model_version"])
        if current >= version or time.monotonic() > deadline:
            return current
        time.sleep(0.5)


def test_live_server_with_a_store_learns_from_both_writers(tmp_path: Path, live_server_factory: Any) -> None:
    from costmap_learning.store import open_store

    url = f"sqlite:///{tmp_path / 'demos.db'}"
    with open_store(url) as store:
        store.import_csv(DEFAULT_DATA)
    with live_server_factory("--store", url, "--token", "tok-tok-tok") as server:
        with httpx.Client(base_url=server.url, timeout=120) as c:
            assert c.get("/api/health").json()["model_version"] == 1
            auth = {"Authorization": "Bearer tok-tok-tok"}
            response = c.post("/api/demonstrations", json={"rows": _rows(2), "episode": "e-http"}, headers=auth)
            assert response.status_code == 200, response.text
            assert response.json()["added"] == 2
            assert _wait_for_version(c, 2) == 2
            with open_store(url) as other:  # another writer (e.g. `costmap-learning add`): found by polling
                other.add_rows(_rows(1), source="test", episode="e-other")
            assert _wait_for_version(c, 3) == 3
            assert costmap(c, object_type="SPOON", **ALICE).json()["model_version"] == 3


def test_a_place_settings_model_lists_its_seats_and_answers_for_a_seat() -> None:
    from costmap_learning.model.fitting import fit_model

    demos = _demos()
    one_group = demos.select((demos.human == "ALICE") & (demos.context == "BREAKFAST"))
    fit = dataclasses.replace(Config().fit, method="place_settings", n_jobs=1)
    source = ModelSource.from_model(fit_model(one_group, fit))
    placements = Placements(source.placements().model)
    with TestClient(create_app(source)) as c:
        seats = c.get("/api/model", params=ALICE).json()["seats"]
        group = source.placements().model.groups[("KITCHEN", "ALICE", "rectangular_table", "BREAKFAST")]
        assert group.seats is not None
        assert [(s["x"], s["y"], s["facing"]) for s in seats] == [(f.x, f.y, f.facing) for f in group.seats.seats]
        data = costmap(c, object_type="SPOON", seat=1, **ALICE).json()
        assert data == {"requested_type": "SPOON", **placements.costmap("SPOON", seat=1, **ALICE).to_dict()}
