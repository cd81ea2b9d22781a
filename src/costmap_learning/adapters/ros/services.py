"""The three services: handlers over :class:`~costmap_learning.query.Placements` and message translation.

This is the one module that imports the generated service types (:mod:`costmap_learning.srv`); the node
takes them from :data:`SERVICES`.

``get_costmap`` (costmap_learning/GetCostmap, MD5 fa8128cd0094d2afeddab2bff5c491ff)
    The response arrays are laid out as SPEC 5.1 says: means x0, y0, x1, ...; covs row-major per component;
    angles mean0, var0, ... (the wrapped-normal variance, as the original node sent it; CRAM uses it as a
    standard deviation). The box of each component (``bottem_lefts``, ``widths``, ``heights``, z = 0) is a
    **square** centred on the mean, of side 6 sqrt(lambda_max) of the covariance, so it holds the whole
    3-sigma ellipse whichever of width and height a client takes as the x extent. CRAM takes ``height``
    as the x extent; the Python API's boxes are the tighter axis-aligned 3-sigma rectangles. Components
    dropped for footprints (a placed object covers, or the table's edge cuts off, their whole 3-sigma core)
    have no field on the wire: the node logs one info line per such answer naming the type, the dropped
    indices and the reasons.
``get_symbolic_location`` (costmap_learning/GetSymbolicLocation, MD5 f99e5ce592d1f9719ae5bfd0ede0ea32)
    Where an object is kept (``storage`` true) or where it goes.
``get_costmap_grid`` (costmap_learning/GetCostmapGrid, this project's)
    The answer's raster (SPEC 4.3, rows along +y, columns along +x, row-major): the mixture density
    scaled so that the best cell is 1, 0 where no component's 3-sigma box reaches. At most
    ``max_grid_cells`` cells per reply, and at most ``max_concurrent_grids`` computed at once.

``~add_demonstrations`` (costmap_learning/AddDemonstrations) and ``~model_info`` (costmap_learning/ModelInfo)
    Learning while serving (:class:`LiveServices`): rows go into the node's store, the reply is sent after
    the commit, and the served model's version, groups and store revision are reported.

Errors of the package reach the client as ``rospy.ServiceException`` with the package's message and the
log as a warning; the node keeps serving.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from typing import Any

import rospy
from geometry_msgs.msg import Point

from costmap_learning.adapters.ros.parameters import DEFAULT_RESOLUTION
from costmap_learning.errors import ConfigError, CostmapLearningError, DataFileError, QueryError, clip
from costmap_learning.model.live import LiveModel
from costmap_learning.query import Component, CostmapAnswer, Placements
from costmap_learning.query.placements import placed_from_arrays
from costmap_learning.srv import (
    AddDemonstrations,
    AddDemonstrationsResponse,
    GetCostmap,
    GetCostmapGrid,
    GetCostmapGridResponse,
    GetCostmapResponse,
    GetSymbolicLocation,
    GetSymbolicLocationResponse,
    ModelInfo,
    ModelInfoResponse,
)

__all__ = [
    "LIVE_SERVICES",
    "SERVICES",
    "LiveServices",
    "PlacementServices",
    "costmap_response",
    "grid_cells",
    "grid_response",
    "grid_seat",
    "guarded",
    "rows_from_table",
    "wire_box",
]

logger = logging.getLogger(__name__)

MESSAGE_LIMIT = 2000
"""Longest error message sent to a client or logged; the core already clips the input it echoes."""

_KNOWN_IGNORED_LIMIT = 1024


def wire_box(component: Component) -> tuple[float, float, float]:
    """The square a GetCostmap response carries for a component: (bottom-left x, bottom-left y, side).

    The square is centred on the mean and its side is 6 sqrt(lambda_max), lambda_max the larger
    eigenvalue of the 2x2 covariance: the 3-sigma ellipse reaches 3 sqrt(e' S e) <= 3 sqrt(lambda_max)
    from the mean along any direction e, so it lies inside the square under either reading of width and
    height.
    """
    (a, b), (_, d) = component.covariance
    half = 3.0 * math.sqrt(0.5 * (a + d) + math.hypot(0.5 * (a - d), b))
    x, y = component.mean
    return x - half, y - half, 2.0 * half


def _point(x: float, y: float) -> Point:
    # genpy's generic Message.__init__ loops over the slots with setattr; on the hot path of every
    # get_costmap that costs more than the query itself, so the three slots are set directly.
    point = Point.__new__(Point)
    point.x = x
    point.y = y
    point.z = 0.0
    return point


def costmap_response(answer: CostmapAnswer) -> GetCostmapResponse:
    """An answer in GetCostmap's layout (SPEC 5.1), boxes as :func:`wire_box` squares; one loop, it is hot."""
    means: list[float] = []  # x0, y0, x1, y1, ...
    covs: list[float] = []  # each component's 2x2 covariance, row-major
    weights: list[float] = []
    bottem_lefts: list[Point] = []  # z = 0
    sides: list[float] = []  # widths and heights alike
    angles: list[float] = []  # mean0, var0, mean1, var1, ...
    for c in answer.components:
        x, y, side = wire_box(c)
        means += c.mean
        covs += c.covariance[0]
        covs += c.covariance[1]
        weights.append(c.weight)
        bottem_lefts.append(_point(x, y))
        sides.append(side)
        angles += (c.orientation.mean, c.orientation.variance)
    response = GetCostmapResponse.__new__(GetCostmapResponse)  # every slot is set below, see _point
    response.means = means
    response.covs = covs
    response.weights = weights
    response.bottem_lefts = bottem_lefts
    response.widths = sides
    response.heights = list(sides)
    response.angles = angles
    return response


def grid_seat(text: Any) -> int | None:
    """GetCostmapGrid's ``seat`` field: empty for no seat, else a seat index.

    Raises
    ------
    QueryError
        If it is neither empty nor a non-negative integer.
    """
    value = str(text).strip()
    if not value:
        return None
    if not (value.isascii() and value.isdigit()):
        raise QueryError(f"seat must be empty or a seat number 0, 1, ..., got {clip(value)}")
    return int(value)


def grid_cells(answer: CostmapAnswer, resolution: float) -> int:
    """How many cells the raster of ``answer`` at ``resolution`` holds (the union of the answer's boxes)."""
    x0 = min(c.box.x for c in answer.components)
    y0 = min(c.box.y for c in answer.components)
    width = max(c.box.x + c.box.width for c in answer.components) - x0
    height = max(c.box.y + c.box.height for c in answer.components) - y0
    columns = max(1.0, math.ceil(width / resolution - 1e-9))
    rows = max(1.0, math.ceil(height / resolution - 1e-9))
    product = columns * rows
    return int(product) if math.isfinite(product) else 2**63


def grid_response(answer: CostmapAnswer, resolution: float) -> GetCostmapGridResponse:
    """An answer's raster in GetCostmapGrid's layout (see ``srv/GetCostmapGrid.srv``)."""
    raster = answer.raster(resolution)
    angles = [v for o in raster.orientations for v in (o.mean, o.variance)]
    return GetCostmapGridResponse(
        resolution=raster.resolution,
        bottom_left=Point(raster.bottom_left[0], raster.bottom_left[1], 0.0),
        rows=raster.rows,
        columns=raster.columns,
        values=raster.values.ravel().tolist(),
        angles=angles,
        weights=[c.weight for c in answer.components],
        step=answer.step.value,
    )


class PlacementServices:
    """The three service handlers over one :class:`Placements`; safe to call from rospy's threads.

    Parameters
    ----------
    placements : Placements
    equal_weights : bool
        Passed to every costmap query.
    on_answer : callable, optional
        Called with every costmap answer, e.g. to publish it.
    max_grid_cells : int
        A grid request whose raster would hold more cells is refused, saying which resolution would do.
    max_concurrent_grids : int
        Grids computed at once; a further request waits up to ``grid_wait`` seconds, then is refused.
    grid_wait : float
    """

    def __init__(
        self,
        placements: Placements,
        *,
        equal_weights: bool = False,
        on_answer: Callable[[CostmapAnswer], None] | None = None,
        max_grid_cells: int = 1_000_000,
        max_concurrent_grids: int = 2,
        grid_wait: float = 2.0,
    ) -> None:
        self.placements = placements
        self.equal_weights = equal_weights
        self.on_answer = on_answer
        self.max_grid_cells = max_grid_cells
        self.max_concurrent_grids = max_concurrent_grids
        self.grid_wait = grid_wait
        self._grid_slots = threading.BoundedSemaphore(max_concurrent_grids)
        self._warned_ignored: set[str] = set()

    def _answer(self, request: Any, seat: int | None = None) -> CostmapAnswer:
        answer = self.placements.costmap(
            request.object_type,
            context=request.context,
            human=request.name,
            kitchen=request.kitchen,
            table=request.table_id,
            location=request.location or None,
            placed=placed_from_arrays(
                request.placed_object_types, request.placed_x_object_positions, request.placed_y_object_positions
            ),
            equal_weights=self.equal_weights,
            seat=seat,
        )
        if answer.ignored:
            self._warn_ignored(answer)
        if answer.dropped:
            _log_dropped(answer)
        if self.on_answer is not None:
            self.on_answer(answer)
        return answer

    def _warn_ignored(self, answer: CostmapAnswer) -> None:
        """Warn about each unknown placed type the first time it comes (the set is bounded)."""
        for ignored in answer.ignored:
            name = clip(ignored.object_type)
            if name in self._warned_ignored:
                continue
            if len(self._warned_ignored) >= _KNOWN_IGNORED_LIMIT:
                self._warned_ignored.clear()
            self._warned_ignored.add(name)
            logger.warning(
                "get_costmap: ignored the placed object %s at (%.3f, %.3f) in %s: %s (warned once per type)",
                name,
                ignored.x,
                ignored.y,
                "/".join(answer.group),
                ignored.reason,
            )

    def get_costmap(self, request: Any) -> GetCostmapResponse:
        """Handle a GetCostmap request."""
        return costmap_response(self._answer(request))

    def get_costmap_grid(self, request: Any) -> GetCostmapGridResponse:
        """Handle a GetCostmapGrid request; resolution 0 means the default 0.01 m.

        Raises
        ------
        QueryError
            When the raster would exceed ``max_grid_cells``, or no slot frees within ``grid_wait``.
        """
        resolution = request.resolution if request.resolution != 0.0 else DEFAULT_RESOLUTION
        answer = self._answer(request, seat=grid_seat(getattr(request, "seat", "")))
        if isinstance(resolution, float) and math.isfinite(resolution) and resolution > 0:
            cells = grid_cells(answer, resolution)
            if cells > self.max_grid_cells:
                needed = 1.01 * resolution * math.sqrt(cells / self.max_grid_cells)
                step = 10.0 ** (math.floor(math.log10(needed)) - 2)  # rounded UP to 3 digits, as printed
                needed = math.ceil(needed / step) * step
                raise QueryError(
                    f"resolution {resolution:g} m gives {cells:.3g} cells, more than the node's "
                    f"~max_grid_cells ({self.max_grid_cells}); ask for {needed:.3g} m or coarser"
                )
        if not self._grid_slots.acquire(timeout=self.grid_wait):
            raise QueryError(
                f"get_costmap_grid is busy: {self.max_concurrent_grids} grids are being computed; try again in a moment"
            )
        try:
            return grid_response(answer, resolution)
        finally:
            self._grid_slots.release()

    def get_symbolic_location(self, request: Any) -> GetSymbolicLocationResponse:
        """Handle a GetSymbolicLocation request."""
        location = self.placements.symbolic_location(
            request.object_type,
            context=request.context,
            human=request.name,
            kitchen=request.kitchen,
            table=request.table_id,
            storage=bool(request.storage),
        )
        return GetSymbolicLocationResponse(location=location)


def _log_dropped(answer: CostmapAnswer) -> None:
    """One info line per answer that left components out for footprints: the type, the indices and the reasons.

    The wire format has no field for it (GetCostmap stays wire-compatible), so the log says it.
    """
    logger.info(
        "get_costmap: %s in %s: dropped component(s) %s: %s",
        clip(answer.object_type),
        "/".join(answer.group),
        ", ".join(str(d.component) for d in answer.dropped),
        "; ".join(f"{d.component}: {d.reason}" for d in answer.dropped)[:MESSAGE_LIMIT],
    )


def guarded(name: str, handler: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """Wrap a handler: the package's errors reach the client as ServiceException and the log as warnings."""

    def serve(request: Any) -> Any:
        try:
            return handler(request)
        except CostmapLearningError as err:
            message = str(err)
            if len(message) > MESSAGE_LIMIT:
                message = f"{message[: MESSAGE_LIMIT - 1]}… ({len(message)} characters)"
            rospy.logwarn("%s refused a request: %s", name, message)
            raise rospy.ServiceException(message) from err

    return serve


SERVICES: tuple[tuple[str, Any, str], ...] = (
    ("get_costmap", GetCostmap, "get_costmap"),
    ("get_symbolic_location", GetSymbolicLocation, "get_symbolic_location"),
    ("get_costmap_grid", GetCostmapGrid, "get_costmap_grid"),
)
"""(service name in the node's namespace, service type, handler method of :class:`PlacementServices`)."""


# -- learning while serving -----------------------------------------------------------------------------------

MAX_ADD_VALUES = 1_000_000
"""Most strings one ~add_demonstrations call may carry (rows x columns)."""


def rows_from_table(columns: list[str], values: list[str]) -> list[dict[str, str]]:
    """The rows of an AddDemonstrations request: ``values`` row-major under ``columns``.

    Raises
    ------
    DataFileError
        When there is no column or no row, a column name is empty or repeated, or the values do not fill
        whole rows.
    """
    if not columns:
        raise DataFileError("add_demonstrations: no columns given; name the CSV's columns, e.g. [kitchen_name, ...]")
    names = [str(c) for c in columns]
    unnamed = [i for i, name in enumerate(names) if not name.strip()]
    if unnamed:
        raise DataFileError(f"add_demonstrations: column {unnamed[0]} (from 0) has no name")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise DataFileError(f"add_demonstrations: columns {clip(repeated)} are given more than once")
    if len(values) > MAX_ADD_VALUES:
        raise DataFileError(
            f"add_demonstrations: {len(values)} values are more than one call takes ({MAX_ADD_VALUES}); "
            "send the rows in several calls"
        )
    if not values or len(values) % len(names):
        raise DataFileError(
            f"add_demonstrations: {len(values)} values do not fill rows of the {len(names)} columns; send "
            f"len(columns) * rows values, row-major (at least one row)"
        )
    width = len(names)
    return [dict(zip(names, values[i : i + width], strict=True)) for i in range(0, len(values), width)]


class LiveServices:
    """``~add_demonstrations`` and ``~model_info`` over a live model, or over a fixed model without a store.

    Parameters
    ----------
    services : PlacementServices
        The query handlers; their ``placements`` is what is served.
    live : LiveModel, optional
        The node's live model; None when it serves a CSV or a model file, when adding is refused.
    store : DemonstrationStore, optional
        The live model's store, into which rows are added.
    source : str
        Who adds the rows, recorded by the store (e.g. ``ros:/costmap_learning_node``).
    """

    def __init__(
        self,
        services: PlacementServices,
        live: LiveModel[Placements] | None = None,
        store: Any = None,
        *,
        source: str = "ros",
    ) -> None:
        self.services = services
        self.live = live
        self.store = store
        self.source = source

    def add_demonstrations(self, request: Any) -> AddDemonstrationsResponse:
        """Add the request's rows to the store; reply after the commit, then wake the refit.

        Raises
        ------
        ConfigError
            When the node has no store.
        DataFileError
            When the rows do not form a table, or a row is refused by the loader's checks (its index and
            field are named); nothing is added then.
        """
        if self.live is None or self.store is None:
            raise ConfigError(
                "this node serves a fixed model and has no demonstration store, so it cannot add "
                "demonstrations; start it with --store URL (or _store:=URL) to learn while serving"
            )
        rows = rows_from_table(list(request.columns), list(request.values))
        result = self.store.add_rows(rows, source=self.source, episode=request.episode or None)
        self.live.notify()
        version = self.live.current().version
        logger.info(
            "add_demonstrations: added %d row(s), store revision %d; serving model version %d until the refit",
            result.added,
            result.revision,
            version,
        )
        return AddDemonstrationsResponse(added=result.added, revision=result.revision, model_version=version)

    def model_info(self, request: Any) -> ModelInfoResponse:
        """The served model's version, source and groups, and where it stands against the store."""
        if self.live is None:
            model = self.services.placements.model
            return ModelInfoResponse(
                version=model.version,
                source=model.source,
                groups=["/".join(key) for key in model.groups],
            )
        snapshot = self.live.current()
        return ModelInfoResponse(
            version=snapshot.version,
            source=snapshot.model.source,
            groups=["/".join(key) for key in snapshot.model.groups],
            revision=snapshot.revision,
            store_revision=self.store.revision(),
            refitting=self.live.refitting,
            last_error=(self.live.last_error or "")[:MESSAGE_LIMIT],
        )


LIVE_SERVICES: tuple[tuple[str, Any, str], ...] = (
    ("~add_demonstrations", AddDemonstrations, "add_demonstrations"),
    ("~model_info", ModelInfo, "model_info"),
)
"""(private service name, service type, handler method of :class:`LiveServices`)."""
