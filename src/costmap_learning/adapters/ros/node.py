"""The ROS 1 node: CRAM's ``get_costmap`` and ``get_symbolic_location``, plus ``get_costmap_grid`` (SPEC 5.1).

The node reads its private parameters once, at start-up, loads the model through the cache (fitting it when
the cache has no valid entry), logs "ready" and then serves three services in its namespace:

``get_costmap`` (costmap_learning/GetCostmap, MD5 fa8128cd0094d2afeddab2bff5c491ff)
    The planner's costmap query; the response arrays are laid out as SPEC 5.1 says (means x0, y0, x1, ...;
    covs row-major per component; one bottem_left, width and height per component, z = 0; angles mean0,
    var0, ...).
``get_symbolic_location`` (costmap_learning/GetSymbolicLocation, MD5 f99e5ce592d1f9719ae5bfd0ede0ea32)
    Where an object is kept (``storage`` true) or where it goes.
``get_costmap_grid`` (costmap_learning/GetCostmapGrid)
    The costmap sampled on a grid (SPEC 4.3); the convention is written in ``srv/GetCostmapGrid.srv`` and
    :mod:`costmap_learning.query.answer`: rows along +y, columns along +x, row-major.

Every :class:`~costmap_learning.errors.CostmapLearningError` a query raises becomes a
``rospy.ServiceException`` carrying the package's message, and a warning in the log; the node keeps
serving. The handlers only translate messages: the answers come from
:class:`~costmap_learning.query.Placements`. They ask the ROS master nothing per request.

Private parameters (all optional)
---------------------------------
~data : str
    Demonstration CSV; empty: the bundled data.
~model : str
    A saved model to serve instead of fitting ``~data``.
~config : str
    Fit configuration file (TOML, see :mod:`costmap_learning.config`).
~minimum_sample_size : int
    Overrides the config's; empty keeps it.
~equal_weights : bool
    Answer with equal component weights (the thesis's evaluation did).
~columns : dict
    CSV column names by field, e.g. ``{object_type: "object-type"}`` (see ``ColumnNames``).
~missing_marker : str
    The CSV's missing-value marker.
~vocabulary : str
    A TOML file replacing the planner-to-VR type mapping.
~cache_dir : str
    Model cache directory; empty: the package default.
~publish_grid : bool
    Publish the last answer as ``~costmap_grid`` (nav_msgs/OccupancyGrid) and samples of it as
    ``~samples`` (visualization_msgs/MarkerArray), for rviz; only while someone subscribes. Default true.
~frame_id, ~grid_resolution, ~marker_samples
    Frame of the published grid and markers (``map``), its cell size (0.01 m), samples shown (50).

The same settings can be given as command-line options (``--data``, ``--model``, ...), which win over the
parameters; ``costmap-learning ros`` passes its arguments here.
"""

from __future__ import annotations

import time

_STARTED = time.monotonic()

import argparse  # noqa: E402 - the start time is taken before the slow imports
import dataclasses  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from collections.abc import Callable, Mapping, Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from typing import Any  # noqa: E402

import rospy  # noqa: E402
from geometry_msgs.msg import Point  # noqa: E402

from costmap_learning.config import ColumnNames, Config, load_config  # noqa: E402
from costmap_learning.errors import ConfigError, CostmapLearningError  # noqa: E402
from costmap_learning.model.cache import load_or_fit  # noqa: E402
from costmap_learning.model.persistence import load_model  # noqa: E402
from costmap_learning.query import CostmapAnswer, Placements, Vocabulary  # noqa: E402
from costmap_learning.query.placements import placed_from_arrays  # noqa: E402
from costmap_learning.srv import (  # noqa: E402
    GetCostmap,
    GetCostmapGrid,
    GetCostmapGridResponse,
    GetCostmapResponse,
    GetSymbolicLocation,
    GetSymbolicLocationResponse,
)

__all__ = [
    "NODE_NAME",
    "NodeParams",
    "PlacementServices",
    "costmap_response",
    "grid_response",
    "main",
    "read_params",
]

logger = logging.getLogger(__name__)

NODE_NAME = "costmap_learning_node"
DEFAULT_RESOLUTION = 0.01


# -- parameters ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NodeParams:
    """The node's settings, read once at start-up from its private parameters and command line."""

    data: str | None = None
    model: str | None = None
    config: str | None = None
    minimum_sample_size: int | None = None
    equal_weights: bool = False
    columns: Mapping[str, str] = field(default_factory=dict)
    missing_marker: str | None = None
    vocabulary: str | None = None
    cache_dir: str | None = None
    publish_grid: bool = True
    frame_id: str = "map"
    grid_resolution: float = DEFAULT_RESOLUTION
    marker_samples: int = 50


def _optional_text(value: Any, name: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise ConfigError(f"parameter ~{name} must be a string, got {value!r}")
    return value.strip() or None


def _flag(value: Any, name: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "1", "yes", "false", "0", "no", ""):
        return value.strip().lower() in ("true", "1", "yes")
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    raise ConfigError(f"parameter ~{name} must be true or false, got {value!r}")


def _integer(value: Any, name: str) -> int | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        number = int(value)
    except (TypeError, ValueError):
        raise ConfigError(f"parameter ~{name} must be a whole number, got {value!r}") from None
    return number


def _positive(value: Any, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not (math.isfinite(number) and number > 0):
        raise ConfigError(f"parameter ~{name} must be a positive number, got {value!r}")
    return number


def params_from_mapping(raw: Mapping[str, Any]) -> NodeParams:
    """Validate the private parameters (as ``rospy.get_param("~")`` returns them) into :class:`NodeParams`.

    Raises
    ------
    ConfigError
        For an unknown column field or a value of the wrong kind.
    """
    columns = raw.get("columns") or {}
    if not isinstance(columns, Mapping):
        raise ConfigError(f"parameter ~columns must be a dictionary of field: column name, got {columns!r}")
    known = {f.name for f in dataclasses.fields(ColumnNames)}
    unknown = sorted(set(columns) - known)
    if unknown:
        raise ConfigError(f"parameter ~columns has unknown field(s) {unknown}; known are {sorted(known)}")
    if not all(isinstance(v, str) and v for v in columns.values()):
        raise ConfigError(f"parameter ~columns must map fields to non-empty column names, got {columns!r}")
    samples = _integer(raw.get("marker_samples"), "marker_samples")
    return NodeParams(
        data=_optional_text(raw.get("data"), "data"),
        model=_optional_text(raw.get("model"), "model"),
        config=_optional_text(raw.get("config"), "config"),
        minimum_sample_size=_integer(raw.get("minimum_sample_size"), "minimum_sample_size"),
        equal_weights=_flag(raw.get("equal_weights", False), "equal_weights"),
        columns=dict(columns),
        missing_marker=_optional_text(raw.get("missing_marker"), "missing_marker"),
        vocabulary=_optional_text(raw.get("vocabulary"), "vocabulary"),
        cache_dir=_optional_text(raw.get("cache_dir"), "cache_dir"),
        publish_grid=_flag(raw.get("publish_grid", True), "publish_grid"),
        frame_id=_optional_text(raw.get("frame_id"), "frame_id") or "map",
        grid_resolution=_positive(raw.get("grid_resolution", DEFAULT_RESOLUTION), "grid_resolution"),
        marker_samples=50 if samples is None else max(0, samples),
    )


def _argument_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="costmap-learning ros",
        description="Serve get_costmap, get_symbolic_location and get_costmap_grid on the ROS master in "
        "ROS_MASTER_URI. Options win over the node's private parameters; ROS remappings (name:=value, "
        "_param:=value) are accepted too.",
    )
    parser.add_argument("--data", help="demonstration CSV (default: the bundled data)")
    parser.add_argument("--model", help="a saved model to serve instead of fitting data")
    parser.add_argument("--config", help="fit configuration file (TOML)")
    parser.add_argument("--minimum-sample-size", type=int, help="rows an object type needs (default 10)")
    parser.add_argument("--equal-weights", action="store_true", default=None, help="equal component weights")
    parser.add_argument("--vocabulary", help="TOML file replacing the planner-to-VR type mapping")
    parser.add_argument("--cache-dir", help="model cache directory")
    parser.add_argument(
        "--no-publish-grid", dest="publish_grid", action="store_false", default=None, help="publish nothing"
    )
    return parser


def read_params(argv: Sequence[str] = ()) -> NodeParams:
    """The private parameters, read with one call to the master, overridden by the options in ``argv``."""
    raw = dict(rospy.get_param("~", {}) or {})
    options = vars(_argument_parser().parse_args(list(argv)))
    raw.update({key: value for key, value in options.items() if value is not None})
    return params_from_mapping(raw)


# -- loading ------------------------------------------------------------------------------------------------


def build_config(params: NodeParams) -> Config:
    """The config file's settings with the node's column names, marker and sample size applied."""
    config = load_config(params.config)
    loader = config.loader
    if params.columns:
        loader = dataclasses.replace(loader, columns=dataclasses.replace(loader.columns, **params.columns))
    if params.missing_marker is not None:
        loader = dataclasses.replace(loader, missing_marker=params.missing_marker)
    fit = config.fit
    if params.minimum_sample_size is not None:
        fit = dataclasses.replace(fit, minimum_sample_size=params.minimum_sample_size)
    return dataclasses.replace(config, loader=loader, fit=fit)


def load_placements(params: NodeParams) -> tuple[Placements, str]:
    """The query API over the model the parameters name, and a line saying how it was obtained."""
    config = build_config(params)
    start = time.perf_counter()
    if params.model is not None:
        if params.data is not None:
            logger.warning("both ~model and ~data are set; serving the model %s", params.model)
        model = load_model(params.model)
        how = f"loaded model {params.model} in {time.perf_counter() - start:.2f} s"
    else:
        model, info = load_or_fit(params.data, config, cache_dir=params.cache_dir)
        source = params.data or "the bundled data"
        if info.hit:
            how = f"loaded the cached model of {source} in {info.seconds:.2f} s"
        else:
            how = f"fitted {source} in {info.seconds:.2f} s ({info.reason})"
    vocabulary_file = params.vocabulary or config.vocabulary
    vocabulary = Vocabulary.from_file(vocabulary_file) if vocabulary_file else None
    return Placements(model, vocabulary=vocabulary), how


# -- translation --------------------------------------------------------------------------------------------


def _point(x: float, y: float) -> Point:
    # genpy's generic Message.__init__ loops over the slots with setattr; on the hot path of every
    # get_costmap that costs more than the query itself, so the three slots are set directly.
    point = Point.__new__(Point)
    point.x = x
    point.y = y
    point.z = 0.0
    return point


def costmap_response(answer: CostmapAnswer) -> GetCostmapResponse:
    """An answer in GetCostmap's layout (SPEC 5.1): one loop, because it runs on every request."""
    means: list[float] = []  # x0, y0, x1, y1, ...
    covs: list[float] = []  # each component's 2x2 covariance, row-major
    weights: list[float] = []
    bottem_lefts: list[Point] = []  # z = 0
    widths: list[float] = []
    heights: list[float] = []
    angles: list[float] = []  # mean0, var0, mean1, var1, ...
    for c in answer.components:
        means += c.mean
        covs += c.covariance[0]
        covs += c.covariance[1]
        weights.append(c.weight)
        bottem_lefts.append(_point(c.box.x, c.box.y))
        widths.append(c.box.width)
        heights.append(c.box.height)
        angles += (c.orientation.mean, c.orientation.variance)
    response = GetCostmapResponse.__new__(GetCostmapResponse)  # every slot is set below, see _point
    response.means = means
    response.covs = covs
    response.weights = weights
    response.bottem_lefts = bottem_lefts
    response.widths = widths
    response.heights = heights
    response.angles = angles
    return response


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


# -- serving ------------------------------------------------------------------------------------------------


class PlacementServices:
    """The three service handlers over one :class:`Placements`; safe to call from rospy's threads.

    Parameters
    ----------
    placements : Placements
    equal_weights : bool
        Passed to every costmap query.
    on_answer : callable, optional
        Called with every costmap answer, e.g. to publish it.
    """

    def __init__(
        self,
        placements: Placements,
        *,
        equal_weights: bool = False,
        on_answer: Callable[[CostmapAnswer], None] | None = None,
    ) -> None:
        self.placements = placements
        self.equal_weights = equal_weights
        self.on_answer = on_answer

    def _answer(self, request: Any) -> CostmapAnswer:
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
        )
        if self.on_answer is not None:
            self.on_answer(answer)
        return answer

    def get_costmap(self, request: Any) -> GetCostmapResponse:
        """Handle a GetCostmap request."""
        return costmap_response(self._answer(request))

    def get_costmap_grid(self, request: Any) -> GetCostmapGridResponse:
        """Handle a GetCostmapGrid request; resolution 0 means the default 0.01 m."""
        resolution = request.resolution if request.resolution != 0.0 else DEFAULT_RESOLUTION
        return grid_response(self._answer(request), resolution)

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


def guarded(name: str, handler: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """Wrap a handler: the package's errors reach the client as ServiceException and the log as warnings."""

    def serve(request: Any) -> Any:
        try:
            return handler(request)
        except CostmapLearningError as err:
            rospy.logwarn("%s refused a request: %s", name, err)
            raise rospy.ServiceException(str(err)) from err

    return serve


class AnswerPublisher:
    """Publishes the latest costmap answer for rviz from a background thread, only while someone listens.

    ``~costmap_grid`` carries the raster as nav_msgs/OccupancyGrid (cell = round(100 * value), so 100 marks
    the most probable cell; rows along +y as in the raster), ``~samples`` a visualization_msgs/MarkerArray of
    arrows at poses sampled from the answer (seed 0). Both topics are latched, and a new subscriber gets
    the last answer. Building the messages never delays a service response.
    """

    def __init__(self, frame_id: str, resolution: float, samples: int) -> None:
        from nav_msgs.msg import OccupancyGrid
        from visualization_msgs.msg import MarkerArray

        self.frame_id = frame_id
        self.resolution = resolution
        self.samples = samples
        self._latest: CostmapAnswer | None = None
        self._pending = False
        self._condition = threading.Condition()
        self._grid: Any = None
        self._markers: Any = None
        # The answer each topic last carried; its latch already serves that one to new subscribers.
        self._sent: dict[str, CostmapAnswer | None] = {"grid": None, "markers": None}
        listener = _Resend(self)
        self._grid = rospy.Publisher(
            "~costmap_grid", OccupancyGrid, queue_size=1, latch=True, subscriber_listener=listener
        )
        self._markers = rospy.Publisher("~samples", MarkerArray, queue_size=1, latch=True, subscriber_listener=listener)
        self._thread = threading.Thread(target=self._run, name="costmap_learning_publisher", daemon=True)
        self._thread.start()

    def _topics(self) -> dict[str, Any]:
        return {"grid": self._grid, "markers": self._markers if self.samples > 0 else None}

    def _due(self) -> list[str]:
        """Topics with a subscriber that have not carried the latest answer yet."""
        return [
            name
            for name, publisher in self._topics().items()
            if publisher is not None
            and self._latest is not None
            and self._sent[name] is not self._latest
            and publisher.get_num_connections() > 0
        ]

    def offer(self, answer: CostmapAnswer | None = None) -> None:
        """Keep ``answer`` (``None``: a subscriber joined) and wake the publisher if a topic needs it."""
        if answer is not None:
            self._latest = answer
        # Without a subscriber (the usual case) a request pays for two counts, not for the lock.
        if not any(p is not None and p.get_num_connections() > 0 for p in self._topics().values()):
            return
        with self._condition:
            if self._due():
                self._pending = True
                self._condition.notify()

    def _run(self) -> None:
        while not rospy.is_shutdown():
            with self._condition:
                while not self._pending:
                    self._condition.wait(timeout=1.0)
                    if rospy.is_shutdown():
                        return
                self._pending = False
                answer, due = self._latest, self._due()
            if answer is None:
                continue
            try:
                if "grid" in due:
                    self._grid.publish(self._grid_message(answer))
                if "markers" in due:
                    self._markers.publish(self._marker_message(answer))
            except (CostmapLearningError, rospy.ROSException) as err:
                rospy.logwarn("could not publish the last costmap: %s", err)
            with self._condition:
                for name in due:
                    self._sent[name] = answer

    def _grid_message(self, answer: CostmapAnswer) -> Any:
        import numpy as np
        from nav_msgs.msg import OccupancyGrid

        raster = answer.raster(self.resolution)
        message = OccupancyGrid()
        message.header.stamp = rospy.Time.now()
        message.header.frame_id = self.frame_id
        message.info.map_load_time = message.header.stamp
        message.info.resolution = raster.resolution
        message.info.width = raster.columns
        message.info.height = raster.rows
        message.info.origin.position = Point(raster.bottom_left[0], raster.bottom_left[1], 0.0)
        message.info.origin.orientation.w = 1.0
        message.data = np.rint(raster.values * 100.0).astype(np.int8).ravel().tolist()
        return message

    def _marker_message(self, answer: CostmapAnswer) -> Any:
        from visualization_msgs.msg import Marker, MarkerArray

        stamp = rospy.Time.now()
        markers = [Marker(action=Marker.DELETEALL)]
        for i, (x, y, yaw) in enumerate(answer.sample(self.samples, seed=0)):
            marker = Marker(type=Marker.ARROW, action=Marker.ADD, id=i, ns=f"costmap_learning/{answer.object_type}")
            marker.header.stamp = stamp
            marker.header.frame_id = self.frame_id
            marker.pose.position = Point(float(x), float(y), 0.0)
            marker.pose.orientation.z = math.sin(float(yaw) / 2.0)
            marker.pose.orientation.w = math.cos(float(yaw) / 2.0)
            marker.scale.x, marker.scale.y, marker.scale.z = 0.08, 0.01, 0.01
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.1, 0.4, 0.9, 0.8
            markers.append(marker)
        return MarkerArray(markers=markers)


class _Resend(rospy.SubscribeListener):  # type: ignore[misc]
    def __init__(self, publisher: AnswerPublisher) -> None:
        self.publisher = publisher

    def peer_subscribe(self, topic_name: str, topic_publish: Any, peer_publish: Any) -> None:
        self.publisher.offer()


class _RospyLogHandler(logging.Handler):
    """Forwards the package's log records to rosout, so that cache and fit messages show up there."""

    def emit(self, record: logging.LogRecord) -> None:
        message = self.format(record)
        if record.levelno >= logging.ERROR:
            rospy.logerr(message)
        elif record.levelno >= logging.WARNING:
            rospy.logwarn(message)
        elif record.levelno >= logging.INFO:
            rospy.loginfo(message)
        else:
            rospy.logdebug(message)


def _forward_package_logs() -> None:
    package_logger = logging.getLogger("costmap_learning")
    if not any(isinstance(h, _RospyLogHandler) for h in package_logger.handlers):
        package_logger.addHandler(_RospyLogHandler())
        package_logger.setLevel(logging.INFO)
        package_logger.propagate = False


def serve(params: NodeParams) -> PlacementServices:
    """Load the model, advertise the three services, log "ready"; returns the handlers."""
    rospy.loginfo(
        "parameters: data=%s model=%s config=%s minimum_sample_size=%s equal_weights=%s columns=%s "
        "missing_marker=%s vocabulary=%s cache_dir=%s publish_grid=%s frame_id=%s",
        params.data or "(bundled data)",
        params.model or "(none)",
        params.config or "(defaults)",
        params.minimum_sample_size if params.minimum_sample_size is not None else "(config)",
        params.equal_weights,
        dict(params.columns) or "(defaults)",
        params.missing_marker if params.missing_marker is not None else "(config)",
        params.vocabulary or "(default)",
        params.cache_dir or "(default)",
        params.publish_grid,
        params.frame_id,
    )
    placements, how = load_placements(params)
    publisher = (
        AnswerPublisher(params.frame_id, params.grid_resolution, params.marker_samples) if params.publish_grid else None
    )
    services = PlacementServices(
        placements,
        equal_weights=params.equal_weights,
        on_answer=publisher.offer if publisher is not None else None,
    )
    rospy.Service("get_costmap", GetCostmap, guarded("get_costmap", services.get_costmap))
    rospy.Service(
        "get_symbolic_location",
        GetSymbolicLocation,
        guarded("get_symbolic_location", services.get_symbolic_location),
    )
    rospy.Service("get_costmap_grid", GetCostmapGrid, guarded("get_costmap_grid", services.get_costmap_grid))
    groups = ", ".join("/".join(key) for key in placements.model.groups)
    rospy.loginfo(
        "ready: %s; start to ready %.2f s; groups %s; serving %s, %s, %s",
        how,
        time.monotonic() - _STARTED,
        groups,
        rospy.resolve_name("get_costmap"),
        rospy.resolve_name("get_symbolic_location"),
        rospy.resolve_name("get_costmap_grid"),
    )
    return services


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until ROS shuts it down.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default ``sys.argv[1:]``): the options of
        ``costmap-learning ros --help`` and ROS remappings such as ``__name:=other`` or ``_data:=file.csv``.

    Returns
    -------
    int
        0 after a clean shutdown, 2 when the parameters or the model are unusable.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    program = sys.argv[0] if sys.argv and sys.argv[0] else NODE_NAME
    options = rospy.myargv([program, *args])[1:]
    if "-h" in options or "--help" in options:
        _argument_parser().print_help()
        return 0
    rospy.init_node(NODE_NAME, argv=[program, *args])
    _forward_package_logs()
    try:
        serve(read_params(options))
    except CostmapLearningError as err:
        rospy.logfatal("cannot start: %s", err)
        rospy.signal_shutdown(f"cannot start: {err}")
        return 2
    rospy.spin()
    return 0


if __name__ == "__main__":
    sys.exit(main())
