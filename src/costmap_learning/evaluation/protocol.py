"""How ``evaluate`` holds demonstrations out, fits, asks and scores (issue 10 §1).

The protocol, for each method:

1. **Folds.** Within each (group, object type), the rows are split by ``KFold(folds, shuffle=True,
   random_state=0)`` in file order (:func:`assign_folds`). Only the types the real fit keeps (at least
   ``minimum_sample_size`` rows in the group) are held out, and only when they have at least ``folds`` rows;
   the rows of other types are training rows of every fold (they can still be placed objects).
2. **Fit per fold.** For fold f, the whole model is fitted with :func:`~costmap_learning.model.fitting.fit_model`
   on every row not in fold f, exactly as a real fit (the method's ``FitConfig``, the config's table and
   catalogue), except that ``minimum_sample_size`` is scaled by ``(folds - 1) / folds``
   (:func:`fold_minimum_sample_size`) so that a type the real fit keeps stays in every fold's model. So each
   type's destination costmap is fitted on that type's training rows only, and a held-out row is never in the
   data of the model that scores it. A held-out row whose type is still missing from the fold's model is
   counted as *unscored*.
3. **Score each held-out row** under its type's fold costmap: the normalised position log-density (background
   included), the Mahalanobis distance to every component, and the yaw log-density under the orientation model
   of the row's most probable component (:mod:`costmap_learning.model.density`).
4. **Next object.** Each held-out row is also a query: the other objects are placed (:func:`episode_neighbours`
   with an ``episode`` column, else the stand-in :func:`nearby_neighbours`), the fold's model is asked for the
   row's type (``Placements.costmap``), and the error is the distance from the row's position to the mean of
   the answer's highest-weight component (the lowest index on ties). "No free placement" counts as infinitely
   far. The placed objects may be training rows of the fold; only the left-out row itself is held out.
   Footprints (:mod:`costmap_learning.query.footprints`) apply with episodes only: the stand-in's neighbours
   come from different demonstrations and may overlap where no real table had both.
5. **k recovery**, when the generator's truth is given: one fit on all rows, and the share of (group, type)
   whose destination component count is the true one.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt
from sklearn.model_selection import KFold

from costmap_learning.config import Config
from costmap_learning.demonstrations.records import Demonstrations, GroupKey
from costmap_learning.errors import EvaluationError, NoFreePlacementError, did_you_mean
from costmap_learning.evaluation.metrics import (
    coverage,
    k_recovery,
    summarise_log_likelihood,
    summarise_next_object,
)
from costmap_learning.evaluation.report import (
    NEXT_OBJECT_EPISODE,
    NEXT_OBJECT_NEARBY,
    EvaluationReport,
    MethodScores,
    TypeScores,
)
from costmap_learning.model import density
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.records import PlacementModel
from costmap_learning.objects import ObjectCatalogue
from costmap_learning.query.placements import Placements
from costmap_learning.query.vocabulary import Vocabulary

__all__ = [
    "DEFAULT_METHODS",
    "NEARBY_RADIUS",
    "assign_folds",
    "check_methods",
    "episode_neighbours",
    "evaluate",
    "fold_minimum_sample_size",
    "known_methods",
    "nearby_neighbours",
    "next_object_error",
]

logger = logging.getLogger(__name__)

DEFAULT_METHODS = ("thesis", "regularised")
"""The methods :func:`evaluate` compares when none are named: the seed procedure and the per-type mixtures.

The CLI's ``evaluate`` compares every method the model code knows (``place_settings``, the default, too)."""

NEARBY_RADIUS = 0.35
"""The stand-in's radius, metres: the nearest object of every other type this close to the row is placed."""

Placed = tuple[str, float, float]
Progress = Callable[[str], None]


def known_methods() -> tuple[str, ...]:
    """The fit methods the model code accepts (:data:`costmap_learning.config.FIT_METHODS`)."""
    from costmap_learning import config

    return tuple(config.FIT_METHODS)


def check_methods(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` without repeats, each checked against :func:`known_methods`.

    Raises
    ------
    EvaluationError
        For an unknown method, listing the known ones and the nearest.
    """
    known = known_methods()
    out: list[str] = []
    for name in names:
        if name not in known:
            raise EvaluationError(
                f"unknown method {name!r}; known methods are {', '.join(known)}{did_you_mean(str(name), known)}"
            )
        if name not in out:
            out.append(name)
    if not out:
        raise EvaluationError(f"name at least one method to evaluate; known methods are {', '.join(known)}")
    return tuple(out)


def _row_groups(demos: Demonstrations) -> dict[GroupKey, npt.NDArray[np.int64]]:
    """Row indices of every group, in file order."""
    out: dict[GroupKey, list[int]] = {}
    for i, key in enumerate(zip(demos.kitchen, demos.human, demos.table, demos.context, strict=True)):
        out.setdefault((str(key[0]), str(key[1]), str(key[2]), str(key[3])), []).append(i)
    return {key: np.asarray(rows, dtype=np.int64) for key, rows in sorted(out.items())}


def assign_folds(demos: Demonstrations, folds: int, minimum_sample_size: int = 2) -> npt.NDArray[np.int64]:
    """The fold each row is held out in: KFold(folds, shuffle, seed 0) within each (group, object type).

    Parameters
    ----------
    demos : Demonstrations
    folds : int
        At least 2.
    minimum_sample_size : int
        Types with fewer rows in a group are not in the real model, so they are not held out.

    Returns
    -------
    ndarray of int, shape (n_rows,)
        In ``0..folds-1``; ``-1`` for the rows of a (group, type) with fewer than ``folds`` or
        ``minimum_sample_size`` rows, which are never held out (they stay training rows of every fold).

    Raises
    ------
    EvaluationError
        If ``folds`` is not an integer >= 2, or no (group, type) has enough rows to be held out.
    """
    if isinstance(folds, bool) or not isinstance(folds, int) or folds < 2:
        raise EvaluationError(f"folds must be an integer >= 2 (each row is held out once), got {folds!r}")
    fold = np.full(demos.n_rows, -1, dtype=np.int64)
    largest = 0
    for rows in _row_groups(demos).values():
        types = demos.object_type[rows]
        for otype in sorted(set(types.tolist())):
            mine = rows[types == otype]
            largest = max(largest, int(mine.size))
            if mine.size < max(folds, minimum_sample_size):
                continue
            for f, (_, test) in enumerate(KFold(folds, shuffle=True, random_state=0).split(mine)):
                fold[mine[test]] = f
    if not (fold >= 0).any():
        if largest < 2:
            raise EvaluationError(
                f"no object type of any group has 2 rows (at most {largest}), so nothing can be held out; "
                "evaluate needs at least 2 demonstrations of a type in a group"
            )
        if largest < folds:
            raise EvaluationError(
                f"folds={folds} is more than the rows of any object type in any group (at most {largest}), "
                f"so nothing can be held out; give folds between 2 and {max(2, largest)}"
            )
        raise EvaluationError(
            f"no object type of any group has minimum_sample_size={minimum_sample_size} rows (at most "
            f"{largest}), so the fit would keep none; nothing to evaluate"
        )
    return fold


def episode_neighbours(demos: Demonstrations, row: int) -> list[Placed]:
    """The other objects of ``row``'s episode (same group and episode), as placed (type, x, y).

    Raises
    ------
    EvaluationError
        If the demonstrations have no episode column.
    """
    if demos.episode is None:
        raise EvaluationError("the demonstrations have no episode column; use nearby_neighbours")
    same = (
        (demos.episode == demos.episode[row])
        & (demos.kitchen == demos.kitchen[row])
        & (demos.human == demos.human[row])
        & (demos.table == demos.table[row])
        & (demos.context == demos.context[row])
    )
    same[row] = False
    return [
        (str(demos.object_type[i]), float(demos.to_xy[i, 0]), float(demos.to_xy[i, 1])) for i in np.flatnonzero(same)
    ]


def nearby_neighbours(demos: Demonstrations, row: int, radius: float = NEARBY_RADIUS) -> list[Placed]:
    """The stand-in without episodes: for every other type of ``row``'s group, its nearest row within ``radius``.

    The neighbours are chosen knowing where the left-out object is, which flatters the model.

    Returns
    -------
    list of (type, x, y)
        Sorted by type name.
    """
    group = (
        (demos.kitchen == demos.kitchen[row])
        & (demos.human == demos.human[row])
        & (demos.table == demos.table[row])
        & (demos.context == demos.context[row])
    )
    own = demos.object_type[row]
    candidates = np.flatnonzero(group & (demos.object_type != own))
    if candidates.size == 0:
        return []
    dist = np.hypot(*(demos.to_xy[candidates] - demos.to_xy[row]).T)
    out: list[Placed] = []
    types = demos.object_type[candidates]
    for otype in sorted(set(types.tolist())):
        mine = types == otype
        best = int(np.argmin(np.where(mine, dist, np.inf)))
        if dist[best] <= radius:
            i = candidates[best]
            out.append((str(otype), float(demos.to_xy[i, 0]), float(demos.to_xy[i, 1])))
    return out


def next_object_error(
    placements: Placements, key: GroupKey, object_type: str, truth_xy: Sequence[float], placed: Iterable[Placed]
) -> float:
    """Distance, metres, from ``truth_xy`` to the mean of the answer's highest-weight component.

    Returns ``inf`` when the answer is "no free placement".
    """
    try:
        answer = placements.costmap(
            object_type, kitchen=key[0], human=key[1], table=key[2], context=key[3], placed=list(placed)
        )
    except NoFreePlacementError:
        return math.inf
    best = max(answer.components, key=lambda c: c.weight)  # max keeps the first (lowest index) on ties
    return math.hypot(best.mean[0] - float(truth_xy[0]), best.mean[1] - float(truth_xy[1]))


def fold_minimum_sample_size(minimum: int, folds: int) -> int:
    """``minimum_sample_size`` of a fold's fit: scaled by ``(folds - 1) / folds``, at least 2.

    A type with ``minimum`` rows keeps at least ``floor(minimum * (folds - 1) / folds)`` of them in every
    fold's training rows, so a type that the real fit keeps is in every fold's model too.
    """
    return max(2, (minimum * (folds - 1)) // folds)


def _fit(
    demos: Demonstrations, config: Config, method: str, catalogue: ObjectCatalogue, *, minimum: int | None = None
) -> PlacementModel:
    """The real fit of ``demos`` with ``method``, serial (the evaluation should not flood a shared machine)."""
    # As the real fit: the configured catalogue; each group's background covers the padded rectangle of its
    # destinations; the seats sit on the [table] rectangle's edges when it holds the placements (the rows
    # are evaluated in the map frame, so a [tables.NAME] top does not apply).
    fit = replace(config.fit, method=method, n_jobs=1)
    if minimum is not None:
        fit = replace(fit, minimum_sample_size=minimum)
    return fit_model(demos, fit, catalogue=catalogue, table=config.table)


def _score_method(
    demos: Demonstrations,
    method: str,
    fold: npt.NDArray[np.int64],
    folds: int,
    config: Config,
    catalogue: ObjectCatalogue,
    vocabulary: Vocabulary | None,
    truth: Mapping[tuple[GroupKey, str], int] | None,
    progress: Progress | None,
) -> MethodScores:
    types: list[str] = []  # the object type of every scored row, aligned with the lists below
    loglik: list[float] = []
    mahal_min: list[float] = []
    yaw: list[float] = []
    errors: list[float] = []
    unscored = 0
    with_episodes = demos.episode is not None
    for f in range(folds):
        if progress is not None:
            progress(f"{method}: fold {f + 1} of {folds}")
        test = np.flatnonzero(fold == f)
        model = _fit(
            demos.select(fold != f),
            config,
            method,
            catalogue,
            minimum=fold_minimum_sample_size(config.fit.minimum_sample_size, folds),
        )
        # With episodes the placed objects stood on one table together, so footprints exclude what a planner's
        # answer would exclude. The stand-in's neighbours come from different demonstrations, which may
        # overlap where no real table had both, so there the answer is the model's without footprints.
        placements = Placements(model, vocabulary, footprints=with_episodes, catalogue=catalogue)
        by_item: dict[tuple[GroupKey, str], list[int]] = {}
        for t in test.tolist():
            key = (str(demos.kitchen[t]), str(demos.human[t]), str(demos.table[t]), str(demos.context[t]))
            by_item.setdefault((key, str(demos.object_type[t])), []).append(t)
        for (key, otype), rows in sorted(by_item.items()):
            group = model.groups.get(key)
            item = None if group is None else group.items.get(otype)
            if item is None:
                unscored += len(rows)
                continue
            params = item.destination
            xy = demos.to_xy[rows]
            types.extend([otype] * len(rows))
            loglik.extend(density.position_log_density(params, xy).tolist())
            mahal_min.extend(density.mahalanobis_distances(params, xy).min(axis=1).tolist())
            comp = density.most_probable_component(params, xy)
            yaw.extend(density.yaw_log_density(params, comp, demos.to_yaw[rows]).tolist())
            for i in rows:
                placed = episode_neighbours(demos, i) if with_episodes else nearby_neighbours(demos, i)
                errors.append(next_object_error(placements, key, otype, demos.to_xy[i], placed))
    kinds = np.asarray(types, dtype=str)
    ll_a, mahal_a, yaw_a, err_a = (np.asarray(v, dtype=np.float64) for v in (loglik, mahal_min, yaw, errors))
    symmetric = np.array([catalogue.get(t).symmetric for t in types], dtype=bool)
    per_type = tuple(
        TypeScores(
            object_type=otype,
            symmetric=catalogue.get(otype).symmetric,
            log_likelihood=summarise_log_likelihood(ll_a[kinds == otype]),
            coverage=coverage(mahal_a[kinds == otype].reshape(-1, 1)),
            yaw=summarise_log_likelihood(yaw_a[kinds == otype]),
            next_object=summarise_next_object(err_a[kinds == otype]),
        )
        for otype in sorted(set(types))
    )
    k_share: float | None = None
    misses: tuple[tuple[GroupKey, str, int, int], ...] = ()
    if truth is not None:
        full = _fit(demos, config, method, catalogue)
        fitted = {
            (key, otype): item.destination.n_components
            for key, group in full.groups.items()
            for otype, item in group.items.items()
        }
        share, misses = k_recovery(fitted, truth)
        k_share = None if math.isnan(share) else share
    return MethodScores(
        method=method,
        log_likelihood=summarise_log_likelihood(loglik),
        coverage=coverage(mahal_a.reshape(-1, 1)),
        yaw=summarise_log_likelihood(yaw_a[~symmetric]),
        yaw_symmetric=summarise_log_likelihood(yaw_a[symmetric]),
        next_object=summarise_next_object(err_a),
        k_recovery=k_share,
        k_misses=misses,
        unscored=unscored,
        per_type=per_type,
    )


def evaluate(
    demos: Demonstrations,
    methods: Sequence[str] = DEFAULT_METHODS,
    *,
    folds: int = 5,
    config: Config | None = None,
    catalogue: ObjectCatalogue | None = None,
    vocabulary: Vocabulary | None = None,
    truth: Mapping[tuple[GroupKey, str], int] | None = None,
    source: str = "",
    progress: Progress | None = None,
) -> EvaluationReport:
    """Score every method on held-out demonstrations (the protocol of the module docstring).

    Parameters
    ----------
    demos : Demonstrations
        The rows to evaluate on.
    methods : sequence of str
        Fit methods (``FitConfig.method``), in the order the report lists them.
    folds : int
        K of the K-fold split, at least 2.
    config : Config, optional
        Fit parameters, table and vocabulary file, as for a real fit; ``FitConfig.method`` is replaced by
        each method in turn.
    catalogue : ObjectCatalogue, optional
        Which types are rotationally symmetric (their yaw log-likelihood is reported apart); default
        ``config.catalogue()``.
    vocabulary : Vocabulary, optional
        Type names for the next-object queries.
    truth : Mapping of (group, type) to int, optional
        The true component counts of generated data (``GeneratedDemonstrations.true_components()``); without
        it, k recovery is not measured.
    source : str
        Named in the report.
    progress : callable, optional
        Called with a short line before each fold is fitted.

    Returns
    -------
    EvaluationReport

    Raises
    ------
    EvaluationError
        For an unknown method, ``folds`` < 2, or ``folds`` larger than every (group, type)'s row count.
    """
    config = config or Config()
    catalogue = catalogue or config.catalogue()
    names = check_methods(methods)
    fold = assign_folds(demos, folds, config.fit.minimum_sample_size)
    scores = tuple(_score_method(demos, m, fold, folds, config, catalogue, vocabulary, truth, progress) for m in names)
    return EvaluationReport(
        source=source,
        n_rows=demos.n_rows,
        folds=folds,
        held_out=int((fold >= 0).sum()),
        next_object_protocol=NEXT_OBJECT_EPISODE if demos.episode is not None else NEXT_OBJECT_NEARBY,
        nearby_radius=NEARBY_RADIUS,
        methods=scores,
    )
