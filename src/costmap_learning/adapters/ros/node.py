"""The ROS 1 node: CRAM's ``get_costmap`` and ``get_symbolic_location``, plus ``get_costmap_grid`` (SPEC 5.1).

It reads its settings once, at start-up (:mod:`.parameters`, :mod:`.arguments`), loads the model through
the cache (fitting it when the cache has no valid entry), advertises the services (:mod:`.services`), the
rviz topics (:mod:`.publishing`), logs "ready", and watches the master (:mod:`.master_watch`). With a
demonstration store (``~store``) it serves a :class:`~costmap_learning.model.live.LiveModel` instead: rows
added through ``~add_demonstrations`` (or by other writers) are refitted in the background and the served
model is swapped atomically (README, "Learning while serving"). Tables configured with a pose
(``[tables.NAME]``) are learned in their frames and answered in the map at that pose; with ``~table_frame``
the table's pose is read from tf for every query (:mod:`.table_frame`), so the answers follow the table when
it moves (README, "The table's frame"). This module
only wires those together; run it with ``costmap-learning ros`` or ``python -m
costmap_learning.adapters.ros.node`` (``-h`` lists every flag and private parameter).
"""

from __future__ import annotations

import time

_STARTED = time.monotonic()

import functools  # noqa: E402 - the start time is taken before the slow imports
import logging  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from collections.abc import Mapping, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, cast  # noqa: E402

import rosgraph  # noqa: E402
import rospy  # noqa: E402

from costmap_learning.adapters.progress import fit_progress  # noqa: E402
from costmap_learning.adapters.ros.arguments import fatal, node_argument_parser, prepare, split_arguments  # noqa: E402
from costmap_learning.adapters.ros.master_watch import MasterWatch  # noqa: E402
from costmap_learning.adapters.ros.parameters import (  # noqa: E402
    NodeParams,
    build_config,
    check_agreement,
    describe,
    params_from_mapping,
    unknown_parameters,
)
from costmap_learning.adapters.ros.publishing import AnswerPublisher  # noqa: E402
from costmap_learning.adapters.ros.services import (  # noqa: E402
    LIVE_SERVICES,
    SERVICES,
    LiveServices,
    PlacementServices,
    guarded,
)
from costmap_learning.adapters.ros.table_frame import bounding_rect, follower  # noqa: E402
from costmap_learning.config import Config  # noqa: E402
from costmap_learning.errors import ConfigError, CostmapLearningError  # noqa: E402
from costmap_learning.model.cache import default_cache_dir, load_or_fit, seat_tables  # noqa: E402
from costmap_learning.model.live import LiveModel, Snapshot, state_key  # noqa: E402
from costmap_learning.model.persistence import read_model  # noqa: E402
from costmap_learning.query import CostmapAnswer, Placements, Vocabulary  # noqa: E402
from costmap_learning.query.table_frame import TableFramePlacements, TableFrameSource, open_in_table_frame  # noqa: E402

__all__ = ["NODE_NAME", "load_placements", "main", "run", "serve", "start_live", "store_url"]

NODE_NAME = "costmap_learning_node"

# Named, not __name__: run with -m this module is __main__, whose records would not reach rosout.
logger = logging.getLogger("costmap_learning.adapters.ros.node")


def load_placements(params: NodeParams, config: Config) -> tuple[Placements, str, Config]:
    """The query API over the model the parameters name, a line saying how it was obtained (and its groups),
    and the config it answers with: ``config``, and for a ``~model`` file the tables the file records that
    the config does not name (the model was learned in their frames)."""
    start = time.perf_counter()
    if params.model is not None:
        if params.data is not None:
            rospy.logwarn("both ~model and ~data are set; serving the model %s", params.model)
        model, file_info = read_model(params.model)
        config = config.with_recorded_tables(file_info.tables, f"model file {params.model}")
        how = f"loaded model {params.model} in {time.perf_counter() - start:.2f} s"
    else:
        # A bar when the node runs in a terminal, else lines every few seconds in the log (rosout).
        with fit_progress(logger=logger) as progress:
            model, info = load_or_fit(
                params.data, config, cache_dir=params.cache_dir, use_cache=params.use_cache, progress=progress
            )
        source = params.data or "the bundled data"
        verb = "loaded the cached model of" if info.hit else "fitted"
        how = f"{verb} {source} in {info.seconds:.2f} s" + ("" if info.hit else f" ({info.reason})")
        if info.load_summary:
            how += f"; {info.load_summary}"
    how += "; groups " + ", ".join("/".join(key) for key in model.groups)
    vocabulary = Vocabulary.from_file(config.vocabulary) if config.vocabulary else None
    placements = Placements(
        model,
        vocabulary,
        lenient_names=params.lenient_names,
        max_abs_coordinate=config.loader.max_abs_coordinate,
        tables=config.table_frames(),
        catalogue=config.catalogue(),
    )
    return placements, how, config


def store_url(params: NodeParams, config: Config) -> str | None:
    """The store the node learns from: ``~store``, else the config's ``[store] url`` when no ~data or ~model.

    Raises
    ------
    ConfigError
        When ``~store`` is given together with ``~data`` or ``~model``.
    """
    if params.store is not None:
        if params.data is not None or params.model is not None:
            raise ConfigError("~store and ~data/~model name two sources of the model; give one of them")
        return params.store
    if params.data is None and params.model is None and config.store.url:
        return config.store.url
    return None


def start_live(params: NodeParams, config: Config, url: str) -> tuple[LiveModel[Placements], Any, str]:
    """Open the store and start serving its live model (resumed from its saved state, else fitted).

    Returns the live model (its refit thread not started yet), the store, and a line saying how the first
    model was obtained.
    """
    from costmap_learning.store import open_store

    store = open_store(url, loader=config.loader, create=False)  # a mistyped ~store is an error, not a new store
    vocabulary = Vocabulary.from_file(config.vocabulary) if config.vocabulary else None
    tables = config.table_frames()
    catalogue = config.catalogue()

    def build(model: Any) -> Placements:
        return Placements(
            model,
            vocabulary,
            lenient_names=params.lenient_names,
            max_abs_coordinate=config.loader.max_abs_coordinate,
            tables=tables,
            catalogue=catalogue,
        )

    store_id = store.url if "://" in store.url else str(Path(store.url).resolve())
    cache_root = Path(params.cache_dir) if params.cache_dir else default_cache_dir()
    state = state_key(store_id, config.fit, config.catalogue())
    opener: Any = functools.partial(open_store, url, loader=config.loader)  # the worker reads the rows itself
    source: Any = store
    poses = config.table_poses()
    if poses:  # every fit reads the rows in their tables' frames; the saved state is that of these poses
        source = TableFrameSource(store, poses)
        opener = functools.partial(open_in_table_frame, opener, poses)
    tables_key = config.tables_fingerprint()
    if tables_key:  # the saved state is that of these poses and tops (a non-default [table] holds seats too)
        state = f"{state[:32]}-{tables_key[:8]}"
    live = LiveModel(
        source,
        build,
        config=config.fit,
        store_id=store_id,
        state_dir=cache_root / "live" / state,
        source=store.url,
        poll_period=params.refit_period,
        opener=opener,
        catalogue=config.catalogue(),
        tables=seat_tables(config),  # the tops whose edges hold the seats, as the cache's fits
        table=config.table,
    )
    with fit_progress(logger=logger) as progress:
        snapshot = live.start(background=False, progress=progress)
    verb = "resumed the saved model of" if not snapshot.fitted_groups else "fitted"
    how = (
        f"{verb} store {store.url} in {snapshot.seconds:.2f} s: model version {snapshot.version}, store revision "
        f"{snapshot.revision}; groups " + ", ".join("/".join(key) for key in snapshot.model.groups)
    )
    return live, store, how


class _RospyLogHandler(logging.Handler):
    """Forwards the package's log records to rosout, so that cache, fit and query warnings show up there."""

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
    """Send the package's log records to rosout only (rospy also prints them), replacing the CLI's handlers."""
    package_logger = logging.getLogger("costmap_learning")
    for handler in list(package_logger.handlers):
        if not isinstance(handler, _RospyLogHandler):
            package_logger.removeHandler(handler)
    if not package_logger.handlers:
        package_logger.addHandler(_RospyLogHandler())
    package_logger.setLevel(logging.INFO)
    package_logger.propagate = False


def serve(params: NodeParams) -> tuple[PlacementServices, str]:
    """Load the model and advertise the services (and topics).

    Returns
    -------
    tuple of (PlacementServices, str)
        The handlers and how the model was obtained, for the "ready" line (see :func:`announce_ready`).
    """
    rospy.loginfo("parameters: %s", describe(params))
    config = build_config(params)
    url = store_url(params, config)
    live: LiveModel[Placements] | None = None
    store = None
    if url is not None:
        live, store, how = start_live(params, config, url)
        placements = live.current().served
    else:
        placements, how, config = load_placements(params, config)
    tables = follower(params, config, placements)
    served: Any = tables.wrap(placements) if tables.active else placements
    publisher = (
        AnswerPublisher(params.frame_id, params.grid_resolution, params.marker_samples, config.table)
        if params.publish_grid
        else None
    )
    on_answer = publisher.offer if publisher is not None else None
    if publisher is not None and tables.active:
        shown = publisher

        def offer(answer: CostmapAnswer | None = None) -> None:
            # The grid covers the table where it stands now (the answer's own table), not the config's [table].
            current = services.placements
            if answer is not None and isinstance(current, TableFramePlacements) and answer.step.value != "storage":
                shown.table = bounding_rect(current.table_in_map(answer.group))
            shown.offer(answer)

        on_answer = offer
    services = PlacementServices(
        cast(Placements, served),  # TableFramePlacements: the same query methods, answers in the map
        equal_weights=params.equal_weights,
        on_answer=on_answer,
        max_grid_cells=params.max_grid_cells,
        max_concurrent_grids=params.max_concurrent_grids,
        grid_wait=params.grid_wait,
    )
    for name, service_type, handler in SERVICES:
        rospy.Service(name, service_type, guarded(name, getattr(services, handler)))
    live_services = LiveServices(services, live, store, source=f"ros:{rospy.get_name()}")
    for name, service_type, handler in LIVE_SERVICES:
        rospy.Service(name, service_type, guarded(name.lstrip("~"), getattr(live_services, handler)))
    if live is not None:
        started = live

        def swap(snapshot: Snapshot[Placements]) -> None:
            # One reference: a query uses the old model or the new one.
            services.placements = cast(Placements, tables.wrap(snapshot.served)) if tables.active else snapshot.served

        started.on_swap = swap
        started.start_background()
        rospy.on_shutdown(started.close)
    return services, how


def announce_ready(how: str) -> None:
    """Log the "ready" line; from then on Ctrl-C is a clean shutdown (rospy's SIGINT handler is back)."""
    rospy.loginfo(
        "ready: %s; start to ready %.2f s; serving %s",
        how,
        time.monotonic() - _STARTED,
        ", ".join(rospy.resolve_name(name) for name, _, _ in SERVICES + LIVE_SERVICES),
    )


def run(flags: Mapping[str, Any], ros_args: Sequence[str], program: str | None = None) -> int:
    """Start the node with the given flags (by parameter name) and ROS arguments; spin until shutdown.

    Returns
    -------
    int
        0 after a clean shutdown (Ctrl-C while serving included), 2 (with one FATAL line) when the settings
        or the model are unusable, 130 when interrupted (Ctrl-C) while the model is loaded or fitted.
    """
    program = program or (sys.argv[0] if sys.argv and sys.argv[0] else NODE_NAME)
    flags = dict(flags)
    try:
        prepare(flags, ros_args)
        rospy.init_node(NODE_NAME, argv=[program, *ros_args])
    except (CostmapLearningError, rospy.ROSInitException) as err:
        return fatal(str(err))
    _forward_package_logs()
    # rospy's SIGINT handler only asks for a shutdown, which a fit would not notice until it is done; while
    # loading, Ctrl-C interrupts at once instead. rospy's handler comes back once the services are up.
    main_thread = threading.current_thread() is threading.main_thread()
    rospy_handler = signal.signal(signal.SIGINT, signal.default_int_handler) if main_thread else None
    try:
        raw = dict(rospy.get_param("~", {}) or {})
        check_agreement(flags, raw, "on the parameter server")
        for name in unknown_parameters(raw):
            rospy.logwarn("ignoring the unknown private parameter ~%s (see costmap-learning ros -h)", name)
        params = params_from_mapping({**raw, **{k: v for k, v in flags.items() if v is not None}})
        _, how = serve(params)
    except CostmapLearningError as err:
        rospy.logfatal("cannot start: %s", err)
        rospy.signal_shutdown("cannot start")
        return 2
    except KeyboardInterrupt:
        if main_thread:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # the node is ending: a second Ctrl-C changes nothing
        rospy.logwarn("interrupted while loading the model; not serving")
        rospy.signal_shutdown("interrupted")
        return 130
    finally:
        if main_thread and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, rospy_handler)
    announce_ready(how)  # only now: a Ctrl-C after "ready" must find rospy's handler, not KeyboardInterrupt
    if params.master_check_period > 0:
        master_uri = rosgraph.get_master_uri(argv=[program, *ros_args])
        MasterWatch(master_uri, params.master_check_period, raw).start()
    rospy.spin()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node; ``argv`` (default ``sys.argv[1:]``) as ``costmap-learning ros`` takes it.

    Parameters
    ----------
    argv : sequence of str, optional
        Flags (``--data FILE``, see ``-h``) and ROS arguments (``__name:=other``, ``_data:=file.csv``).

    Returns
    -------
    int
        The exit code, see :func:`run`.
    """
    args = node_argument_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    flags, ros_args = split_arguments(args)
    return run(flags, ros_args)


if __name__ == "__main__":
    sys.exit(main())
