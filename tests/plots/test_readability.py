"""The figures read as a robotics researcher needs (issue 9, section 5): nothing covers a label, arrows stay in
view, (nearly) empty cells are transparent, low-weight components show, the whole table is drawn with placed
objects at their footprint, titles say each thing once, orientation panels show a ±180° mode as one peak in
one unit, the table is small multiples with weights, the storage location is named, demo numbers never
overlap."""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Rectangle
from matplotlib.quiver import Quiver
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from costmap_learning.config import TableRect
from costmap_learning.errors import QueryError
from costmap_learning.model.records import PlacementModel
from costmap_learning.plots import plot_costmap, plot_demo, plot_orientations, plot_overlay, plot_table
from costmap_learning.plots.costmaps import MASK_BELOW, component_scaled
from costmap_learning.plots.footprints import DEFAULT_FOOTPRINT, footprint_of
from costmap_learning.plots.labels import place_labels, text_box
from costmap_learning.query import Placements
from costmap_learning.query.answer import Step

GROUP = {"human": "ALICE", "context": "BREAKFAST"}
"""A group of the bundled data; its spoons: component 0 at -1.23, 2.19 (yaw ±180°), 1 at -0.7, 0.69, 2 at
-0.64, 2.45; its bowls 0, 1, 2 relate to spoons 0, 1, 2."""

BOWL_2 = ("BOWL", -0.65, 2.22)
SPOON_0 = ("SPOON", -1.23, 2.19)


def drawn(fig: Figure) -> Any:
    """Draw on an Agg canvas, as savefig does, and return its renderer."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def axes_of(fig: Figure, gid: str) -> Axes:
    (ax,) = [a for a in fig.axes if a.get_gid() == gid]
    return ax


def labels(ax: Axes, prefix: str) -> list[Text]:
    return [t for t in ax.texts if (t.get_gid() or "").startswith(prefix)]


def disjoint(boxes: list[Bbox]) -> bool:
    return not any(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))


def inside(box: Bbox, frame: Bbox) -> bool:
    return frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1


COSTMAP_CASES = {
    "all": {"placed": []},
    "relational": {"placed": [BOWL_2]},
    "cut": {"placed": [SPOON_0]},
    "fallback": {"placed": [("BOWL", -1.19, 2.43), SPOON_0]},
    "storage": {"storage": True},
}


# -- costmap: colour bar, labels, arrows -------------------------------------------------------------------


@pytest.mark.parametrize("case", sorted(COSTMAP_CASES))
def test_colour_bar_covers_no_label_and_labels_stay_in_their_axes(bundled_placements: Placements, case: str) -> None:
    fig = plot_costmap(bundled_placements, "SPOON", samples=30, **COSTMAP_CASES[case], **GROUP)
    renderer = drawn(fig)
    ax = axes_of(fig, "costmap")
    bar = axes_of(fig, "colorbar").get_tightbbox(renderer)
    frame = ax.get_window_extent(renderer)
    texts = labels(ax, "label:")
    assert labels(ax, "label:component:")
    boxes = [text_box(t, renderer) for t in texts]
    assert texts
    for t, box in zip(texts, boxes, strict=True):
        assert not box.overlaps(bar), f"the colour bar covers {t.get_text()!r}"
        assert inside(box, frame), f"{t.get_text()!r} leaves its axes"
    assert disjoint(boxes)


def test_component_labels_of_the_real_data_stay_clear(real_placements: Placements) -> None:
    fig = plot_costmap(real_placements, "BOWL", samples=20)
    renderer = drawn(fig)
    ax = axes_of(fig, "costmap")
    boxes = [text_box(t, renderer) for t in labels(ax, "label:component:")]
    assert len(boxes) == len(real_placements.costmap("BOWL").components) > 1
    bar = axes_of(fig, "colorbar").get_tightbbox(renderer)
    assert disjoint([*boxes, bar])
    assert all(inside(b, ax.get_window_extent(renderer)) for b in boxes)


def arrow_tips(q: Quiver) -> np.ndarray:
    return np.asarray(q.get_offsets()) + np.column_stack([q.U, q.V])  # data-scale arrows (scale_units="xy")


@pytest.mark.parametrize("n", [5, 60])
def test_arrows_stay_inside_the_axes(bundled_placements: Placements, n: int) -> None:
    for fig in (
        plot_costmap(bundled_placements, "SPOON", samples=n, seed=1, **GROUP),
        plot_costmap(bundled_placements, "CUP", placed=[BOWL_2], samples=n, seed=2, **GROUP),
        plot_costmap(bundled_placements, "SPOON", storage=True, samples=n, **GROUP),
    ):
        ax = axes_of(fig, "costmap")
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        quivers = [c for c in ax.collections if isinstance(c, Quiver)]
        assert {q.get_gid() for q in quivers} == {"samples", "orientation"}
        for q in quivers:
            for points in (np.asarray(q.get_offsets()), arrow_tips(q)):
                assert (points[:, 0] > x0).all() and (points[:, 0] < x1).all(), q.get_gid()
                assert (points[:, 1] > y0).all() and (points[:, 1] < y1).all(), q.get_gid()


# -- costmap: heat map -------------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", ["component", "log", "global"])
def test_near_zero_cells_are_transparent_and_the_peak_is_not(bundled_placements: Placements, scale: str) -> None:
    answer = bundled_placements.costmap("SPOON", **GROUP)
    raster = answer.raster(0.01)
    fig = plot_costmap(bundled_placements, "SPOON", scale=scale, **GROUP)
    for gid in ("costmap", "overview"):
        (image,) = axes_of(fig, gid).images
        assert image.get_alpha() is None  # opacity comes from the colour map, per cell
        rgba = image.to_rgba(image.get_array())
        shown = component_scaled(answer, raster) if scale == "component" else raster.values
        assert (rgba[..., 3][shown < MASK_BELOW] == 0.0).all()
        assert (rgba[..., 3][raster.values == 0.0] == 0.0).all()
        assert rgba[..., 3].max() > 0.8
        # near zero fades out: a cell at a hundredth of the peak is at most faintly tinted
        faint = (shown > MASK_BELOW) & (shown < 0.01)
        if scale != "log":
            assert faint.any() and (rgba[..., 3][faint] < 0.05).all()


@pytest.fixture(scope="module")
def regularised_placements(real_data: Path) -> Placements:
    """The real data by per-type mixtures: its bowl has a light component (place_settings' lightest is a seat's)."""
    from costmap_learning.config import Config, FitConfig
    from costmap_learning.model.cache import fit_from_file

    model, _ = fit_from_file(real_data, Config(fit=FitConfig(method="regularised")))
    return Placements(model)


def test_a_low_weight_component_shows_at_component_and_log_scale(regularised_placements: Placements) -> None:
    answer = regularised_placements.costmap("BOWL")
    light = min(answer.components, key=lambda c: c.weight)
    assert light.weight < 0.1
    raster = answer.raster(0.01)
    row, col = raster.cell_of(*light.mean)
    at_mean = {}
    for scale in ("component", "log", "global"):
        (image,) = axes_of(plot_costmap(regularised_placements, "BOWL", scale=scale), "costmap").images
        at_mean[scale] = float(image.norm(image.get_array()[row, col]))
    assert at_mean["component"] > 0.95
    assert at_mean["log"] > 0.5
    assert at_mean["global"] == pytest.approx(raster.values[row, col])  # the planner's values, unchanged


def test_component_scale_peaks_at_one_at_every_component(bundled_placements: Placements) -> None:
    answer = bundled_placements.costmap("JaNougatBits", **GROUP)  # weights 0.68 and 0.32
    raster = answer.raster(0.002)
    values = component_scaled(answer, raster)
    assert values.shape == raster.values.shape and values.max() <= 1.0
    for c in answer.components:
        assert values[raster.cell_of(*c.mean)] > 0.95
    np.testing.assert_array_equal(values[raster.values == 0.0], 0.0)


def test_a_bad_scale_is_a_clear_error(bundled_placements: Placements) -> None:
    with pytest.raises(QueryError, match="scale must be one of component, log, global, got 'linear'"):
        plot_costmap(bundled_placements, "SPOON", scale="linear", **GROUP)
    with pytest.raises(QueryError, match="scale must be one of"):
        plot_overlay(bundled_placements, "BOWL", "SPOON", scale=1, **GROUP)


# -- costmap: the whole table and the placed objects ------------------------------------------------------


def test_the_whole_table_is_shown_with_the_heat_map_on_it(bundled_placements: Placements) -> None:
    rect = TableRect("Counter", -1.5, -0.4, 0.3, 3.3)
    fig = plot_costmap(bundled_placements, "SPOON", placed=[BOWL_2], table_rect=rect, **GROUP)
    overview = axes_of(fig, "overview")
    (table,) = [p for p in overview.patches if p.get_gid() == "table"]
    assert table.get_bbox().bounds == pytest.approx((-1.5, 0.3, 1.1, 3.0))
    (x0, x1), (y0, y1) = overview.get_xlim(), overview.get_ylim()
    assert x0 <= rect.x_min and rect.x_max <= x1 and y0 <= rect.y_min and rect.y_max <= y1
    (image,) = overview.images
    (zoomed,) = axes_of(fig, "costmap").images
    assert image.get_extent() == zoomed.get_extent()
    assert image.get_zorder() > table.get_zorder()


def footprints(ax: Axes) -> dict[str, Any]:
    return {p.get_gid().split(":", 2)[2]: p for p in ax.patches if (p.get_gid() or "").startswith("footprint:")}


def test_placed_objects_are_drawn_at_their_footprint(bundled_placements: Placements) -> None:
    placed = [("BOWL", -0.65, 2.22), ("KNIFE", -0.55, 2.4), ("TEAPOT", -0.8, 2.5)]
    fig = plot_costmap(bundled_placements, "SPOON", placed=placed, **GROUP)
    group = bundled_placements.model.groups[bundled_placements.resolve_group(**GROUP)]
    for gid in ("costmap", "overview"):
        drawn_ = footprints(axes_of(fig, gid))
        assert set(drawn_) == {"BOWL", "KNIFE", "TEAPOT"}
        bowl = drawn_["BOWL"]
        assert isinstance(bowl, Ellipse)
        assert bowl.center == pytest.approx((-0.65, 2.22))
        assert bowl.width == pytest.approx(footprint_of("BowlLarge").length) == pytest.approx(0.16)
        knife = drawn_["KNIFE"]
        assert isinstance(knife, Rectangle)
        assert (knife.get_width(), knife.get_height()) == pytest.approx((0.22, 0.025))
        # turned to the mean yaw of the knife component nearest to it
        d = group.items["KnifeTable"].destination
        nearest = int(np.argmin(np.hypot(d.means[:, 0] + 0.55, d.means[:, 1] - 2.4)))
        assert knife.get_angle() == pytest.approx(math.degrees(d.orientation_means[nearest]))
        corners = knife.get_patch_transform().transform([(0.5, 0.5)])[0]
        assert corners == pytest.approx((-0.55, 2.4))
        teapot = drawn_["TEAPOT"]
        assert (teapot.get_width(), teapot.get_height()) == pytest.approx(
            (DEFAULT_FOOTPRINT.length, DEFAULT_FOOTPRINT.width)
        )
        assert teapot.get_linestyle() == "--"  # ignored by the query
    ax = axes_of(fig, "costmap")
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 < -0.65 - 0.08 and -0.65 + 0.08 < x1 and y0 < 2.22 - 0.08 and 2.22 + 0.08 < y1  # all of the bowl
    assert "TEAPOT (ignored)" in {t.get_text() for t in ax.texts}


@pytest.mark.parametrize(
    ("names", "kind", "shape"),
    [
        (("PLATE", "PlateClassic28"), "plate", "disc"),
        (("BOWL", "BowlLarge"), "bowl", "disc"),
        (("CUP", "Cup"), "cup", "disc"),
        (("GlassRound",), "glass", "disc"),
        (("SPOON", "SpoonSoup"), "spoon", "box"),
        (("SPOON", "SpoonDessert"), "dessert spoon", "box"),
        (("KNIFE", "KnifeTable"), "knife", "box"),
        (("fork",), "fork", "box"),
        (("BREAKFAST-CEREAL",), "cereal box", "box"),
        (("JaNougatBits",), "cereal box", "box"),
        (("MILK", "BaerenMarkeFrischeAlpenmilch38"), "milk carton", "box"),
        (("HohesCOrange",), "juice bottle", "disc"),
        (("BOTTLE",), "bottle", "disc"),
        (("TEAPOT",), "unknown object", "box"),
    ],
)
def test_nominal_footprints(names: tuple[str, ...], kind: str, shape: str) -> None:
    fp = footprint_of(*names)
    assert (fp.kind, fp.shape) == (kind, shape)
    assert 0.02 <= fp.width <= fp.length <= 0.3
    if shape == "disc":
        assert fp.width == fp.length


# -- titles ------------------------------------------------------------------------------------------------


def titles(fig: Figure) -> list[str]:
    out = [fig.get_suptitle()] + [ax.get_title() for ax in fig.axes]
    return [t for t in out if t]


@pytest.mark.parametrize("case", sorted(COSTMAP_CASES))
def test_titles_say_each_thing_once(bundled_placements: Placements, case: str) -> None:
    kwargs = COSTMAP_CASES[case]
    fig = plot_costmap(bundled_placements, "SPOON", **kwargs, **GROUP)
    step = Step(case)
    answer = bundled_placements.costmap(
        "SPOON",
        location=bundled_placements.symbolic_location("SPOON", storage=True, **GROUP) if step is Step.STORAGE else None,
        placed=kwargs.get("placed", ()),
        **GROUP,
    )
    assert answer.step is step
    first_line = fig.get_suptitle().splitlines()[0]
    assert len(re.findall(rf"\b{step.value}\b", first_line)) == 1, first_line
    for title in titles(fig):
        assert not re.search(r"\b(\w+)\W+\1\b", title, flags=re.IGNORECASE), title


def test_no_plot_title_stutters(bundled_placements: Placements) -> None:
    for fig in (
        plot_overlay(bundled_placements, "BOWL", "SPOON", placed=[BOWL_2], **GROUP),
        plot_orientations(bundled_placements, "SPOON", **GROUP),
        plot_table(bundled_placements, **GROUP),
        plot_demo(bundled_placements, seed=3, **GROUP),
    ):
        for title in titles(fig):
            assert not re.search(r"\b(\w+)\W+\1\b", title, flags=re.IGNORECASE), title


def test_storage_costmap_names_its_location(bundled_placements: Placements, real_placements: Placements) -> None:
    for placements, group in ((bundled_placements, GROUP), (real_placements, {})):
        location = placements.symbolic_location("SPOON", storage=True, **group)
        fig = plot_costmap(placements, "SPOON", storage=True, **group)
        assert f"kept in {location}" in fig.get_suptitle()
        assert location in axes_of(fig, "costmap").get_title()


# -- orientations ------------------------------------------------------------------------------------------


def test_a_mode_at_180_degrees_is_one_peak_in_the_middle(bundled_placements: Placements) -> None:
    item = bundled_placements.model.groups[bundled_placements.resolve_group(**GROUP)].items["SpoonSoup"]
    d = item.destination
    (far,) = [j for j, m in enumerate(d.orientation_means) if abs(m) > 3.0]
    ax = plot_orientations(bundled_placements, "SpoonSoup", **GROUP).axes[far]
    low, high = ax.get_xlim()
    (density,) = [line for line in ax.lines if line.get_label() == "fitted wrapped normal"]
    x, y = np.asarray(density.get_xdata()), np.asarray(density.get_ydata())
    assert x[y.argmax()] == pytest.approx((low + high) / 2, abs=1.0)
    assert y[0] < 1e-3 * y.max() and y[-1] < 1e-3 * y.max()  # nothing at the panel's edges
    bars = [p for p in ax.patches if p.get_height() > 0]
    assert len(bars) >= 2
    # the observed yaws form one block around the mean, not two halves at the edges
    assert all(low < b.get_x() and b.get_x() + b.get_width() < high for b in bars)
    assert max(b.get_x() for b in bars) - min(b.get_x() for b in bars) < 60


def test_orientation_bins_are_narrower_than_sigma_and_all_in_degrees(
    bundled_placements: Placements, real_model: PlacementModel
) -> None:
    for source, group, otype in ((bundled_placements, GROUP, "SpoonSoup"), (Placements(real_model), {}, "SpoonSoup")):
        item = source.model.groups[source.resolve_group(**group)].items[otype]
        d = item.destination
        fig = plot_orientations(source, otype, **group)
        drawn(fig)
        for j, ax in enumerate(fig.axes):
            sigma = math.degrees(math.sqrt(d.orientation_variances[j]))
            widths = {round(p.get_width(), 9) for p in ax.patches}
            if (d.labels == j).any():
                assert widths and max(widths) < sigma
            else:  # a seat's component no row of this type fell into (place_settings): said, no bins
                assert not widths and "no rows" in [t.get_text() for t in ax.texts]
            assert f"σ {sigma:.1f}°" in ax.get_title()
            assert "°" in ax.get_xlabel() and "°" in ax.get_ylabel()
            ticks = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
            assert ticks and all(re.fullmatch(r"-?\d+°", t) and -180 < int(t[:-1]) <= 180 for t in ticks), ticks
        every_text = " ".join(t.get_text() for t in fig.findobj(Text))
        assert "rad" not in every_text and "π" not in every_text


def test_bins_per_sigma_is_checked(bundled_placements: Placements) -> None:
    for bad in (0.5, math.nan, True, "3"):
        with pytest.raises(QueryError, match=r"bins_per_sigma must be a number in \[1, 100\]"):
            plot_orientations(bundled_placements, "SPOON", bins_per_sigma=bad, **GROUP)


# -- table -------------------------------------------------------------------------------------------------


def test_table_is_small_multiples_with_the_weights(real_placements: Placements) -> None:
    group = next(iter(real_placements.model.groups.values()))
    fig = plot_table(real_placements)
    panels = {ax.get_gid(): ax for ax in fig.axes if (ax.get_gid() or "").startswith("table:")}
    assert set(panels) == {f"table:{t}" for t in group.items}
    # the real data, place_settings: one component per seat for its 7 setting types (5 seats), milk 3,
    # orange juice 1, nougat 2
    assert group.seats is not None and len(group.seats.seats) == 5
    assert sum(it.destination.n_components for it in group.items.values()) == 41
    limits = {(ax.get_xlim(), ax.get_ylim()) for ax in panels.values()}
    assert len(limits) == 1  # shared, so positions compare across panels
    renderer = drawn(fig)
    for otype, item in group.items.items():
        ax = panels[f"table:{otype}"]
        gids = {e.get_gid() for e in ax.patches if isinstance(e, Ellipse)}
        assert gids == {f"ellipse:{otype}:{j}:2sigma" for j in range(item.destination.n_components)}
        weights = labels(ax, f"weight:{otype}:")
        assert [t.get_text() for t in weights] == [f"w={w:.2f}" for w in item.destination.weights]
        boxes = [text_box(t, renderer) for t in weights]
        assert disjoint(boxes) and all(inside(b, ax.get_window_extent(renderer)) for b in boxes)
        assert any(p.get_gid() == "table" for p in ax.patches)


# -- demo --------------------------------------------------------------------------------------------------


def assert_order_numbers_apart(fig: Figure, n: int) -> None:
    renderer = drawn(fig)
    ax = fig.axes[0]
    numbers = labels(ax, "order:")
    assert sorted(int(t.get_text()) for t in numbers) == list(range(1, n + 1))
    boxes = [text_box(t, renderer) for t in numbers]
    overlapping = [
        (a.get_text(), b.get_text())
        for (a, ba), (b, bb) in itertools.combinations(zip(numbers, boxes, strict=True), 2)
        if ba.overlaps(bb)
    ]
    assert not overlapping
    frame = ax.get_window_extent(renderer)
    assert all(inside(b, frame) for b in boxes)


def test_demo_order_numbers_do_not_overlap(bundled_placements: Placements, real_placements: Placements) -> None:
    from costmap_learning.query.table_setting import set_table

    for placements, group, seed in ((bundled_placements, GROUP, 3), (real_placements, {}, 0), (real_placements, {}, 7)):
        n = len(set_table(placements, seed=seed, **group).steps)
        assert_order_numbers_apart(plot_demo(placements, seed=seed, **group), n)


def test_demo_draws_footprints_turned_by_the_yaw(bundled_placements: Placements) -> None:
    from costmap_learning.query.table_setting import set_table

    setting = set_table(bundled_placements, seed=3, **GROUP)
    ax = plot_demo(bundled_placements, seed=3, **GROUP).axes[0]
    patches = [p for p in ax.patches if (p.get_gid() or "").startswith("footprint:")]
    assert len(patches) == len(setting.steps)
    knives = [s for s in setting.steps if s.object_type == "KnifeTable"]
    drawn_knives = [p for p in patches if p.get_gid().startswith("footprint:KnifeTable:")]
    assert knives and len(drawn_knives) == len(knives)
    for s, p in zip(knives, drawn_knives, strict=True):
        assert p.get_angle() == pytest.approx(math.degrees(s.yaw))


def test_place_labels_keeps_crowded_labels_apart() -> None:
    from costmap_learning.plots.drawing import new_figure

    fig = new_figure(4, 4)
    ax = fig.add_subplot()
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    anchors = [(0.5, 0.5)] * 6 + [(0.51, 0.5), (0.98, 0.98), (0.02, 0.02)]
    placed = place_labels(ax, anchors, [f"label {i}" for i in range(len(anchors))], fontsize=8)
    renderer = drawn(fig)
    boxes = [text_box(t, renderer) for t in placed]
    assert disjoint(boxes)
    assert all(inside(b, ax.get_window_extent(renderer)) for b in boxes)
    assert [t.xy for t in placed] == [pytest.approx(a) for a in anchors]
