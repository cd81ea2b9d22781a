"""The evaluate protocol on small hand-made data: folds, held-out scores, next object, k recovery."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from sklearn.model_selection import KFold

from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.csv_loader import parse_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.errors import EvaluationError
from costmap_learning.evaluation import evaluate
from costmap_learning.evaluation.metrics import summarise_next_object
from costmap_learning.evaluation.protocol import (
    assign_folds,
    check_methods,
    episode_neighbours,
    fold_minimum_sample_size,
    nearby_neighbours,
)
from costmap_learning.model.fitting import fit_model
from costmap_learning.objects import ObjectCatalogue

THESIS_K1 = Config(fit=FitConfig(method="thesis", k_min=1, k_max=1))
"""The thesis fit with one component: a Gaussian mixture of k=1 is the sample mean and (biased) covariance."""


def _blob(rng: np.random.Generator, otype: str, centre: tuple[float, float], n: int, yaw: float) -> list:
    xy = rng.multivariate_normal(centre, [[0.004, 0.001], [0.001, 0.002]], size=n)
    yaws = rng.normal(yaw, 0.15, size=n)
    return [(otype, float(x), float(y), float(a), "E") for (x, y), a in zip(xy, yaws, strict=True)]


# -- folds ------------------------------------------------------------------------------------------------


def test_folds_are_kfold_within_each_type_and_small_types_are_never_held_out(make_demos, rng) -> None:
    rows = _blob(rng, "Cup", (0, 0), 23, 0.0) + _blob(rng, "KnifeTable", (1, 0), 12, 0.0)
    rows += _blob(rng, "SpoonSoup", (2, 0), 4, 0.0)  # fewer rows than folds
    demos = make_demos(rows)
    fold = assign_folds(demos, 5)
    cups = np.flatnonzero(demos.object_type == "Cup")
    expected = np.full(cups.size, -1)
    for f, (_, test) in enumerate(KFold(5, shuffle=True, random_state=0).split(cups)):
        expected[test] = f
    np.testing.assert_array_equal(fold[cups], expected)
    assert sorted(np.bincount(fold[demos.object_type == "KnifeTable"]).tolist()) == [2, 2, 2, 3, 3]
    assert (fold[demos.object_type == "SpoonSoup"] == -1).all()
    # a type below minimum_sample_size is not in the real model, so it is not held out either
    assert (assign_folds(demos, 5, minimum_sample_size=13)[demos.object_type == "KnifeTable"] == -1).all()


def test_bad_folds_are_refused_with_a_clear_message(make_demos, rng) -> None:
    demos = make_demos(_blob(rng, "Cup", (0, 0), 12, 0.0))
    with pytest.raises(EvaluationError, match="folds must be an integer >= 2"):
        assign_folds(demos, 1)
    with pytest.raises(EvaluationError, match=r"folds=13 is more than the rows of any object type .*at most 12"):
        assign_folds(demos, 13)
    with pytest.raises(EvaluationError, match="minimum_sample_size=20"):
        assign_folds(demos, 5, minimum_sample_size=20)
    with pytest.raises(EvaluationError, match=r"no object type of any group has 2 rows \(at most 1\), so nothing"):
        assign_folds(make_demos(_blob(rng, "Cup", (0, 0), 1, 0.0)), 2)


def test_fold_minimum_sample_size_keeps_every_type_of_the_real_fit() -> None:
    assert fold_minimum_sample_size(10, 5) == 8  # 10 rows in 5 folds leave 8 training rows
    assert fold_minimum_sample_size(2, 5) == 2


def test_methods_are_checked_against_the_model_code() -> None:
    assert check_methods(["thesis", "regularised", "thesis"]) == ("thesis", "regularised")
    with pytest.raises(EvaluationError, match=r"unknown method 'thesys'; known methods are .*did you mean 'thesis'"):
        check_methods(["thesys"])
    with pytest.raises(EvaluationError, match="at least one method"):
        check_methods([])


# -- held-out position and yaw scores ---------------------------------------------------------------------


def _log_gaussian(points: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    d = points - mean
    m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    return -math.log(2 * math.pi) - 0.5 * math.log(np.linalg.det(cov)) - 0.5 * m2


def _log_wrapped_normal(yaws: np.ndarray, train: np.ndarray) -> np.ndarray:
    c, s = np.cos(train).mean(), np.sin(train).mean()
    mean, var = math.atan2(s, c), -2.0 * math.log(math.hypot(c, s))
    d = np.angle(np.exp(1j * (yaws - mean)))
    k = np.arange(-4, 5)[:, None] * 2 * math.pi
    return np.log(np.exp(-((d[None, :] + k) ** 2) / (2 * var)).sum(axis=0) / math.sqrt(2 * math.pi * var))


def test_held_out_scores_equal_the_gaussian_fitted_on_the_training_folds_only(make_demos, rng) -> None:
    rows = _blob(rng, "SpoonSoup", (0.0, 0.0), 20, 1.0) + _blob(rng, "PlateClassic28", (1.0, 0.5), 15, -2.0)
    demos = make_demos(rows)
    report = evaluate(demos, ["thesis"], folds=5, config=THESIS_K1)
    scores = report.methods[0]

    fold = assign_folds(demos, 5, 10)
    loglik, mahal, yaw_spoon, yaw_plate = [], [], [], []
    for otype in ("SpoonSoup", "PlateClassic28"):
        mine = demos.object_type == otype
        for f in range(5):
            train, test = mine & (fold != f), mine & (fold == f)
            mean = demos.to_xy[train].mean(axis=0)
            cov = np.cov(demos.to_xy[train].T, bias=True) + 1e-6 * np.eye(2)  # scikit-learn's reg_covar
            loglik.extend(_log_gaussian(demos.to_xy[test], mean, cov))
            d = demos.to_xy[test] - mean
            mahal.extend(np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)))
            yaw = _log_wrapped_normal(demos.to_yaw[test], demos.to_yaw[train])
            (yaw_spoon if otype == "SpoonSoup" else yaw_plate).extend(yaw)
    assert scores.log_likelihood.n == 35 and report.held_out == 35
    assert scores.log_likelihood.mean == pytest.approx(np.mean(loglik), rel=1e-6)
    assert scores.log_likelihood.median == pytest.approx(np.median(loglik), rel=1e-6)
    assert scores.log_likelihood.worst == pytest.approx(np.min(loglik), rel=1e-6)
    assert scores.coverage == pytest.approx(np.mean(np.array(mahal) <= 3.0))
    # the plate is declared rotationally symmetric, so its yaws are reported apart
    assert (scores.yaw.n, scores.yaw_symmetric.n) == (20, 15)
    assert scores.yaw.mean == pytest.approx(np.mean(yaw_spoon), rel=1e-6)
    assert scores.yaw_symmetric.mean == pytest.approx(np.mean(yaw_plate), rel=1e-6)
    assert scores.unscored == 0
    # the same metrics per type: the first 20 hand-computed rows are the spoons'
    plate, spoon = scores.per_type  # sorted by type
    assert (spoon.object_type, spoon.symmetric, plate.object_type, plate.symmetric) == (
        "SpoonSoup",
        False,
        "PlateClassic28",
        True,
    )
    assert spoon.log_likelihood.mean == pytest.approx(np.mean(loglik[:20]), rel=1e-6)
    assert plate.log_likelihood.worst == pytest.approx(np.min(loglik[20:]), rel=1e-6)
    assert plate.coverage == pytest.approx(np.mean(np.array(mahal[20:]) <= 3.0))
    assert plate.yaw.mean == pytest.approx(np.mean(yaw_plate), rel=1e-6)
    assert set(report.to_dict(per_type=True)["methods"][0]["per_type"]) == {"SpoonSoup", "PlateClassic28"}
    assert "per_type" not in report.to_dict()["methods"][0]  # compact by default (the HTTP API, the viewer)


def test_held_out_yaws_are_scored_under_their_most_probable_component(make_demos, rng) -> None:
    """Two seats of one type, 1 m apart, laid facing opposite ways: each held-out yaw is scored under the
    wrapped normal of its own seat's component (the most probable for its position), never the other's."""
    rows = _blob(rng, "SpoonSoup", (0.0, 0.0), 15, 1.0) + _blob(rng, "SpoonSoup", (1.0, 0.0), 15, -2.0)
    demos = make_demos(rows)
    two = Config(fit=FitConfig(method="thesis", k_min=2, k_max=2))
    scores = evaluate(demos, ["thesis"], folds=5, config=two).methods[0]

    fold = assign_folds(demos, 5, 10)
    seat = (demos.to_xy[:, 0] > 0.5).astype(int)
    expected = []
    for f in range(5):
        for s in (0, 1):
            train, test = (fold != f) & (seat == s), (fold == f) & (seat == s)
            expected.extend(_log_wrapped_normal(demos.to_yaw[test], demos.to_yaw[train]))
    assert scores.yaw.n == 30
    assert scores.yaw.mean == pytest.approx(np.mean(expected), rel=1e-6)
    assert scores.yaw.worst > -5.0  # scored under the other seat's component, a yaw 3 rad off would be < -100


def test_the_catalogue_decides_which_yaws_are_reported_apart(make_demos, rng) -> None:
    demos = make_demos(_blob(rng, "SpoonSoup", (0.0, 0.0), 10, 1.0) + _blob(rng, "PlateClassic28", (1.0, 0.5), 10, 0.0))
    report = evaluate(demos, ["thesis"], folds=2, config=THESIS_K1, catalogue=ObjectCatalogue(objects={}))
    assert (report.methods[0].yaw.n, report.methods[0].yaw_symmetric.n) == (20, 0)
    assert math.isnan(report.methods[0].yaw_symmetric.mean)
    assert "n/a" in report.table().splitlines()[-3]  # the yaw ll sym column of the method's row


# -- next object ------------------------------------------------------------------------------------------


def test_episode_neighbours_are_the_other_objects_of_the_episode(make_demos) -> None:
    demos = make_demos(
        [("Cup", 0, 0, 0, "E1"), ("Cup", 1, 0, 0, "E1"), ("PlateClassic28", 0, 0.2, 0, "E1"), ("Cup", 5, 5, 0, "E2")]
    )
    assert episode_neighbours(demos, 0) == [("Cup", 1.0, 0.0), ("PlateClassic28", 0.0, 0.2)]
    assert episode_neighbours(demos, 3) == []
    with pytest.raises(EvaluationError, match="no episode column"):
        episode_neighbours(make_demos([("Cup", 0, 0, 0, "E1")], episodes=False), 0)


def test_nearby_neighbours_place_the_nearest_of_each_other_type_within_35_cm(make_demos) -> None:
    demos = make_demos(
        [
            ("Cup", 0.0, 0.0, 0, ""),
            ("PlateClassic28", 0.30, 0.0, 0, ""),  # nearest plate, 30 cm: placed
            ("PlateClassic28", 0.0, 0.34, 0, ""),  # a farther plate: not placed
            ("KnifeTable", 0.36, 0.0, 0, ""),  # beyond 35 cm: not placed
            ("Cup", 0.05, 0.0, 0, ""),  # same type: never placed
        ],
        episodes=False,
    )
    assert nearby_neighbours(demos, 0) == [("PlateClassic28", 0.30, 0.0)]
    assert nearby_neighbours(demos, 0, radius=0.4) == [("KnifeTable", 0.36, 0.0), ("PlateClassic28", 0.30, 0.0)]


def _expected_next_object_errors(demos, folds: int) -> list[float]:
    """By hand: each left-out object's answer is the mean of its seat's training rows of its type."""
    fold = assign_folds(demos, folds, 10)
    errors = []
    for i in np.flatnonzero(fold >= 0):
        seat = demos.to_xy[:, 0].round() == round(demos.to_xy[i, 0])
        same = (demos.object_type == demos.object_type[i]) & seat & (fold != fold[i])
        errors.append(float(np.hypot(*(demos.to_xy[same].mean(axis=0) - demos.to_xy[i]))))
    return errors


@pytest.mark.parametrize("episodes", [True, False])
def test_next_object_error_on_two_seats_by_hand(make_demos, two_seats, episodes) -> None:
    demos = make_demos(two_seats, episodes=episodes)
    config = Config(fit=FitConfig(method="thesis", k_min=2, k_max=2))
    report = evaluate(demos, ["thesis"], folds=5, config=config)
    got = report.methods[0].next_object
    want = summarise_next_object(_expected_next_object_errors(demos, 5))
    assert got.n == want.n == 40 and got.unanswered == 0
    assert got.median == pytest.approx(want.median, rel=1e-6)
    assert got.p90 == pytest.approx(want.p90, rel=1e-6)
    assert got.within == want.within
    assert report.next_object_protocol == ("episode" if episodes else "nearby")
    assert ("it flatters" in report.table()) is not episodes


# -- k recovery -------------------------------------------------------------------------------------------


def test_true_components_of_the_generator() -> None:
    generated = generate_demonstrations()
    truth = generated.true_components()
    assert len(truth) == 4 * 9  # 4 groups, 6 setting types and 3 shared ones
    assert {k for (_, t), k in truth.items() if t in ("Cup", "KnifeTable")} == {3}
    assert {k for (_, t), k in truth.items() if t == "HohesCOrange"} == {1}


def test_k_recovery_against_the_generators_truth() -> None:
    generated = generate_demonstrations(
        GeneratorConfig(humans=("ALICE",), contexts=("BREAKFAST",), episodes_per_group=10, seed=3)
    )
    demos, _ = parse_demonstrations(generated.to_csv_text().encode(), "generated", None)
    truth = generated.true_components()
    config = Config(fit=FitConfig(method="thesis"))
    scores = evaluate(demos, ["thesis"], folds=2, config=config, truth=truth).methods[0]

    full = fit_model(demos, config.fit)
    fitted = {(key, t): item.destination.n_components for key, g in full.groups.items() for t, item in g.items.items()}
    right = sum(fitted[pair] == k for pair, k in truth.items())
    assert scores.k_recovery == pytest.approx(right / len(truth))
    # the thesis's silhouette needs k >= 2, so no shared item (one true mode) can be right
    assert {t for _, t, _, true in scores.k_misses if true == 1} == {
        "BaerenMarkeFrischeAlpenmilch38",
        "HohesCOrange",
        "JaNougatBits",
    }
    assert evaluate(demos, ["thesis"], folds=2, config=config).methods[0].k_recovery is None


def test_report_is_json_ready_and_has_one_row_per_method(make_demos, two_seats) -> None:
    demos = make_demos(two_seats)
    report = evaluate(demos, ["thesis", "regularised"], folds=2)
    data = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert [m["method"] for m in data["methods"]] == ["thesis", "regularised"]
    assert data["methods"][0]["k_recovery"] is None
    assert data["folds"] == 2 and data["n_rows"] == 40
    lines = report.table().splitlines()
    assert lines[1].split()[0] == "method"
    assert [line.split()[0] for line in lines[3:5]] == ["thesis", "regularised"]
