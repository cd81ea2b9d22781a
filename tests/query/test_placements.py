"""The SPEC 4.2 costmap algorithm and symbolic locations, on the real data, written generically."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_learning.circular import circular_difference, circular_mean_variance
from costmap_learning.config import Config, FitConfig
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.errors import (
    CostmapLearningError,
    NoFreePlacementError,
    QueryError,
    UnknownNameError,
    UnknownObjectTypeError,
)
from costmap_learning.model.cache import fit_from_file
from costmap_learning.model.records import PlacementModel
from costmap_learning.query import Placements, Step, Vocabulary
from costmap_learning.query.placements import log_density_terms, most_probable_component

ISLAND = (-1.32, -0.515, 0.565, 3.02)


def _group(model: PlacementModel):  # type: ignore[no-untyped-def]
    return next(iter(model.groups.values()))


@pytest.fixture(scope="module")
def regularised_model(real_data: Path) -> PlacementModel:
    """The real data fitted by per-type mixtures (``regularised``), whose setting types answer by relations.

    The default method (``place_settings``) answers a setting type from its seats, not by SPEC 4.2's relations
    and fallback, so the tests of those steps pin this method.
    """
    model, _ = fit_from_file(real_data, Config(fit=FitConfig(method="regularised")))
    return model


@pytest.fixture(scope="module")
def regularised_placements(regularised_model: PlacementModel) -> Placements:
    return Placements(regularised_model)


def test_nothing_placed_returns_every_component(real_placements: Placements, real_model: PlacementModel) -> None:
    for otype, item in _group(real_model).items.items():
        answer = real_placements.costmap(otype)
        assert answer.step is Step.ALL
        assert answer.indices == tuple(range(item.destination.n_components))
        assert math.isclose(sum(c.weight for c in answer.components), 1.0)


def test_cut_drops_exactly_the_occupied_component(real_placements: Placements, real_model: PlacementModel) -> None:
    spoon = _group(real_model).items["SpoonSoup"].destination
    for j in range(spoon.n_components):
        x, y = spoon.means[j]
        answer = real_placements.costmap("SpoonSoup", placed=[("SpoonSoup", x, y)])
        assert answer.step is Step.CUT
        assert answer.indices == tuple(i for i in range(spoon.n_components) if i != j)
        assert math.isclose(sum(c.weight for c in answer.components), 1.0)


def test_bowl_gives_its_related_spoon(real_placements: Placements, real_model: PlacementModel) -> None:
    group = _group(real_model)
    bowl = group.items["BowlLarge"].destination
    spoon = group.items["SpoonSoup"].destination
    for i in range(bowl.n_components):
        x, y = bowl.means[i]
        answer = real_placements.costmap("SPOON", placed=[("BOWL", x, y)])
        related = group.relations[("BowlLarge", "SpoonSoup")][i]
        assert answer.step is Step.RELATIONAL
        assert answer.indices == (related,)
        assert answer.relations[0].base_type == "BowlLarge" and answer.relations[0].base_component == i
        assert np.linalg.norm(spoon.means[related] - bowl.means[i]) < 0.3


def test_second_bowl_without_spoon(real_placements: Placements, real_model: PlacementModel) -> None:
    group = _group(real_model)
    bowl = group.items["BowlLarge"].destination
    spoon = group.items["SpoonSoup"].destination
    links = group.relations[("BowlLarge", "SpoonSoup")]
    pairs = [
        (a, b) for a in range(bowl.n_components) for b in range(bowl.n_components) if a != b and links[a] != links[b]
    ]
    assert pairs
    for first, second in pairs:
        placed = [
            ("BowlLarge", *bowl.means[first]),
            ("SpoonSoup", *spoon.means[links[first]]),
            ("BowlLarge", *bowl.means[second]),
        ]
        answer = real_placements.costmap("SPOON", placed=placed)
        assert answer.step is Step.RELATIONAL
        assert answer.indices == (links[second],)


def test_two_bowls_without_spoons_give_two_components(real_placements: Placements, real_model: PlacementModel) -> None:
    group = _group(real_model)
    bowl = group.items["BowlLarge"].destination
    links = group.relations[("BowlLarge", "SpoonSoup")]
    a, b = next(
        (a, b) for a in range(bowl.n_components) for b in range(a + 1, bowl.n_components) if links[a] != links[b]
    )
    answer = real_placements.costmap("SPOON", placed=[("BOWL", *bowl.means[a]), ("BOWL", *bowl.means[b])])
    assert answer.indices == tuple(sorted({links[a], links[b]}))
    assert len(set(answer.indices)) == len(answer.indices)


def test_no_component_twice(real_placements: Placements, real_model: PlacementModel) -> None:
    group = _group(real_model)
    bowl = group.items["BowlLarge"].destination
    placed = [("BOWL", *m) for m in bowl.means]
    for otype in group.items:
        if otype == "BowlLarge":
            continue
        answer = real_placements.costmap(otype, placed=placed)
        assert len(set(answer.indices)) == len(answer.indices)


def test_every_spoon_occupied_is_no_free_placement(real_placements: Placements, real_model: PlacementModel) -> None:
    spoon = _group(real_model).items["SpoonSoup"].destination
    placed = [("SPOON", *m) for m in spoon.means]
    with pytest.raises(NoFreePlacementError, match="no free placement left for SpoonSoup"):
        real_placements.costmap("SPOON", placed=placed)
    bowl = _group(real_model).items["BowlLarge"].destination
    with pytest.raises(NoFreePlacementError, match="no free placement"):
        real_placements.costmap("SPOON", placed=[*placed, ("BOWL", *bowl.means[0])])


def test_fallback_when_related_components_are_taken(
    regularised_placements: Placements, regularised_model: PlacementModel
) -> None:
    group = _group(regularised_model)
    bowl = group.items["BowlLarge"].destination
    spoon = group.items["SpoonSoup"].destination
    related = group.relations[("BowlLarge", "SpoonSoup")][0]
    answer = regularised_placements.costmap(
        "SPOON", placed=[("BOWL", *bowl.means[0]), ("SPOON", *spoon.means[related])]
    )
    assert answer.step is Step.FALLBACK
    assert answer.indices == tuple(j for j in range(spoon.n_components) if j != related)
    # The answer still says which relation was followed before falling back.
    assert [(r.base_type, r.base_component, r.target_component) for r in answer.relations] == [
        ("BowlLarge", 0, related)
    ]


def test_milk_has_relations_both_ways(regularised_placements: Placements, regularised_model: PlacementModel) -> None:
    milk = _group(regularised_model).items["BaerenMarkeFrischeAlpenmilch38"].destination
    answer = regularised_placements.costmap("MILK", placed=[("CUP", -0.9, 1.0)])
    assert answer.step is Step.RELATIONAL
    assert answer.components
    answer = regularised_placements.costmap("CUP", placed=[("MILK", *milk.means[0])])
    assert answer.step is Step.RELATIONAL


def test_requested_type_need_not_be_placed(real_placements: Placements) -> None:
    answer = real_placements.costmap("KNIFE", placed=[("PLATE", -0.7, 1.1), ("CUP", -0.9, 1.0)])
    assert answer.step is Step.RELATIONAL


def test_unknown_placed_type_is_ignored_and_listed(real_placements: Placements) -> None:
    answer = real_placements.costmap("SPOON", placed=[("Teapot", -0.7, 1.1)])
    assert answer.step is Step.ALL
    assert [i.object_type for i in answer.ignored] == ["Teapot"]
    assert "not known" in answer.ignored[0].reason


def test_storage_location(real_data: Path, real_placements: Placements) -> None:
    demos, _ = load_demonstrations(real_data)
    for otype in set(demos.object_type):
        location = real_placements.symbolic_location(otype, storage=True)
        answer = real_placements.costmap(otype, location=location, placed=[("BOWL", -0.7, 1.1)])
        assert answer.step is Step.STORAGE
        assert len(answer.components) == 1
        stored = demos.from_xy[demos.object_type == otype]
        x, y = answer.components[0].mean
        assert stored[:, 0].min() <= x <= stored[:, 0].max()
        assert stored[:, 1].min() <= y <= stored[:, 1].max()
        prefix = location.split("_")[0]
        assert real_placements.costmap(otype, location=prefix).step is Step.STORAGE
    assert real_placements.symbolic_location("SPOON") == "IslandArea"
    link = real_placements.costmap("SPOON", location="sink_area_left_upper_drawer_main")
    assert link.step is Step.STORAGE


@pytest.mark.parametrize("method", ["default", "regularised"])
def test_samples_lie_on_the_table_with_component_yaws(
    method: str, real_placements: Placements, regularised_placements: Placements
) -> None:
    placements = real_placements if method == "default" else regularised_placements
    for otype in ("SPOON", "BOWL", "CUP", "KNIFE"):
        answer = placements.costmap(otype)
        poses, which = answer.sample_with_components(2000, seed=7)
        x, y = poses[:, 0], poses[:, 1]
        on = (x >= ISLAND[0]) & (x <= ISLAND[1]) & (y >= ISLAND[2]) & (y <= ISLAND[3])
        assert on.mean() >= 0.95
        for c in answer.components:
            mine = poses[which == c.index, 2]
            if len(mine) < 30:
                continue
            mean, _ = circular_mean_variance(mine)
            # The sample circular mean of n wrapped-normal draws has standard error
            # sqrt((1 - rho2) / (2 n rho1^2)), rho_k = exp(-k^2 var / 2): tiny for a sharp yaw, large for a
            # near-uniform one (a cup's, var ~3.4 rad^2 under place_settings), so allow 0.1 rad plus 4 of them.
            rho1, rho2 = math.exp(-c.orientation.variance / 2.0), math.exp(-2.0 * c.orientation.variance)
            standard_error = math.sqrt((1.0 - rho2) / (2.0 * len(mine) * rho1**2))
            assert abs(float(circular_difference(mean, c.orientation.mean))) < 0.1 + 4.0 * standard_error
        assert np.all((poses[:, 2] > -math.pi) & (poses[:, 2] <= math.pi))
    assert np.array_equal(answer.sample(50, seed=3), answer.sample(50, seed=3))


def test_same_query_same_answer_in_both_vocabularies(real_placements: Placements) -> None:
    placed_planner = [("BOWL", -0.75, 1.06), ("CUP", -0.9, 1.0), ("SPOON", -0.68, 1.94)]
    placed_vr = [("BowlLarge", -0.75, 1.06), ("Cup", -0.9, 1.0), ("SpoonSoup", -0.68, 1.94)]
    a = real_placements.costmap("SPOON", placed=placed_planner)
    b = real_placements.costmap("SPOON", placed=placed_planner)
    c = real_placements.costmap("SpoonSoup", placed=placed_vr)
    assert a == b == c
    assert a.to_dict() == c.to_dict()
    assert real_placements.symbolic_location("BOWL", storage=True) == real_placements.symbolic_location(
        "bowllarge", storage=True
    )


def test_equal_weights(real_placements: Placements) -> None:
    answer = real_placements.costmap("SPOON", equal_weights=True)
    assert len({c.weight for c in answer.components}) == 1


def test_boxes_cover_three_sigma(real_placements: Placements) -> None:
    for c in real_placements.costmap("SPOON").components:
        assert math.isclose(c.box.width, 6 * math.sqrt(c.covariance[0][0]))
        assert math.isclose(c.box.x + c.box.width / 2, c.mean[0])
        assert math.isclose(c.box.y + c.box.height / 2, c.mean[1])


def test_replaced_vocabulary(real_placements: Placements, tmp_path: Path) -> None:
    path = tmp_path / "vocab.toml"
    path.write_text('[types]\nLOEFFEL = ["SpoonSoup"]\n')
    custom = Placements(real_placements.model, Vocabulary.from_file(path))
    assert custom.costmap("LOEFFEL") == real_placements.costmap("SpoonSoup")
    with pytest.raises(UnknownObjectTypeError, match="LOEFFEL"):
        custom.costmap("SPOON")


def test_errors(real_placements: Placements) -> None:
    with pytest.raises(UnknownObjectTypeError, match=r"unknown object type 'TEAPOT'.*BOWL.*SpoonSoup"):
        real_placements.costmap("TEAPOT")
    with pytest.raises(QueryError, match="finite"):
        real_placements.costmap("SPOON", placed=[("BOWL", math.nan, 1.0)])
    with pytest.raises(QueryError, match="finite"):
        real_placements.costmap("SPOON", placed=[("BOWL", 0.0, math.inf)])
    with pytest.raises(QueryError, match=r"placed\[0\] must be a \(type, x, y\) triple"):
        real_placements.costmap("SPOON", placed=[("BOWL", 1.0)])
    with pytest.raises(QueryError, match="must be a number"):
        real_placements.costmap("SPOON", placed=[("BOWL", "a", 1.0)])
    with pytest.raises(QueryError, match="list of"):
        real_placements.costmap("SPOON", placed="BOWL")


def test_resolve_item_agrees_with_the_queries(bundled_placements: Placements) -> None:
    key = bundled_placements.resolve_group(human="ALICE", context="BREAKFAST")
    group = bundled_placements.model.groups[key]
    for name in ("SPOON", "spoon", " SpoonSoup "):
        assert bundled_placements.resolve_item(key, name) is group.items["SpoonSoup"]
    assert bundled_placements.costmap("SPOON", human="ALICE", context="BREAKFAST").object_type == "SpoonSoup"
    with pytest.raises(UnknownObjectTypeError, match=r"unknown object type 'TEAPOT' in .*known are"):
        bundled_placements.resolve_item(key, " TEAPOT ")
    with pytest.raises(QueryError, match="object_type must be a string"):
        bundled_placements.resolve_item(key, 3)  # type: ignore[arg-type]


def test_one_member_defaults_take_only_empty_names(real_placements: Placements) -> None:
    assert real_placements.costmap("SPOON", kitchen="", human="", context="", table="") == real_placements.costmap(
        "SPOON"
    )
    assert real_placements.costmap("SPOON", human=" thomas ").group[1] == "THOMAS"
    # A non-empty name that matches no member is an error even where the level has one member: a planner
    # with a typo must not silently get another person's costmap.
    for level, name in (("kitchen", "NOWHERE"), ("human", "BOB"), ("table", "x"), ("context", "ANY")):
        with pytest.raises(UnknownNameError, match=rf"unknown {level} '{name}': the model's {level}s are \['"):
            real_placements.costmap("SPOON", **{level: name})
        with pytest.raises(UnknownNameError, match=rf"unknown {level} '{name}'"):
            real_placements.symbolic_location("SPOON", storage=True, **{level: name})


def test_unknown_name_suggests_the_nearest(real_placements: Placements, bundled_placements: Placements) -> None:
    with pytest.raises(UnknownNameError, match=r"did you mean 'THOMAS'\?"):
        real_placements.costmap("SPOON", human="THOMSA")
    with pytest.raises(UnknownNameError, match=r"did you mean 'BREAKFAST'\?"):
        bundled_placements.costmap("SPOON", human="ALICE", context="BRAEKFAST")
    with pytest.raises(UnknownNameError) as info:
        real_placements.costmap("SPOON", human="ZZZZZZ")
    assert "did you mean" not in str(info.value)
    with pytest.raises(UnknownObjectTypeError, match=r"did you mean 'SPOON'\?"):
        real_placements.costmap("SPOOON")


def test_lenient_names_take_the_only_member_and_warn_once(
    real_model: PlacementModel, bundled_model: PlacementModel, caplog: pytest.LogCaptureFixture
) -> None:
    lenient = Placements(real_model, lenient_names=True)
    strict = Placements(real_model)
    with caplog.at_level("WARNING", logger="costmap_learning.query"):
        for _ in range(3):
            assert lenient.costmap("SPOON", human="BOB") == strict.costmap("SPOON")
            assert lenient.costmap("SPOON", human="ALICE", context="DINNER") == strict.costmap("SPOON")
    warnings = [r.getMessage() for r in caplog.records if r.name.startswith("costmap_learning.query")]
    assert sorted(warnings) == sorted(
        [
            "unknown human 'BOB' taken as the only human 'THOMAS' (lenient names)",
            "unknown human 'ALICE' taken as the only human 'THOMAS' (lenient names)",
            "unknown context 'DINNER' taken as the only context 'TABLE-SETTING' (lenient names)",
        ]
    )
    # Where a level has several members, lenience cannot choose: still an error.
    with pytest.raises(UnknownNameError, match=r"unknown human 'CAROL'"):
        Placements(bundled_model, lenient_names=True).costmap("SPOON", human="CAROL", context="BREAKFAST")


def test_long_names_are_echoed_clipped_and_not_memoised(real_model: PlacementModel) -> None:
    placements = Placements(real_model, lenient_names=True)
    for i in range(200):
        placements.costmap("SPOON", context=f"{i}" + "c" * 100_000, placed=[(f"{i}" + "t" * 100_000, -0.7, 1.1)])
    assert len(placements._resolved) <= 2
    assert len(placements._falls_memo) == 0
    with pytest.raises(UnknownObjectTypeError) as info:
        placements.costmap("S" * 100_000)
    assert len(str(info.value)) < 1000
    assert "(100000 characters)" in str(info.value)
    with pytest.raises(UnknownNameError) as name_info:
        Placements(real_model).costmap("SPOON", human="H" * 100_000)
    assert len(str(name_info.value)) < 300


def test_placed_coordinates_beyond_the_bound_are_refused(
    real_placements: Placements, real_model: PlacementModel
) -> None:
    at_bound = real_placements.costmap("SPOON", placed=[("BOWL", 1e4, -1e4)])
    assert at_bound.step is Step.RELATIONAL
    for x, y in ((1e4 * (1 + 1e-12), 0.0), (0.0, -1e300), (1e300, 1e300)):
        with pytest.raises(QueryError, match=r"placed\[0\] \('BOWL'\) [xy] = .* not a physical position"):
            real_placements.costmap("SPOON", placed=[("BOWL", x, y)])
    tight = Placements(real_model, max_abs_coordinate=2.0)
    with pytest.raises(QueryError, match=r"at most 2 in absolute value"):
        tight.costmap("SPOON", placed=[("BOWL", -0.7, 2.5)])
    with pytest.raises(QueryError, match="max_abs_coordinate"):
        Placements(real_model, max_abs_coordinate=math.nan)


@pytest.mark.parametrize("scale", [1e150, 1e200, 1e300, 1.7e308])
def test_most_probable_component_far_away_keeps_exact_order(scale: float) -> None:
    """Far points: the squared distances overflow in floats, but the exact winner must still win."""
    from fractions import Fraction

    rng = np.random.default_rng(7)
    for _ in range(20):
        terms = []
        for _ in range(4):
            a, c = rng.uniform(1.0, 400.0, size=2)
            b = rng.uniform(-0.9, 0.9) * math.sqrt(a * c)
            terms.append((float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)), float(a), float(b), float(c), 0.0))
        x, y = (float(v) * scale for v in rng.uniform(-1, 1, size=2))

        def exact(t: tuple[float, ...], x: float = x, y: float = y) -> Fraction:
            mx, my, a, b, c, const = (Fraction(v) for v in t)
            dx, dy = Fraction(x) - mx, Fraction(y) - my
            return const - (a * dx * dx + 2 * b * dx * dy + c * dy * dy) / 2

        scores = [exact(t) for t in terms]
        assert most_probable_component(terms, x, y) == scores.index(max(scores))


def test_unknown_name_where_several_exist(bundled_placements: Placements) -> None:
    with pytest.raises(UnknownNameError, match=r"unknown human 'CAROL'.*\['ALICE', 'BOB'\]"):
        bundled_placements.costmap("SPOON", human="CAROL", context="BREAKFAST")
    with pytest.raises(UnknownNameError, match=r"no context given.*BREAKFAST"):
        bundled_placements.symbolic_location("SPOON", human="ALICE")
    answer = bundled_placements.costmap("SPOON", human="alice", context="breakfast")
    assert answer.group[1:] == ("ALICE", "rectangular_table", "BREAKFAST")


def test_most_probable_component_matches_sklearn_posterior(
    real_model: PlacementModel, rng: np.random.Generator
) -> None:
    from sklearn.mixture import GaussianMixture

    params = _group(real_model).items["SpoonSoup"].destination
    gm = GaussianMixture(params.n_components, covariance_type="full")
    gm.weights_, gm.means_, gm.covariances_ = params.weights, params.means, params.covariances
    gm.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(params.covariances))
    points = rng.uniform([-1.3, 0.6], [-0.5, 3.0], size=(300, 2))
    terms = log_density_terms(params)
    ours = [most_probable_component(terms, x, y) for x, y in points]
    assert ours == gm.predict(points).tolist()


_names = st.one_of(st.text(max_size=12), st.sampled_from(["SPOON", "BOWL", "Cup", "MILK", "", "SpoonSoup"]))
_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.sampled_from([-0.7, 1.1, -1.2, 0.9]),
)
_placed_item = st.one_of(
    st.tuples(_names, _numbers, _numbers),
    st.tuples(_names, _numbers),
    st.lists(st.one_of(_names, _numbers, st.none()), max_size=4),
    st.none(),
    _names,
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    otype=_names,
    placed=st.one_of(st.lists(_placed_item, max_size=6), st.none(), _names),
    location=st.one_of(st.none(), _names),
    human=_names,
    context=_names,
    equal=st.booleans(),
)
def test_arbitrary_queries_give_only_package_errors(
    real_placements: Placements,
    otype: str,
    placed: object,
    location: object,
    human: str,
    context: str,
    equal: bool,
) -> None:
    try:
        answer = real_placements.costmap(
            otype,
            placed=placed,
            location=location,
            human=human,
            context=context,  # type: ignore[arg-type]
            equal_weights=equal,
        )
    except CostmapLearningError:
        return
    assert answer.components
    assert math.isclose(sum(c.weight for c in answer.components), 1.0)
    assert len(set(answer.indices)) == len(answer.indices)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    otype=st.one_of(_names, st.integers(), st.none()),
    storage=st.booleans(),
    kitchen=st.one_of(_names, st.none()),
)
def test_arbitrary_location_queries(real_placements: Placements, otype: object, storage: bool, kitchen: object) -> None:
    try:
        result = real_placements.symbolic_location(otype, storage=storage, kitchen=kitchen)  # type: ignore[arg-type]
    except CostmapLearningError:
        return
    assert isinstance(result, str) and result


def test_placed_arrays_of_different_lengths_are_an_error(real_placements: Placements) -> None:
    from costmap_learning.query.placements import placed_from_arrays

    with pytest.raises(QueryError, match="got 2, 1 and 1 entries"):
        placed_from_arrays(["BOWL", "CUP"], [-0.7], [1.1])
    placed = placed_from_arrays(["BOWL"], [-0.7], [1.1])
    assert real_placements.costmap("SPOON", placed=placed) == real_placements.costmap(
        "SPOON", placed=[("BOWL", -0.7, 1.1)]
    )


def test_vocabulary_file_matching_ignores_case(real_placements: Placements, tmp_path: Path) -> None:
    from costmap_learning.query.table_setting import set_table

    path = tmp_path / "vocab.toml"
    path.write_text('[types]\nSPOON = ["spoonsoup"]\nBOWL = ["bowllarge"]\nPLATE = ["plateclassic28"]\n')
    custom = Placements(real_placements.model, Vocabulary.from_file(path))
    assert custom.costmap("SPOON") == real_placements.costmap("SpoonSoup")
    types = [s.object_type for s in set_table(custom).steps]
    assert types[0] == "PlateClassic28"
    assert types.index("BowlLarge") < types.index("SpoonSoup")
    assert types.count("BowlLarge") > 1


def test_deeply_nested_vocabulary_is_a_config_error(tmp_path: Path) -> None:
    from costmap_learning.errors import ConfigError

    path = tmp_path / "deep.toml"
    path.write_text("types = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        Vocabulary.from_file(path)


def test_answers_given_placed_objects_are_memoised_and_bounded(real_model: PlacementModel) -> None:
    from costmap_learning.query import placements as module

    memo = Placements(real_model)
    placed = [("BOWL", -0.75, 1.06), ("SPOON", -0.68, 1.21), ("CUP", -0.9, 1.0), ("MILK", -0.88, 1.5)]
    first = memo.costmap("SPOON", placed=placed)
    assert memo.costmap("SPOON", placed=placed) is first
    assert first == Placements(real_model).costmap("SPOON", placed=list(reversed(placed[::-1])))
    # Equal weights and another requested type are other questions.
    assert memo.costmap("SPOON", placed=placed, equal_weights=True) is not first
    assert memo.costmap("CUP", placed=placed).object_type == "Cup"
    for i in range(module._MEMO_ENTRIES + 10):
        memo.costmap("SPOON", placed=[("BOWL", -0.75 + i * 1e-6, 1.06)])
    assert len(memo._answer_memo) <= module._MEMO_ENTRIES
