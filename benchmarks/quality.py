"""Placement quality (issue 10): the ``evaluate`` table of the real data and of the bundled data, the issue's
targets with PASS/FAIL, and how long the evaluation and a fit take.

Run: ``.venv/bin/python benchmarks/quality.py [--methods thesis regularised ...] [--folds 5] [--markdown]``

Without the real data (``../shared/data/vr_table_setting_thomas.csv``) its part is skipped with a message.
Targets (issue 10 §3), for the default method against ``thesis``:

- real data: mean held-out log-likelihood >= +1.5 and worst >= -5; coverage >= 97%; yaw log-likelihood of the
  non-symmetric types >= +0.3; next-object error no worse than ``thesis`` (median no larger, share within
  10 cm no smaller); fitting the real data under 1 s;
- bundled data: k recovery 100%.

Issue 11's next-object targets are printed for every method too: within 10 cm >= 85% and median <= 4 cm on
the real data (stand-in protocol), within 10 cm >= 95% on the generated episodes.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REAL_DATA

from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.generator import generate_demonstrations
from costmap_learning.evaluation import EvaluationReport, MethodScores, evaluate, known_methods
from costmap_learning.model.fitting import fit_model


def _check(label: str, ok: bool, detail: str) -> bool:
    print(f"  {'PASS' if ok else 'FAIL'}  {label:<72} {detail}")
    return ok


def _by_method(report: EvaluationReport) -> dict[str, MethodScores]:
    return {m.method: m for m in report.methods}


def _real_targets(report: EvaluationReport, default: str, fit_seconds: float) -> list[bool]:
    scores = _by_method(report)
    new, old = scores.get(default), scores.get("thesis")
    out = []
    if new is not None:
        ll = new.log_likelihood
        out.append(_check(f"{default}: mean held-out log-likelihood >= +1.5", ll.mean >= 1.5, f"{ll.mean:+.2f}"))
        out.append(_check(f"{default}: worst held-out log-likelihood >= -5", ll.worst >= -5.0, f"{ll.worst:+.2f}"))
        out.append(_check(f"{default}: coverage >= 97%", new.coverage >= 0.97, f"{100 * new.coverage:.1f}%"))
        out.append(
            _check(
                f"{default}: yaw log-likelihood (non-symmetric) >= +0.3", new.yaw.mean >= 0.3, f"{new.yaw.mean:+.2f}"
            )
        )
        if old is not None:
            a, b = new.next_object, old.next_object
            ok = a.median <= b.median and a.within[0.10] >= b.within[0.10]
            detail = (
                f"median {100 * a.median:.1f} vs {100 * b.median:.1f} cm, <=10 cm "
                f"{100 * a.within[0.10]:.1f}% vs {100 * b.within[0.10]:.1f}%"
            )
            out.append(_check(f"{default}: next-object error no worse than thesis", ok, detail))
    out.append(
        _check(f"{default}: fitting the real data < 1 s", fit_seconds < 1.0, f"{fit_seconds:.3f} s CPU (best of 3)")
    )
    for m in report.methods:
        n = m.next_object
        ok = n.within[0.10] >= 0.85 and n.median <= 0.04
        _check(
            f"(issue 11) {m.method}: next object <=10 cm >= 85%, median <= 4 cm",
            ok,
            f"{100 * n.within[0.10]:.1f}%, {100 * n.median:.1f} cm",
        )
    return out


def _bundled_targets(report: EvaluationReport, default: str) -> list[bool]:
    out = []
    new = _by_method(report).get(default)
    if new is not None and new.k_recovery is not None:
        out.append(_check(f"{default}: k recovery 100%", new.k_recovery == 1.0, f"{100 * new.k_recovery:.1f}%"))
        for key, otype, fitted, true in new.k_misses:
            print(f"        {'/'.join(key)} {otype}: fitted k={fitted}, true k={true}")
    for m in report.methods:
        n = m.next_object
        _check(
            f"(issue 11) {m.method}: next object <=10 cm >= 95%", n.within[0.10] >= 0.95, f"{100 * n.within[0.10]:.1f}%"
        )
    return out


def _markdown(report: EvaluationReport) -> str:
    """The report's rows as a Markdown table (for the README)."""

    def num(v: float) -> str:
        return "n/a" if math.isnan(v) else f"{v:+.2f}" if abs(v) < 1000 else f"{v:+.0f}"

    def pct(v: float | None) -> str:
        return "n/a" if v is None or math.isnan(v) else f"{100 * v:.1f}%"

    def cm(v: float) -> str:
        return "n/a" if math.isnan(v) else "inf" if math.isinf(v) else f"{100 * v:.1f} cm"

    lines = [
        "| method | ll mean | ll median | ll worst | coverage | yaw ll | yaw ll sym | next median | next p90 "
        "| ≤5 cm | ≤10 cm | ≤20 cm | k recovery |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in report.methods:
        ll, n = m.log_likelihood, m.next_object
        cells = [
            f"`{m.method}`",
            num(ll.mean),
            num(ll.median),
            num(ll.worst),
            pct(m.coverage),
            num(m.yaw.mean),
            num(m.yaw_symmetric.mean),
            cm(n.median),
            cm(n.p90),
            *(pct(n.within[r]) for r in (0.05, 0.10, 0.20)),
            pct(m.k_recovery),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _timed(fn: Callable[[], EvaluationReport]) -> tuple[EvaluationReport, float]:
    start = time.perf_counter()
    report = fn()
    return report, time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    """Print the tables, the targets with PASS/FAIL and the timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=list(known_methods()), help="default: every known method")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--markdown", action="store_true", help="also print the tables as Markdown")
    args = parser.parse_args(argv)
    default = FitConfig().method
    methods = args.methods if "thesis" in args.methods else ["thesis", *args.methods]
    config = Config()
    results: list[bool] = []

    if REAL_DATA.is_file():
        demos, _ = load_demonstrations(REAL_DATA)
        report, seconds = _timed(
            lambda: evaluate(demos, methods, folds=args.folds, config=config, source=str(REAL_DATA))
        )
        print(report.table())
        if args.markdown:
            print(_markdown(report))
        fit_times, fit_cpu = [], []
        for _ in range(3):
            start, cpu = time.perf_counter(), time.process_time()
            fit_model(demos, config.fit)
            fit_times.append(time.perf_counter() - start)
            fit_cpu.append(time.process_time() - cpu)
        fit_seconds = min(fit_cpu)  # CPU time: on a shared machine the wall time measures the others' load
        print(
            f"evaluation took {seconds:.1f} s ({len(methods)} methods, {args.folds} folds); a fit of the real data "
            f"with {default}: wall {', '.join(f'{t:.3f}' for t in fit_times)} s, CPU "
            f"{', '.join(f'{t:.3f}' for t in fit_cpu)} s (load average {os.getloadavg()[0]:.1f})"
        )
        print("targets on the real data (issue 10 §3):")
        results += _real_targets(report, default, fit_seconds)
    else:
        print(f"real data not found at {REAL_DATA}: its evaluation is skipped")
    print()

    demos, _ = load_demonstrations(None)
    truth = generate_demonstrations().true_components()
    report, seconds = _timed(
        lambda: evaluate(
            demos, methods, folds=args.folds, config=config, truth=truth, source="the bundled demonstrations"
        )
    )
    print(report.table())
    if args.markdown:
        print(_markdown(report))
    print(f"evaluation took {seconds:.1f} s ({len(methods)} methods, {args.folds} folds)")
    print("targets on the bundled data:")
    results += _bundled_targets(report, default)
    print()
    print(f"issue 10 targets: {sum(results)} of {len(results)} PASS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
