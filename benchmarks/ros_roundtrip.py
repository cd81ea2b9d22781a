"""Round trips through the ROS node, next to the transport's floor, and the node's start-to-ready time.

Starts its own roscore on a free port of 127.0.0.1, then:

1. the node, twice on one fresh cache directory: cold (the model is fitted) and warm (loaded from the
   cache); start-to-ready is the time from spawning the process until all three services answer a
   lookup on the master, and the node's own "start to ready" log figure is printed beside it;
2. a trivial node in a separate process that serves the same GetSymbolicLocation type with a constant
   answer: the floor of rospy's transport; and a constant GetCostmap answer of SPOON's size, which shows
   what moving that message costs without any query;
3. p50 and p99 of calls through a persistent ServiceProxy: the floor, get_symbolic_location, get_costmap
   with nothing placed and with 4 placed objects, each with its ratio to the floor; once with idle CPUs and
   once with one CPU kept busy by a spinning process, because on a virtual machine the wake-up of an idle
   vCPU (about 0.1 ms) otherwise dominates whichever calls happen to let the CPU sleep.

Run::

    PYTHONPATH=src .venv/bin/python benchmarks/ros_roundtrip.py [--data CSV] [--calls 2000] [--node-arg ARG]

``--data`` defaults to ../shared/data/vr_table_setting_thomas.csv when present, else the bundled data.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# This directory holds http.py, which would shadow the standard library's http (in worker processes too, which
# inherit sys.path): keep the directory, but last.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.append(str(Path(__file__).resolve().parent))

from _common import NODE_SERVICES, REAL_DATA, node_ready, percentiles, roscore, spawn, stop, wait_services  # noqa: E402

TRIVIAL_NODE = """
import rospy
from geometry_msgs.msg import Point
from costmap_learning.srv import GetCostmap, GetCostmapResponse, GetSymbolicLocation, GetSymbolicLocationResponse
rospy.init_node("trivial_floor")
answer = GetSymbolicLocationResponse(location="IslandArea")
rospy.Service("trivial", GetSymbolicLocation, lambda request: answer)
k = 4  # a constant GetCostmap answer the size of SPOON's on the real data: the same message, no query
costmap = GetCostmapResponse(
    [0.5] * 2 * k, [0.1] * 4 * k, [0.25] * k, [Point(0.0, 0.0, 0.0) for _ in range(k)], [0.2] * k, [0.2] * k,
    [0.0] * 2 * k,
)
rospy.Service("trivial_costmap", GetCostmap, lambda request: costmap)
rospy.spin()
"""


def time_interleaved(cases: list[tuple[str, object, object]], calls: int, rounds: int = 20) -> list[list[float]]:
    """Round trips of every case, measured in interleaved rounds so that load changes hit all alike."""
    for _, proxy, request in cases:
        for _ in range(200):
            proxy(request)  # type: ignore[operator]
    out: list[list[float]] = [[] for _ in cases]
    per_round = max(1, calls // rounds)
    for _ in range(rounds):
        for samples, (_, proxy, request) in zip(out, cases, strict=True):
            for _ in range(per_round):
                start = time.perf_counter()
                proxy(request)  # type: ignore[operator]
                samples.append(time.perf_counter() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=REAL_DATA if REAL_DATA.is_file() else None)
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument(
        "--node-arg", action="append", default=[], help="extra node argument, e.g. _publish_grid:=false"
    )
    args = parser.parse_args()
    home = Path(tempfile.mkdtemp(prefix="costmap_learning_bench_"))
    stack = contextlib.ExitStack()
    processes: list[subprocess.Popen[bytes]] = []
    try:
        env = stack.enter_context(roscore(home))
        import rospy

        from costmap_learning.srv import (
            GetCostmap,
            GetCostmapRequest,
            GetSymbolicLocation,
            GetSymbolicLocationRequest,
        )

        data = str(args.data) if args.data else "(bundled data)"
        node_cmd = [sys.executable, "-m", "costmap_learning.adapters.ros.node"]
        if args.data:
            node_cmd.append(f"_data:={args.data}")
        node_cmd += args.node_arg
        print(f"data: {data}")
        print(f"{'start to ready':<36}{'spawn to services':>20}{'node log':>12}")
        for label in ("cold (empty cache)", "warm (cached model)"):
            elapsed, logged = node_ready(node_cmd, env, home / f"node-{label.split()[0]}.log")
            print(f"{label:<36}{elapsed:>18.2f} s{(f'{logged:.2f} s') if logged is not None else '?':>12}")
            time.sleep(0.5)  # let the master drop the old registrations
        node = spawn(node_cmd, env, home / "node.log")
        processes.append(node)
        wait_services(NODE_SERVICES, node, home / "node.log")

        trivial_log = home / "trivial.log"
        trivial = spawn([sys.executable, "-c", TRIVIAL_NODE], env, trivial_log)
        processes.append(trivial)
        wait_services(["/trivial", "/trivial_costmap"], trivial, trivial_log)

        symbolic = rospy.ServiceProxy("/get_symbolic_location", GetSymbolicLocation, persistent=True)
        costmap = rospy.ServiceProxy("/get_costmap", GetCostmap, persistent=True)
        floor_proxy = rospy.ServiceProxy("/trivial", GetSymbolicLocation, persistent=True)
        constant_costmap = rospy.ServiceProxy("/trivial_costmap", GetCostmap, persistent=True)
        spoon = costmap(GetCostmapRequest(object_type="SPOON"))
        bowl = costmap(GetCostmapRequest(object_type="BOWL"))
        plate = costmap(GetCostmapRequest(object_type="PLATE"))
        cup = costmap(GetCostmapRequest(object_type="CUP"))
        placed = [("BOWL", bowl), ("PLATE", plate), ("CUP", cup), ("SPOON", spoon)]
        four = GetCostmapRequest(
            object_type="SPOON",
            placed_object_types=[name for name, _ in placed],
            placed_x_object_positions=[r.means[0] for _, r in placed],
            placed_y_object_positions=[r.means[1] for _, r in placed],
        )
        cases = [
            ("trivial service (floor)", floor_proxy, GetSymbolicLocationRequest(object_type="BOWL")),
            ("constant GetCostmap answer, no query", constant_costmap, GetCostmapRequest(object_type="SPOON")),
            ("get_symbolic_location", symbolic, GetSymbolicLocationRequest(object_type="BOWL", storage=True)),
            ("get_costmap, nothing placed", costmap, GetCostmapRequest(object_type="SPOON")),
            ("get_costmap, 4 placed objects", costmap, four),
        ]
        for mode in ("idle CPUs", "one CPU kept busy"):
            spinner = None
            if mode == "one CPU kept busy":
                # On a virtual machine a vCPU that goes idle between calls takes ~0.1 ms to wake, which then
                # dominates every round trip; a spinning process keeps it out of idle (like idle=poll), so
                # the figures show the transport and the node rather than the hypervisor.
                spinner = subprocess.Popen(
                    [
                        sys.executable,
                        "-c",
                        "import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end: pass",
                    ],
                    start_new_session=True,
                )
                processes.append(spinner)
                time.sleep(0.5)
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
            print(
                f"\nround trip ({mode}), persistent ServiceProxy, {args.calls} calls per case after 200 warm-up, "
                f"interleaved in 20 rounds; {os.cpu_count()} CPUs, load average {load:.2f}"
            )
            print(f"{'':<36}{'p50 ms':>10}{'p99 ms':>10}{'p50/floor':>11}{'p99/floor':>11}")
            floor = None
            for (label, _, _), samples in zip(cases, time_interleaved(cases, args.calls), strict=True):
                p50, p99 = percentiles(samples)  # ms
                if floor is None:
                    floor = (p50, p99)
                ratios = f"{p50 / floor[0]:>10.1f}x{p99 / floor[1]:>10.1f}x"
                print(f"{label:<36}{p50:>10.3f}{p99:>10.3f}{ratios}")
            if spinner is not None:
                spinner.kill()
                spinner.wait(timeout=10)
                processes.remove(spinner)
        for proxy in (symbolic, costmap, floor_proxy, constant_costmap):
            proxy.close()
    finally:
        for process in reversed(processes):
            stop(process)
        stack.close()
        shutil.rmtree(home, ignore_errors=True)


if __name__ == "__main__":
    main()
