"""The HTTP API (FastAPI): a thin translation of JSON requests into core calls and of the answers back.

Every route is a plain ``def``: queries are CPU-bound, and FastAPI runs such routes in its thread pool. The
models come from an injected :class:`~costmap_learning.adapters.http.source.ModelSource`. Errors are
answered, never raised to the server:

- 400 with the package's message for a bad value (NaN, an unknown method, a raster too fine, ...);
- 404 for an unknown group name or object type (the message lists the known ones);
- 409 when no free placement is left (an answer, "nowhere", as exit code 3 of the CLI);
- 401 for a write without the configured token, 413 for a body over the size cap, 422 for a body of the
  wrong shape (``detail`` names the field), 501 for an endpoint whose feature is not available, 503 when
  the raster slots stay busy;
- 500 with a short message for a bug (logged with its traceback); the worker keeps serving.
"""

from __future__ import annotations

import hmac
import io
import logging
import math
import threading
from collections.abc import Awaitable, Callable, MutableMapping
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import Depends, FastAPI, Header, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute

from costmap_learning._version import __version__
from costmap_learning.adapters.http import schemas
from costmap_learning.adapters.http.source import ModelSource, Served
from costmap_learning.errors import (
    CostmapLearningError,
    NoFreePlacementError,
    QueryError,
    UnknownNameError,
    UnknownObjectTypeError,
    clip,
)
from costmap_learning.geometry import TablePose
from costmap_learning.query import CostmapAnswer
from costmap_learning.query.table_frame import TableFramePlacements

__all__ = ["MAX_BODY_BYTES", "MAX_GRID_CELLS", "STATIC_DIR", "create_app", "raster_window"]

_log = logging.getLogger(__name__)

MAX_BODY_BYTES = 1_000_000
"""Largest request body, bytes; a larger one is refused with 413."""

MAX_GRID_CELLS = 1_000_000
"""Most cells of one raster (the ROS node's ``~max_grid_cells`` default)."""

MAX_RESOLUTION = schemas.MAX_RESOLUTION
"""The coarsest raster resolution a request may ask for, metres."""

STATIC_DIR = Path(__file__).resolve().parent / "static"
"""The viewer's files, served at ``/``."""

_METHOD_TEXT = "Fitting method (one of /api/groups' methods; default: the server's)."

_ERRORS = {401: "no or wrong token", 404: "unknown group or type", 409: "no free placement left"}
_ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": schemas.Error, "description": text}
    for code, text in {
        400: "a bad value, with the package's message",
        404: _ERRORS[404],
        409: _ERRORS[409],
        413: "request body too large",
        422: "a body of the wrong shape; detail names the field",
    }.items()
}


# -- request size cap -------------------------------------------------------------------------------------

ASGIApp = Callable[
    [MutableMapping[str, Any], Callable[[], Awaitable[Any]], Callable[[Any], Awaitable[None]]], Awaitable[None]
]


class BodySizeLimit:
    """ASGI middleware that answers 413 to a request whose body is larger than ``max_bytes``.

    A declared ``Content-Length`` over the cap is refused before the body is read; a chunked body is read
    up to the cap and refused as soon as it exceeds it.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(
        self,
        scope: MutableMapping[str, Any],
        receive: Callable[[], Awaitable[Any]],
        send: Callable[[Any], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None:
            try:
                too_large = int(declared) > self.max_bytes
            except ValueError:
                too_large = False
            if too_large:
                await self._refuse(send)
                return
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._refuse(send)
                return
            chunks.append(chunk)
            more = bool(message.get("more_body", False))
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Any:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Callable[[Any], Awaitable[None]]) -> None:
        response = JSONResponse(
            {"detail": f"request body larger than {self.max_bytes} bytes; send less (e.g. fewer rows per request)"},
            status_code=413,
        )
        await response({"type": "http"}, _no_receive, send)


async def _no_receive() -> Any:  # pragma: no cover - a JSONResponse never reads the request
    return {"type": "http.disconnect"}


# -- translation helpers ----------------------------------------------------------------------------------


def _status(exc: CostmapLearningError) -> int:
    if isinstance(exc, NoFreePlacementError):
        return 409
    if isinstance(exc, (UnknownNameError, UnknownObjectTypeError)):
        return 404
    return 400


def _field(loc: Any) -> str:
    return ".".join(str(part) for part in loc) if isinstance(loc, (list, tuple)) else str(loc)


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for error in exc.errors()[:5]:
        where = _field(error.get("loc", ()))
        text = str(error.get("msg", "invalid"))
        if "input" in error and error.get("type") not in ("missing",):
            text += f", got {clip(error['input'])}"
        parts.append(f"{where}: {text}")
    more = len(exc.errors()) - 5
    return "; ".join(parts) + (f"; and {more} more" if more > 0 else "")


def _names(request: schemas._Query) -> dict[str, str]:
    return {"kitchen": request.kitchen, "human": request.human, "table": request.table, "context": request.context}


def _costmap(placements: Served, request: schemas.CostmapRequest) -> CostmapAnswer:
    return placements.costmap(
        request.object_type,
        location=request.location,
        placed=[(p.object_type, p.x, p.y) for p in request.placed],
        equal_weights=request.equal_weights,
        seat=request.seat,
        kitchen=request.kitchen,
        human=request.human,
        table=request.table,
        context=request.context,
    )


def _cells_along(length: float, resolution: float) -> float:
    """Cells of ``resolution`` along ``length``, as a float: inf when the count overflows."""
    try:
        q = length / resolution
    except (OverflowError, ZeroDivisionError):
        return math.inf
    if not math.isfinite(q):
        return math.inf
    return max(1.0, float(math.ceil(q - 1e-9)))


def _box_extent(answer: CostmapAnswer) -> tuple[float, float]:
    """Width and height (metres) of the union of the answer's boxes."""
    x0 = min(c.box.x for c in answer.components)
    y0 = min(c.box.y for c in answer.components)
    width = max(c.box.x + c.box.width for c in answer.components) - x0
    height = max(c.box.y + c.box.height for c in answer.components) - y0
    return width, height


def _grid_cells(extent: tuple[float, float], resolution: float) -> float:
    return _cells_along(extent[0], resolution) * _cells_along(extent[1], resolution)


def raster_cells(answer: CostmapAnswer, resolution: float) -> float:
    """Cells of the answer's raster at ``resolution`` (the union of its boxes), as a float (may be inf)."""
    return _grid_cells(_box_extent(answer), resolution)


def _check_cells(extent: tuple[float, float], resolution: float, max_cells: int, what: str) -> None:
    """Raise QueryError when a grid over ``extent`` (metres) at ``resolution`` has more cells than the cap.

    The count is a float (inf where it overflows), so no resolution gives an OverflowError. The advice is
    a resolution that fits the cap, rounded up, never above the largest a request may ask for
    (:data:`MAX_RESOLUTION`); where even that does not fit, the message says that the area is too large.
    """
    cells = _grid_cells(extent, resolution)
    if cells <= max_cells:
        return
    count = f"{cells:.3g}" if math.isfinite(cells) else "more than 1e308"
    message = f"resolution {resolution:g} m gives {count} cells over {what}, more than the server's cap of {max_cells}"
    if _grid_cells(extent, MAX_RESOLUTION) > max_cells:
        raise QueryError(f"{message}; {what} is too large for the cap even at {MAX_RESOLUTION:g} m (the coarsest)")
    needed = MAX_RESOLUTION
    if math.isfinite(cells):
        needed = min(MAX_RESOLUTION, resolution * math.sqrt(cells / max_cells))
    needed = _round_up(needed)
    while needed < MAX_RESOLUTION and _grid_cells(extent, needed) > max_cells:
        needed = min(MAX_RESOLUTION, _round_up(needed * 1.01))
    raise QueryError(f"{message}; ask for {needed:g} m or coarser")


def _round_up(value: float) -> float:
    """``value`` rounded up to 3 significant digits."""
    if value <= 0.0 or not math.isfinite(value):
        return value
    scale = 10.0 ** (math.floor(math.log10(value)) - 2)
    return math.ceil(value / scale - 1e-9) * scale


def raster_window(
    bottom_left: tuple[float, float],
    values: np.ndarray,
    resolution: float,
    window: tuple[float, float, float, float],
) -> tuple[tuple[float, float], np.ndarray]:
    """Re-frame a raster to cover ``window`` = (x_min, x_max, y_min, y_max), on the raster's own cell grid.

    Cells of the window outside the raster are 0 (the density is 0 outside every component's box); cells
    inside keep their values, so a window never changes a value, only which cells are sent.

    Returns
    -------
    bottom_left : (float, float)
        The corner of the first cell, ``bottom_left + (c0, r0) * resolution`` for integers c0, r0.
    values : ndarray, shape (rows, columns)
        Rows along +y, columns along +x.
    """
    x_min, x_max, y_min, y_max = window
    x0, y0 = bottom_left
    c0 = math.floor((x_min - x0) / resolution + 1e-9)
    c1 = max(c0 + 1, math.ceil((x_max - x0) / resolution - 1e-9))
    r0 = math.floor((y_min - y0) / resolution + 1e-9)
    r1 = max(r0 + 1, math.ceil((y_max - y0) / resolution - 1e-9))
    out = np.zeros((r1 - r0, c1 - c0))
    rows, columns = values.shape
    src_r = slice(max(r0, 0), min(r1, rows))
    src_c = slice(max(c0, 0), min(c1, columns))
    if src_r.start < src_r.stop and src_c.start < src_c.stop:
        out[src_r.start - r0 : src_r.stop - r0, src_c.start - c0 : src_c.stop - c0] = values[src_r, src_c]
    return (x0 + c0 * resolution, y0 + r0 * resolution), out


def _png(values: np.ndarray) -> bytes:
    """The raster as a PNG: viridis colours, transparent where the density is 0; the top image row is +y."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib import colormaps
    from matplotlib.image import imsave

    rgba = colormaps["viridis"](np.clip(values, 0.0, 1.0))
    rgba[..., 3] = np.where(values > 0.0, 1.0, 0.0)
    buffer = io.BytesIO()
    imsave(buffer, rgba[::-1], format="png")
    return buffer.getvalue()


# -- the app ----------------------------------------------------------------------------------------------


def create_app(
    source: ModelSource,
    *,
    token: str | None = None,
    max_body_bytes: int = MAX_BODY_BYTES,
    max_grid_cells: int = MAX_GRID_CELLS,
    max_concurrent_grids: int = 2,
    grid_wait: float = 2.0,
    static_dir: Path | None = STATIC_DIR,
    evaluate: Callable[..., Any] | None = None,
) -> FastAPI:
    """The FastAPI app over ``source``.

    Parameters
    ----------
    source : ModelSource
        The served models.
    token : str, optional
        When given, ``POST /api/demonstrations`` needs ``Authorization: Bearer <token>``.
    max_body_bytes : int
        Larger request bodies are refused with 413.
    max_grid_cells : int
        Rasters (JSON and PNG) of more cells are refused with 400, naming the resolution that fits.
    max_concurrent_grids, grid_wait : int, float
        At most this many rasters are computed at once (as the node's ``~max_concurrent_grids``); another
        waits up to ``grid_wait`` seconds and is then refused with 503.
    static_dir : path, optional
        The viewer's files, served at ``/`` when the directory exists.
    evaluate : callable, optional
        ``evaluate(demonstrations, methods=..., config=..., vocabulary=...)``; by default
        :func:`costmap_learning.evaluation.evaluate` when installed (501 otherwise).
    """
    app = FastAPI(
        title="costmap_learning",
        version=__version__,
        description="Where a person puts things on a table, learned from VR demonstrations: symbolic locations, "
        "costmaps, rasters and sampled poses (the Python API over HTTP). Positions are metres in the frame of the "
        "demonstrations; yaws are radians in (-pi, pi]. Raster values[row * columns + col]: rows along +y, "
        "columns along +x.",
        docs_url=None,
    )
    app.state.source = source
    _add_docs(app)
    grid_slots = threading.BoundedSemaphore(max_concurrent_grids)
    app.state.grid_slots = grid_slots
    app.add_middleware(BodySizeLimit, max_bytes=max_body_bytes)
    evaluation_lock = threading.Lock()

    @app.exception_handler(CostmapLearningError)
    def package_error(_request: Request, exc: CostmapLearningError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=_status(exc))

    @app.exception_handler(RequestValidationError)
    def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_message(exc)}, status_code=422)

    @app.exception_handler(Exception)
    def unexpected_error(request: Request, exc: Exception) -> JSONResponse:
        _log.exception("%s %s failed", request.method, request.url.path)
        return JSONResponse({"detail": f"internal error ({type(exc).__name__}); the server keeps serving"}, 500)

    def authorised(
        authorization: str | None = Header(
            default=None, description="'Bearer <token>' with the server's token, when one is configured."
        ),
    ) -> None:
        if token is None:
            return
        scheme, _, given = (authorization or "").partition(" ")
        if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), token.encode()):
            raise HTTPException(401, "this endpoint needs 'Authorization: Bearer <token>' with the server's token")

    # -- reads --------------------------------------------------------------------------------------

    @app.get("/api/_ping", include_in_schema=False)
    def ping() -> dict[str, bool]:
        return {"ok": True}

    @app.get("/api/health", response_model=schemas.Health)
    def health() -> dict[str, Any]:
        """Whether the server answers, the served model's version and its number of groups."""
        placements = source.placements()
        return {"status": "ok", "model_version": source.version, "groups": len(placements.model.groups)}

    @app.get("/api/groups", response_model=schemas.GroupsAnswer)
    def groups(
        method: str | None = Query(default=None, max_length=schemas.MAX_NAME_CHARS, description=_METHOD_TEXT),
    ) -> dict[str, Any]:
        """Every (kitchen, human, table, context) group and its object types, the methods, and the table."""
        model = source.placements(method).model
        return {
            "groups": [
                {
                    "kitchen": key[0],
                    "human": key[1],
                    "table": key[2],
                    "context": key[3],
                    "items": [{"object_type": t, "n_samples": item.n_samples} for t, item in group.items.items()],
                }
                for key, group in model.groups.items()
            ],
            "methods": list(source.methods),
            "table": _table(source),
        }

    @app.get("/api/model", response_model=schemas.ModelAnswer, responses=_ERROR_RESPONSES)
    def model(
        kitchen: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Kitchen")),
        human: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Human")),
        table: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Table")),
        context: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Context")),
        method: str | None = Query(default=None, max_length=schemas.MAX_NAME_CHARS, description=_METHOD_TEXT),
    ) -> dict[str, Any]:
        """One group's learned destination mixtures, the footprints of its types, its seats and the table."""
        name = source.method(method)
        placements = source.placements(name)
        key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
        group = placements.model.groups[key]
        # a model learned in its table's frame is shown where that table stands in the map
        pose = placements.table_pose(key[2]) if isinstance(placements, TableFramePlacements) else TablePose()
        items = {}
        footprints = {}
        for t, item in group.items.items():
            d = item.destination
            means, covariances, yaws = d.means, d.covariances, d.orientation_means
            if not pose.is_identity:
                means = pose.table2map_xy(means)
                covariances = pose.table2map_covariance(covariances)
                yaws = pose.table2map_yaw(yaws)
            items[t] = {
                "components": [
                    {
                        "mean": [float(v) for v in means[j]],
                        "covariance": [[float(v) for v in row] for row in covariances[j]],
                        "weight": _share(d.weights[j]),
                        "orientation_mean": float(yaws[j]),
                        "orientation_variance": float(d.orientation_variances[j]),
                    }
                    for j in range(d.n_components)
                ]
            }
            footprint = source.catalogue.get(t).footprint
            if footprint is not None:
                footprints[t] = {"shape": footprint.shape, "length": footprint.length, "width": footprint.width}
        return {
            "group": dict(zip(("kitchen", "human", "table", "context"), key, strict=True)),
            "method": name,
            "model_version": placements.model.version,
            "items": items,
            "footprints": footprints,
            "seats": _seats(group, pose),
            "table": _table(source),
        }

    @app.get("/api/demo", response_model=schemas.DemoAnswer, responses=_ERROR_RESPONSES)
    def demo(
        kitchen: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Kitchen")),
        human: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Human")),
        table: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Table")),
        context: str = Query(default="", max_length=schemas.MAX_NAME_CHARS, description=schemas._name("Context")),
        method: str | None = Query(default=None, max_length=schemas.MAX_NAME_CHARS, description=_METHOD_TEXT),
        seed: int = Query(
            default=0, ge=0, lt=2**63, description="Seed of the sampled poses; the same seed sets the same table."
        ),
    ) -> dict[str, Any]:
        """A breakfast table set one object at a time, as ``costmap-learning demo`` does."""
        from costmap_learning.query.table_setting import set_table

        placements = source.placements(method)
        if isinstance(placements, TableFramePlacements):  # set in the table's frame, placed in the map
            setting = placements.set_table(kitchen=kitchen, human=human, table=table, context=context, seed=seed)
        else:
            setting = set_table(placements, kitchen=kitchen, human=human, table=table, context=context, seed=seed)
        return {
            "group": dict(zip(("kitchen", "human", "table", "context"), setting.group, strict=True)),
            "steps": [
                {
                    "object_type": s.object_type,
                    "x": s.x,
                    "y": s.y,
                    "yaw": s.yaw,
                    "step": s.step.value,
                    "candidates": list(s.candidates),
                    "component": s.component,
                }
                for s in setting.steps
            ],
            "stopped": [
                {"object_type": s.object_type, "placed": s.placed, "reason": s.reason.value, "detail": s.detail}
                for s in setting.stopped
            ],
            "complete": setting.complete,
        }

    @app.get(
        "/api/evaluate",
        response_model=schemas.EvaluationReport,
        responses={501: {"model": schemas.Error, "description": "evaluate not available"}},
    )
    def evaluation() -> dict[str, Any]:
        """The evaluation report of every method on the served demonstrations (computed once, then cached)."""
        cached = source.evaluation
        if cached is not None:
            return cached
        run = evaluate if evaluate is not None else _default_evaluate()
        with evaluation_lock:
            if source.evaluation is None:
                demos = source.demonstrations()
                if demos is None:
                    raise HTTPException(
                        501, "evaluation needs the demonstrations: start the server with --data or --store, not --model"
                    )
                truth = source.truth() if source.truth is not None else None
                report = run(
                    demos,
                    methods=source.methods,
                    config=source.config,
                    vocabulary=source.vocabulary,
                    truth=truth,
                    source=source.source_name,
                )
                source.evaluation = report.to_dict(per_type=True)
            result: dict[str, Any] = source.evaluation
        return result

    # -- queries ------------------------------------------------------------------------------------

    @app.post("/api/location", response_model=schemas.LocationAnswer, responses=_ERROR_RESPONSES)
    def location(request: schemas.LocationRequest) -> dict[str, Any]:
        """Where an object type is kept (``storage``) or where it goes: a symbolic location."""
        placements = source.placements(request.method)
        key = placements.resolve_group(**_names(request))
        item = placements.resolve_item(key, request.object_type)
        return {
            "requested_type": request.object_type,
            "object_type": item.object_type,
            "group": dict(zip(("kitchen", "human", "table", "context"), key, strict=True)),
            "storage": request.storage,
            "location": item.storage_location if request.storage else item.destination_location,
        }

    @app.post(
        "/api/costmap",
        response_model=schemas.CostmapAnswer,
        response_model_exclude_unset=True,  # exactly the fields to_dict() gives
        responses=_ERROR_RESPONSES,
    )
    def costmap(request: schemas.CostmapRequest) -> dict[str, Any]:
        """The costmap of an object type given the objects already placed (``Placements.costmap``)."""
        answer = _costmap(source.placements(request.method), request)
        return {"requested_type": request.object_type, **answer.to_dict()}

    def _raster(request: schemas.RasterRequest) -> tuple[CostmapAnswer, tuple[float, float], np.ndarray]:
        answer = _costmap(source.placements(request.method), request)
        r = request.resolution
        bounds = (request.x_min, request.x_max, request.y_min, request.y_max)
        window: tuple[float, float, float, float] | None = None
        if any(b is not None for b in bounds):
            if any(b is None for b in bounds):
                raise QueryError("a raster window needs all four of x_min, x_max, y_min and y_max, or none")
            x_min, x_max, y_min, y_max = (float(b) for b in bounds)  # type: ignore[arg-type]
            if not all(math.isfinite(b) for b in (x_min, x_max, y_min, y_max)) or x_min >= x_max or y_min >= y_max:
                raise QueryError(
                    "a raster window needs finite x_min < x_max and y_min < y_max, "
                    f"got {x_min}, {x_max}, {y_min}, {y_max}"
                )
            window = (x_min, x_max, y_min, y_max)
            _check_cells(
                (x_max - x_min, y_max - y_min),
                r,
                max_grid_cells,
                f"the window {x_max - x_min:.3g} x {y_max - y_min:.3g} m",
            )
        _check_cells(_box_extent(answer), r, max_grid_cells, "the answer's boxes")
        if not grid_slots.acquire(timeout=grid_wait):
            raise HTTPException(
                503, f"the server is busy: {max_concurrent_grids} rasters are being computed; try again shortly"
            )
        try:
            raster = answer.raster(r)
        finally:
            grid_slots.release()
        if window is None:
            return answer, raster.bottom_left, np.asarray(raster.values)
        bottom_left, values = raster_window(raster.bottom_left, np.asarray(raster.values), r, window)
        return answer, bottom_left, values

    @app.post("/api/raster", response_model=schemas.RasterAnswer, responses=_ERROR_RESPONSES)
    def raster(request: schemas.RasterRequest) -> dict[str, Any]:
        """The costmap's density on a grid, JSON (see the README's raster convention)."""
        answer, bottom_left, values = _raster(request)
        return {
            "resolution": request.resolution,
            "bottom_left": list(bottom_left),
            "rows": int(values.shape[0]),
            "columns": int(values.shape[1]),
            "values": values.ravel().tolist(),
            "orientations": [c.orientation._asdict() for c in answer.components],
            "object_type": answer.object_type,
            "step": answer.step.value,
            "weights": [c.weight for c in answer.components],
        }

    @app.post(
        "/api/raster.png",
        response_class=Response,
        responses={**_ERROR_RESPONSES, 200: {"content": {"image/png": {}}, "description": "the raster as a PNG"}},
    )
    def raster_png(request: schemas.RasterRequest) -> Response:
        """The raster as a PNG (viridis; transparent where 0; top row = largest y). Headers give its frame."""
        answer, bottom_left, values = _raster(request)
        headers = {
            "X-Raster-Bottom-Left": f"{bottom_left[0]!r},{bottom_left[1]!r}",
            "X-Raster-Resolution": repr(request.resolution),
            "X-Raster-Step": answer.step.value,
        }
        return Response(_png(values), media_type="image/png", headers=headers)

    @app.post("/api/samples", response_model=schemas.SamplesAnswer, responses=_ERROR_RESPONSES)
    def samples(request: schemas.SamplesRequest) -> dict[str, Any]:
        """Poses drawn from the costmap: a component by weight, a position from it, a yaw from its model."""
        answer = _costmap(source.placements(request.method), request)
        poses, components = answer.sample_with_components(request.n, request.seed)
        return {
            "samples": [
                {"x": x, "y": y, "yaw": yaw, "component": int(j)}
                for (x, y, yaw), j in zip(poses.tolist(), components.tolist(), strict=True)
            ]
        }

    # -- writes -------------------------------------------------------------------------------------

    @app.post(
        "/api/demonstrations",
        response_model=schemas.DemonstrationsAnswer,
        responses={**_ERROR_RESPONSES, 401: {"model": schemas.Error, "description": _ERRORS[401]}},
        dependencies=[Depends(authorised)],
    )
    def demonstrations(request: schemas.DemonstrationsRequest) -> dict[str, int]:
        """Add demonstration rows (CSV field names as keys) to the store, all or none; then refit."""
        rows = [{k: v if isinstance(v, str) else repr(v) for k, v in row.items()} for row in request.rows]
        added, revision = source.add_rows(rows, episode=request.episode, source="http")
        return {"added": added, "revision": revision}

    _API_METHODS = ["GET", "POST", "PUT", "PATCH", "DELETE", "HEAD", "OPTIONS"]

    @app.api_route("/api/{rest:path}", methods=_API_METHODS, include_in_schema=False)
    def no_such_endpoint(request: Request, rest: str) -> None:
        """Every /api path answers JSON: 405 for a known endpoint asked with another method, else 404.

        Without this route an /api path the routes do not take would fall through to the viewer's static
        files (an HTML 404, or the wrong file).
        """
        path = request.url.path
        allowed = sorted(
            {
                m
                for route in app.router.routes
                if isinstance(route, APIRoute) and route is not catch_all[0] and route.path_regex.match(path)
                for m in route.methods or ()
            }
        )
        if allowed:
            raise HTTPException(
                405,
                f"{request.method} is not allowed on {path}; use {' or '.join(allowed)}",
                headers={"Allow": ", ".join(allowed)},
            )
        raise HTTPException(404, f"no API endpoint {path}; the endpoints are listed at /openapi.json")

    catch_all = [app.router.routes[-1]]

    if static_dir is not None and static_dir.is_dir():
        from fastapi.staticfiles import StaticFiles

        app.mount("/", StaticFiles(directory=static_dir, html=True), name="viewer")
    return app


SWAGGER_ASSETS = "/_swagger"
"""Where the Swagger UI files of the package swagger-ui-bundle are served, when it is installed."""


def _swagger_ui_dir() -> Path | None:
    """The Swagger UI files shipped by the PyPI package swagger-ui-bundle (Apache-2.0), if it is installed."""
    try:
        from swagger_ui_bundle import swagger_ui_path  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        return None
    path = Path(str(swagger_ui_path))
    return path if (path / "swagger-ui-bundle.js").is_file() and (path / "swagger-ui.css").is_file() else None


def _add_docs(app: FastAPI) -> None:
    """``/docs``: Swagger UI, from the installed swagger-ui-bundle files (works offline), else from the CDN.

    ``/openapi.json`` never needs a network; ``/redoc`` always loads ReDoc from its CDN.
    """
    from fastapi.openapi.docs import get_swagger_ui_html

    local = _swagger_ui_dir()
    if local is not None:
        from fastapi.staticfiles import StaticFiles

        app.mount(SWAGGER_ASSETS, StaticFiles(directory=local), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    def docs() -> Response:
        if local is None:
            return get_swagger_ui_html(openapi_url="/openapi.json", title="costmap_learning - Swagger UI")
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title="costmap_learning - Swagger UI",
            swagger_js_url=f"{SWAGGER_ASSETS}/swagger-ui-bundle.js",
            swagger_css_url=f"{SWAGGER_ASSETS}/swagger-ui.css",
            swagger_favicon_url=f"{SWAGGER_ASSETS}/favicon-32x32.png",
        )


def _seats(group: Any, pose: TablePose | None = None) -> list[dict[str, Any]]:
    """The group's learned seats (place-setting method), empty for the other methods.

    ``pose`` is where the model's frame stands in the map (its table's pose): the seats are given in the map.
    """
    model = getattr(group, "seats", None)
    if model is None:
        return []
    seats = []
    for i, seat in enumerate(model.seats):
        x, y, facing = seat.x, seat.y, seat.facing
        if pose is not None and not pose.is_identity:
            x, y = (float(v) for v in pose.table2map_xy([x, y]))
            facing = float(pose.table2map_yaw(facing))
        seats.append(
            {
                "name": f"{seat.side} {i}",
                "x": x,
                "y": y,
                "facing": facing,
                "side": seat.side,
                "n_settings": seat.n_settings,
                "weight": _share(seat.weight),
            }
        )
    return seats


def _share(weight: Any) -> float:
    """A fitted weight as the schema's share in [0, 1]: a sum's rounding (1 + 2e-16 for one component) clipped."""
    return min(1.0, max(0.0, float(weight)))


def _default_evaluate() -> Callable[..., Any]:
    try:
        from costmap_learning.evaluation import evaluate
    except ImportError:
        raise HTTPException(
            501, "evaluation is not available in this installation (costmap_learning.evaluation)"
        ) from None
    return evaluate


def _table(source: ModelSource) -> dict[str, Any]:
    t = source.config.table
    return {"name": t.name, "x_min": t.x_min, "x_max": t.x_max, "y_min": t.y_min, "y_max": t.y_max}
