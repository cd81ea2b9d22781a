"""Fitting methods (model/methods.py): thesis as the seed procedure, regularised's k, floors and backgrounds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from costmap_learning.config import Config, FitConfig, TableRect
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.generator import GeneratorConfig, generate_demonstrations
from costmap_learning.errors import ConfigError, NotFittedError, QueryError
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.costmap import CostmapEstimator
from costmap_learning.model.density import gaussian_log_densities, logsumexp, position_log_density, yaw_log_density
from costmap_learning.model.fitting import fit_model
from costmap_learning.model.methods import (
    METHODS,
    RegularisedCostmapEstimator,
    fit_destination,
    floor_covariances,
    placement_area,
)
from costmap_learning.model.selection import select_n_components, silhouette_scores
from costmap_learning.objects import ObjectCatalogue

CATALOGUE = ObjectCatalogue()


def _blobs(rng: np.random.Generator, centres: list[tuple[float, float]], n: int, sigma: float) -> np.ndarray:
    return np.concatenate([rng.normal(c, sigma, size=(n, 2)) for c in centres])


def test_methods_and_default() -> None:
    assert METHODS[:2] == ("thesis", "regularised")
    assert FitConfig().method == "place_settings"
    with pytest.raises(ConfigError, match=r"method must be one of \['thesis', 'regularised'.*\], got 'bayes'"):
        FitConfig(method="bayes")
    assert FitConfig(method="thesis").fingerprint() != FitConfig().fingerprint()  # the method is in the cache key


def test_config_file_selects_the_method(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[fit]\nmethod = "thesis"\n', encoding="utf-8")
    from costmap_learning.config import load_config

    assert load_config(path).fit.method == "thesis"
    path.write_text('[fit]\nmethod = "best"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[fit\]: method must be one of"):
        load_config(path)


def test_bic_picks_one_component_for_one_blob(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0)], 30, 0.03)
    params = RegularisedCostmapEstimator().fit(xy, rng.normal(0.0, 0.1, 30)).params()
    assert params.n_components == 1
    # The thesis procedure cannot say k = 1: silhouette starts at 2.
    assert CostmapEstimator().fit(xy, np.zeros(30)).params().n_components >= 2


def test_bic_picks_three_for_three_separated_blobs(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0), (0.6, 0.0), (0.0, 0.6)], 15, 0.03)
    estimator = RegularisedCostmapEstimator().fit(xy, np.zeros(45))
    assert estimator.n_components_ == 3
    assert min(estimator.bic_, key=lambda k: estimator.bic_[k]) == 3
    assert sorted(np.round(estimator.means_, 1).tolist()) == [[0.0, 0.0], [0.0, 0.6], [0.6, 0.0]]


def test_the_floor_holds_for_collapsed_components() -> None:
    # Two rows on one spot and two on another: scikit-learn's 1e-6 reg_covar would give 1 mm components.
    xy = np.array([[0.0, 0.0], [0.0, 0.0005], [0.5, 0.5], [0.5, 0.5005]] * 3)
    estimator = RegularisedCostmapEstimator().fit(xy, np.zeros(12))
    sigma_min = math.sqrt(float(np.linalg.eigvalsh(estimator.covariances_).min()))
    assert sigma_min >= estimator.covariance_floor_ - 1e-12 >= 0.01 - 1e-12
    thesis = CostmapEstimator().fit(xy, np.zeros(12)).params()
    assert math.sqrt(float(np.linalg.eigvalsh(thesis.covariances).min())) < 0.005


def test_floor_covariances_raises_small_eigenvalues_only() -> None:
    rotation = np.array([[math.cos(0.5), -math.sin(0.5)], [math.sin(0.5), math.cos(0.5)]])
    cov = np.stack([rotation @ np.diag([0.04, 1e-6]) @ rotation.T, np.diag([0.09, 0.01])])
    floored = floor_covariances(cov, 0.02)
    np.testing.assert_allclose(floored[0], rotation @ np.diag([0.04, 0.0004]) @ rotation.T, atol=1e-15)
    np.testing.assert_allclose(floored[1], cov[1], atol=1e-15)


def test_background_bounds_the_worst_case_and_is_no_component(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0), (0.5, 0.0)], 12, 0.02)
    table = TableRect("T", -0.5, 1.0, -0.5, 0.5)
    params = fit_destination(xy, np.zeros(24), FitConfig(), object_type="KnifeTable", catalogue=CATALOGUE, table=table)
    assert params.background_area == pytest.approx(1.5)
    assert 0.0 < params.background_weight < 1.0 and params.n_components == 2
    far = position_log_density(params, [[0.9, 0.4]])[0]
    assert far >= math.log(params.background_weight / 1.5) - 1e-12
    thesis = fit_destination(
        xy, np.zeros(24), FitConfig(method="thesis"), object_type="KnifeTable", catalogue=CATALOGUE, table=table
    )
    assert thesis.background_weight == 0.0 and position_log_density(thesis, [[0.9, 0.4]])[0] < far - 50
    # Without a table: the placements' rectangle, padded by 10 cm on every side.
    assert placement_area(xy, None) == pytest.approx(float(np.prod(np.ptp(xy, axis=0) + 0.2)))


def test_yaw_floor_background_and_symmetry(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0)], 20, 0.02)
    yaws = np.full(20, 0.3)  # identical yaws: a needle without a floor
    knife = fit_destination(xy, yaws, FitConfig(), object_type="KnifeTable", catalogue=CATALOGUE, table=None)
    assert knife.orientation_variances.min() >= 0.05**2 and knife.yaw_background_weight > 0.0
    assert not knife.yaw_symmetric
    # A yaw half a turn away scores at least the yaw background's log(c / 2 pi).
    worst = yaw_log_density(knife, np.array([0]), np.array([0.3 + math.pi]))[0]
    assert worst >= math.log(knife.yaw_background_weight / (2 * math.pi)) - 1e-9
    plate = fit_destination(xy, yaws, FitConfig(), object_type="PlateClassic28", catalogue=CATALOGUE, table=None)
    assert plate.yaw_symmetric
    np.testing.assert_array_equal(
        yaw_log_density(plate, np.zeros(3, dtype=int), np.array([0.0, 1.0, 3.0])), -math.log(2 * math.pi)
    )


def test_cross_validation_sees_only_the_rows_given(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0), (0.5, 0.0)], 10, 0.02)
    yaws = rng.normal(0.0, 0.1, 20)
    a = RegularisedCostmapEstimator(random_state=3).fit(xy, yaws)
    b = RegularisedCostmapEstimator(random_state=3).fit(xy.copy(), yaws.copy())
    assert a.params().same_as(b.params())
    assert a.covariance_floor_ in (0.01, 0.02, 0.03, 0.05, 0.08)
    with pytest.raises(NotFittedError, match="not fitted yet"):
        RegularisedCostmapEstimator().params()


def test_thesis_is_the_seed_procedure_with_ten_kmeans_restarts(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0), (0.4, 0.0), (0.0, 0.4), (0.4, 0.4)], 6, 0.05)
    yaws = rng.normal(0.0, 0.2, 24)
    params = fit_destination(xy, yaws, FitConfig(method="thesis"), object_type="Cup", catalogue=CATALOGUE, table=None)
    scores = silhouette_scores(xy, 2, 9, 0, n_init=10)
    assert params.silhouette == scores and params.n_components == select_n_components(scores)
    assert CostmapEstimator().fit(xy, yaws).params().same_as(params)
    assert (params.background_weight, params.yaw_background_weight, params.yaw_symmetric) == (0.0, 0.0, False)


def test_thesis_hohes_c_orange_gets_five_components_on_the_real_data(real_data: Path) -> None:
    demos, _ = load_demonstrations(real_data)
    rows = demos.object_type == "HohesCOrange"
    scores = silhouette_scores(demos.to_xy[rows], 2, 9, 0, n_init=10)
    assert select_n_components(scores) == 5
    model, _ = fit_from_file(real_data, Config(fit=FitConfig(method="thesis")))
    group = next(iter(model.groups.values()))
    assert group.items["HohesCOrange"].destination.n_components == 5
    assert model.fit_config.method == "thesis"


def test_regularised_recovers_k_on_the_bundled_data() -> None:
    generated = generate_demonstrations(GeneratorConfig())
    truth = generated.true_components()
    demos, _ = load_demonstrations(None)
    model = fit_model(demos, FitConfig(n_jobs=1))
    wrong = {
        (key, otype): (item.destination.n_components, truth[(key, otype)])
        for key, group in model.groups.items()
        for otype, item in group.items.items()
        if item.destination.n_components != truth[(key, otype)]
    }
    assert not wrong


# -- selecting the method: config, CLI flag, node parameter ------------------------------------------------


def test_cli_method_flag_selects_the_fit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from costmap_learning.adapters.cli import main
    from costmap_learning.model.persistence import load_model

    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "thesis.json"
    assert main(["-q", "fit", "--method", "thesis", "-o", str(out), "--no-cache"]) == 0
    model = load_model(out)
    assert model.fit_config.method == "thesis"
    assert all(it.destination.background_weight == 0.0 for g in model.groups.values() for it in g.items.values())
    default = tmp_path / "default.json"
    assert main(["-q", "fit", "-o", str(default), "--no-cache"]) == 0
    assert load_model(default).fit_config.method == "place_settings"


def test_cli_rejects_an_unknown_method(capsys: pytest.CaptureFixture[str]) -> None:
    from costmap_learning.adapters.cli import main

    with pytest.raises(SystemExit) as exited:
        main(["query", "location", "BOWL", "--method", "bogus"])
    assert exited.value.code == 2
    assert "invalid choice: 'bogus'" in capsys.readouterr().err


def test_node_method_parameter() -> None:
    from costmap_learning.adapters.ros.arguments import node_argument_parser, split_arguments
    from costmap_learning.adapters.ros.parameters import build_config, params_from_mapping

    params = params_from_mapping({"method": "thesis"})
    assert params.method == "thesis" and build_config(params).fit.method == "thesis"
    assert build_config(params_from_mapping({})).fit.method == "place_settings"
    with pytest.raises(ConfigError, match=r"parameter ~method must be one of \['thesis', 'regularised'"):
        params_from_mapping({"method": "silhouette"})
    flags, _ = split_arguments(node_argument_parser().parse_args(["--method", "thesis"]))
    assert flags["method"] == "thesis"


def test_shrinkage_towards_the_pooled_spread_by_hand() -> None:
    from costmap_learning.model.methods import regularise_covariances, regularise_variances

    cov = np.stack([np.eye(2) * 0.01, np.eye(2) * 0.05])
    # pooled = (1 * 0.01 + 3 * 0.05) / 4 = 0.04; with one pseudo-row: (0.01 + 0.04) / 2, (0.15 + 0.04) / 4;
    # then the predictive widening (n + 1) / max(n - 1, 1): 2 / 1 = 2 for n = 1, 4 / 2 = 2 for n = 3
    shrunk = regularise_covariances(cov, [1.0, 3.0], 0.0, 1.0)
    np.testing.assert_allclose(shrunk, np.stack([np.eye(2) * 0.05, np.eye(2) * 0.095]), atol=1e-15)
    # Many rows: no widening to speak of; a 20 cm floor raises the first (sigma 10 cm) to 0.04 only.
    floored = regularise_covariances(cov, [1e9, 1e9], 0.2, 0.0)
    np.testing.assert_allclose(floored, np.stack([np.eye(2) * 0.04, np.eye(2) * 0.05]), atol=1e-9)
    # pooled yaw variance = (0.01 + 3 * 0.09) / 4 = 0.07; two pseudo-rows: 0.15 / 3 = 0.05, 0.41 / 5 = 0.082;
    # widened by 2 each: 0.1, 0.164; a 0.35 rad floor (0.1225) raises the first only
    np.testing.assert_allclose(regularise_variances([0.01, 0.09], [1.0, 3.0], 0.35, 2.0), [0.1225, 0.164], atol=1e-12)


def test_yaw_outliers_go_to_the_background(rng: np.random.Generator) -> None:
    xy = _blobs(rng, [(0.0, 0.0)], 30, 0.02)
    yaws = np.concatenate([rng.normal(0.0, 0.05, 27), [math.pi, 3.0, -3.0]])  # three spoons laid the other way
    estimator = RegularisedCostmapEstimator(yaw_background_weights=(0.1,), yaw_floors=(0.01,), yaw_shrinkages=(0.0,))
    estimator.fit(xy, yaws)
    plain = circular_mean_variance_of(yaws)
    assert estimator.orientation_variances_[0] < 0.25 * plain  # the three do not widen the wrapped normal


def circular_mean_variance_of(yaws: np.ndarray) -> float:
    from costmap_learning.circular import circular_mean_variance

    return circular_mean_variance(yaws)[1]


# -- the numpy EM, k-means and folds behind the regularised fit (issue 12: fitting fast) --------------------


def test_numpy_mixture_fits_as_well_as_scikit_learn(rng: np.random.Generator) -> None:
    from sklearn.mixture import GaussianMixture

    from costmap_learning.model.methods import _em

    xy = _blobs(rng, [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5)], 12, 0.03)
    for k in (1, 2, 3, 4):
        weights, means, covariances, converged = _em(xy, k, 0, 1e-4)
        assert converged and weights.shape == (k,) and means.shape == (k, 2) and covariances.shape == (k, 2, 2)
        assert weights.sum() == pytest.approx(1.0)
        ours = float(logsumexp(np.log(weights) + gaussian_log_densities(means, covariances, xy), axis=1).sum())
        theirs = GaussianMixture(k, covariance_type="full", reg_covar=1e-4, random_state=0).fit(xy)
        # the same algorithm (k-means start, EM to tol 1e-3): a likelihood as high, up to the tolerance, where
        # the optimum is clear (one Gaussian; the three blobs); k = 2 or 4 split a blob, a local optimum either
        # fit may land in differently (a few percent of the likelihood)
        if k in (1, 3):
            assert ours >= float(theirs.score(xy)) * len(xy) - 0.05
        else:
            assert ours >= 0.95 * float(theirs.score(xy)) * len(xy)
    _, means, _, _ = _em(xy, 3, 0, 1e-4)
    assert sorted(np.round(means, 1).tolist()) == [[0.0, 0.0], [0.0, 0.5], [0.5, 0.0]]
    # one component is the closed form: the rows' mean and (biased) covariance plus reg_covar
    _, mean, cov, _ = _em(xy, 1, 0, 1e-6)
    np.testing.assert_allclose(mean[0], xy.mean(axis=0))
    np.testing.assert_allclose(cov[0], np.cov(xy.T, bias=True) + 1e-6 * np.eye(2), rtol=1e-9)


def test_kmeans_labels_and_distinct_rows(rng: np.random.Generator) -> None:
    from costmap_learning.model.methods import _kmeans_labels, _n_distinct

    xy = _blobs(rng, [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)], 10, 0.02)
    labels = _kmeans_labels(xy, 4, np.random.RandomState(0))
    assert sorted(np.bincount(labels).tolist()) == [10, 10, 10, 10]
    assert all(len(set(labels[i * 10 : (i + 1) * 10].tolist())) == 1 for i in range(4))
    # fewer distinct positions than k: every cluster still holds a row
    few = np.array([[0.0, 0.0]] * 5 + [[1.0, 1.0]] * 5)
    assert _n_distinct(few) == 2 and set(_kmeans_labels(few, 2, np.random.RandomState(1)).tolist()) == {0, 1}
    for _ in range(50):
        grid = rng.integers(0, 3, size=(int(rng.integers(1, 20)), 2)).astype(float)
        assert _n_distinct(grid) == len(np.unique(grid, axis=0))


@pytest.mark.parametrize("n", [6, 7, 8, 29, 100])
def test_inner_folds_are_scikit_learns(n: int) -> None:
    from sklearn.model_selection import KFold

    from costmap_learning.model.methods import _kfold

    for seed in (0, 3):
        ours = _kfold(n, 3, seed)
        theirs = list(KFold(3, shuffle=True, random_state=seed).split(np.zeros(n)))
        assert len(ours) == 3
        for (a_train, a_test), (b_train, b_test) in zip(ours, theirs, strict=True):
            np.testing.assert_array_equal(a_train, b_train)
            np.testing.assert_array_equal(a_test, b_test)


def test_inner_folds_never_see_their_held_out_rows(rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch) -> None:
    # Each inner fold's mixture is fitted from the fold's training rows alone (no warm start from the fit on
    # all rows, which saw the held-out ones): every mixture fit gets either all rows (the k search) or
    # exactly one fold's training rows.
    from costmap_learning.model import methods

    xy = _blobs(rng, [(0.0, 0.0), (0.4, 0.0)], 15, 0.03)
    calls: list[np.ndarray] = []
    real = methods._mixture

    def spy(points: np.ndarray, k: int, random_state: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        calls.append(points.copy())
        return real(points, k, random_state)

    monkeypatch.setattr(methods, "_mixture", spy)
    RegularisedCostmapEstimator().fit(xy, rng.normal(0.0, 0.1, 30))
    trains = [xy[train] for train, _ in methods._kfold(30, methods.INNER_FOLDS, 0)]
    folds = [c for c in calls if c.shape[0] != 30]
    assert len(folds) == methods.INNER_FOLDS
    for c, train in zip(folds, trains, strict=True):
        np.testing.assert_array_equal(c, train)


def test_storage_costmap_is_the_thesis_estimators(rng: np.random.Generator) -> None:
    from costmap_learning.model.methods import fit_storage

    xy = _blobs(rng, [(1.0, 2.0)], 25, 0.05)
    yaw = rng.normal(0.5, 0.2, 25)
    ours = fit_storage(xy, yaw, 1, 0)
    theirs = CostmapEstimator(n_components=1, random_state=0).fit(xy, yaw).params()
    for name in ("means", "covariances", "weights", "orientation_means", "orientation_variances"):
        np.testing.assert_allclose(getattr(ours, name), getattr(theirs, name), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(ours.labels, theirs.labels)
    assert ours.converged and ours.silhouette == {} and ours.background_weight == 0.0
    two = fit_storage(_blobs(rng, [(0.0, 0.0), (1.0, 0.0)], 10, 0.02), np.zeros(20), 2, 0)
    assert sorted(np.round(two.means[:, 0], 1).tolist()) == [0.0, 1.0]
    with pytest.raises(QueryError, match=r"expected positions of shape \(n, 2\)"):
        fit_storage(np.zeros(3), np.zeros(3), 1, 0)
