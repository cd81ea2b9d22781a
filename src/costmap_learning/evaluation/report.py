"""The evaluation report: one row of scores per method, as JSON-ready data and as a text table."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from costmap_learning.evaluation.metrics import LogLikelihoodSummary, NextObjectSummary

__all__ = ["EvaluationReport", "MethodScores", "TypeScores"]

NEXT_OBJECT_EPISODE = "episode"
"""Next-object protocol with an ``episode`` column: the other objects of the left-out row's episode are placed."""

NEXT_OBJECT_NEARBY = "nearby"
"""The stand-in without episodes: the nearest demonstrated object of every other type within a radius."""


@dataclass(frozen=True)
class TypeScores:
    """The metrics of one method for one object type, pooled over the groups (to find what scores badly).

    Attributes
    ----------
    object_type : str
    symmetric : bool
        Whether the catalogue declares the type rotationally symmetric.
    log_likelihood, yaw : LogLikelihoodSummary
    coverage : float
    next_object : NextObjectSummary
    """

    object_type: str
    symmetric: bool
    log_likelihood: LogLikelihoodSummary
    coverage: float
    yaw: LogLikelihoodSummary
    next_object: NextObjectSummary

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every float finite or None."""
        return {
            "symmetric": self.symmetric,
            "log_likelihood": _summary(self.log_likelihood),
            "coverage": _num(self.coverage),
            "yaw_log_likelihood": _summary(self.yaw),
            "next_object": _next_object(self.next_object),
        }


@dataclass(frozen=True)
class MethodScores:
    """Every metric of one method.

    Attributes
    ----------
    method : str
        The fit method (``FitConfig.method``).
    log_likelihood : LogLikelihoodSummary
        Held-out log-likelihood per demonstration of the normalised position density (natural log, of a
        density per m^2).
    coverage : float
        Share of held-out demonstrations within Mahalanobis distance 3 of at least one component.
    yaw : LogLikelihoodSummary
        Held-out yaw log-likelihood (per rad) under the orientation model of the most probable component,
        for the types the catalogue does not declare symmetric.
    yaw_symmetric : LogLikelihoodSummary
        The same for the types declared rotationally symmetric.
    next_object : NextObjectSummary
        Leave one object out, place the others, ask for its type.
    k_recovery : float or None
        Share of (group, type) pairs whose fitted component count is the generator's truth; None without truth.
    k_misses : tuple of (group, type, fitted k, true k)
    unscored : int
        Held-out rows that could not be scored: the fold's model left their type out (fewer than
        ``minimum_sample_size`` training rows).
    per_type : tuple of TypeScores
        The same metrics per object type, sorted by type.
    """

    method: str
    log_likelihood: LogLikelihoodSummary
    coverage: float
    yaw: LogLikelihoodSummary
    yaw_symmetric: LogLikelihoodSummary
    next_object: NextObjectSummary
    k_recovery: float | None = None
    k_misses: tuple[tuple[tuple[str, str, str, str], str, int, int], ...] = ()
    unscored: int = 0
    per_type: tuple[TypeScores, ...] = ()

    def to_dict(self, *, per_type: bool = False) -> dict[str, Any]:
        """JSON-ready: every float finite or None (NaN and infinities become None).

        With ``per_type``, also ``"per_type"``: the metrics of every object type.
        """
        out = {
            "method": self.method,
            "log_likelihood": _summary(self.log_likelihood),
            "coverage": _num(self.coverage),
            "yaw_log_likelihood": _summary(self.yaw),
            "yaw_log_likelihood_symmetric": _summary(self.yaw_symmetric),
            "next_object": _next_object(self.next_object),
            "k_recovery": _num(self.k_recovery),
            "k_misses": [
                {"group": list(key), "object_type": otype, "fitted": fitted, "true": true}
                for key, otype, fitted, true in self.k_misses
            ],
            "unscored": self.unscored,
        }
        if per_type:
            out["per_type"] = {t.object_type: t.to_dict() for t in self.per_type}
        return out


@dataclass(frozen=True)
class EvaluationReport:
    """What ``evaluate`` measured.

    Attributes
    ----------
    source : str
        Where the demonstrations came from.
    n_rows : int
        Demonstration rows.
    folds : int
        K of the K-fold split.
    held_out : int
        Rows that were held out once (those of a (group, type) with at least ``folds`` rows).
    next_object_protocol : str
        ``"episode"`` or ``"nearby"`` (the stand-in, which flatters).
    nearby_radius : float
        The stand-in's radius, metres.
    methods : tuple of MethodScores
        One per evaluated method, in the order asked.
    """

    source: str
    n_rows: int
    folds: int
    held_out: int
    next_object_protocol: str
    nearby_radius: float
    methods: tuple[MethodScores, ...]

    def to_dict(self, *, per_type: bool = False) -> dict[str, Any]:
        """JSON-ready (``json.dumps(..., allow_nan=False)`` works); ``per_type`` adds each method's per-type scores."""
        return {
            "source": self.source,
            "n_rows": self.n_rows,
            "folds": self.folds,
            "held_out": self.held_out,
            "next_object_protocol": self.next_object_protocol,
            "nearby_radius_m": self.nearby_radius,
            "notes": list(self.notes()),
            "methods": [m.to_dict(per_type=per_type) for m in self.methods],
        }

    def notes(self) -> tuple[str, ...]:
        """The protocol in words, printed under the table."""
        lines = [
            f"held out: {self.folds}-fold KFold(shuffle, seed 0) within each group and object type, fitted once "
            f"per fold on the other folds' rows; {self.held_out} of {self.n_rows} rows held out",
        ]
        if self.next_object_protocol == NEXT_OBJECT_EPISODE:
            lines.append("next object: the other objects of the left-out row's episode are placed")
        else:
            lines.append(
                f"next object: no episode column, so the stand-in places the nearest demonstrated object of "
                f"every other type within {self.nearby_radius:g} m of the left-out row; it flatters (the "
                "neighbours are chosen knowing where the row is)"
            )
        unscored = {m.method: m.unscored for m in self.methods if m.unscored}
        if unscored:
            lines.append(f"rows not scored (type left out of the fold's model): {unscored}")
        return tuple(lines)

    def table(self) -> str:
        """The report as a text table, one row per method, and the notes under it."""
        header = (
            "method",
            "n",
            "ll mean",
            "ll median",
            "ll worst",
            "coverage",
            "yaw ll",
            "yaw ll sym",
            "next n",
            "next median",
            "next p90",
            "<=5cm",
            "<=10cm",
            "<=20cm",
            "k recovery",
        )
        rows: list[tuple[str, ...]] = [header]
        for m in self.methods:
            nxt = m.next_object
            within = [nxt.within.get(r, math.nan) for r in (0.05, 0.10, 0.20)]
            rows.append(
                (
                    m.method,
                    str(m.log_likelihood.n),
                    _fmt(m.log_likelihood.mean),
                    _fmt(m.log_likelihood.median),
                    _fmt(m.log_likelihood.worst),
                    _pct(m.coverage),
                    _fmt(m.yaw.mean),
                    _fmt(m.yaw_symmetric.mean),
                    str(nxt.n),
                    _cm(nxt.median),
                    _cm(nxt.p90),
                    *(_pct(w) for w in within),
                    "n/a" if m.k_recovery is None else _pct(m.k_recovery),
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
        lines = [
            "  ".join(
                cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(r, widths, strict=True))
            )
            for r in rows
        ]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join([f"evaluate: {self.source} ({self.n_rows} rows)", *lines, *self.notes()])


def _num(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _summary(s: LogLikelihoodSummary) -> dict[str, Any]:
    return {"n": s.n, "mean": _num(s.mean), "median": _num(s.median), "worst": _num(s.worst)}


def _next_object(n: NextObjectSummary) -> dict[str, Any]:
    return {
        "n": n.n,
        "unanswered": n.unanswered,
        "median_m": _num(n.median),
        "p90_m": _num(n.p90),
        "within": {f"{r:g}": _num(share) for r, share in n.within.items()},
    }


def _fmt(value: float) -> str:
    if math.isnan(value):
        return "n/a"
    if math.isinf(value):
        return "-inf" if value < 0 else "inf"
    return f"{value:.2f}" if abs(value) < 1000 else f"{value:.0f}"


def _pct(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{100.0 * value:.1f}%"


def _cm(value: float) -> str:
    if math.isnan(value):
        return "n/a"
    return "inf" if math.isinf(value) else f"{100.0 * value:.1f} cm"
