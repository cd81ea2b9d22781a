"""The plots: every figure renders to a non-blank PNG, holds the artists that show the numbers of the query
API, works on the bundled and the real data, and the ``plot`` commands turn bad arguments into clear errors."""

from __future__ import annotations

import argparse
import io
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, FancyArrowPatch
from matplotlib.quiver import Quiver

from costmap_learning.adapters.plot_cli import add_plot_parser, check_output, save_figure
from costmap_learning.errors import CostmapLearningError, QueryError, UnknownNameError, UnknownObjectTypeError
from costmap_learning.model.persistence import save_model
from costmap_learning.model.records import PlacementModel
from costmap_learning.plots import (
    plot_costmap,
    plot_demo,
    plot_orientations,
    plot_overlay,
    plot_relations,
    plot_silhouette,
    plot_table,
)
from costmap_learning.plots.costmaps import MASK_BELOW
from costmap_learning.plots.drawing import ellipse_geometry
from costmap_learning.query import Placements
from costmap_learning.query.table_setting import set_table

GROUP = {"human": "ALICE", "context": "BREAKFAST"}
"""One group of the bundled data, which has several humans and contexts."""


def png_of(fig: Figure, path: Path) -> np.ndarray:
    fig.savefig(path, dpi=60)
    return np.asarray(matplotlib.image.imread(path))


def assert_not_blank(image: np.ndarray) -> None:
    height, width = image.shape[:2]
    assert 150 <= height <= 3000 and 150 <= width <= 3000, image.shape
    colours = np.unique((image[..., :3] * 255).round().astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 20, f"only {len(colours)} distinct colours"


def main_axes(fig: Figure, gid: str = "costmap") -> Axes:
    (ax,) = [a for a in fig.axes if a.get_gid() == gid]
    return ax


def ellipses(ax: Axes) -> list[Ellipse]:
    return [p for p in ax.patches if isinstance(p, Ellipse) and (p.get_gid() or "").startswith("ellipse:")]


def quiver(ax: Axes, gid: str) -> Quiver:
    (q,) = [c for c in ax.collections if isinstance(c, Quiver) and c.get_gid() == gid]
    return q


ALL_PLOTS: dict[str, Callable[[Placements, dict[str, str]], Figure]] = {
    "costmap": lambda p, g: plot_costmap(p, "SPOON", placed=[("BOWL", -0.75, 1.06)], samples=20, **g),
    "storage": lambda p, g: plot_costmap(p, "SPOON", storage=True, samples=5, **g),
    "overlay": lambda p, g: plot_overlay(p, "BOWL", "SPOON", **g),
    "orientations": lambda p, g: plot_orientations(p, "SpoonSoup", **g),
    "silhouette": lambda p, g: plot_silhouette(p.model, "CUP", **g),
    "relations": lambda p, g: plot_relations(p.model, "BOWL", "SPOON", **g),
    "table": lambda p, g: plot_table(p, **g),
    "demo": lambda p, g: plot_demo(p, seed=3, **g),
}


# -- rendering ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ALL_PLOTS))
def test_every_plot_renders_on_the_bundled_data(bundled_placements: Placements, tmp_path: Path, name: str) -> None:
    fig = ALL_PLOTS[name](bundled_placements, GROUP)
    assert isinstance(fig, Figure)
    assert_not_blank(png_of(fig, tmp_path / f"{name}.png"))


@pytest.mark.parametrize("name", sorted(ALL_PLOTS))
def test_every_plot_renders_on_the_real_data(real_placements: Placements, tmp_path: Path, name: str) -> None:
    assert_not_blank(png_of(ALL_PLOTS[name](real_placements, {}), tmp_path / f"{name}.png"))


def test_a_blank_figure_fails_the_check(tmp_path: Path) -> None:
    from costmap_learning.plots.drawing import new_figure

    with pytest.raises(AssertionError, match="distinct colours"):
        assert_not_blank(png_of(new_figure(5, 5), tmp_path / "blank.png"))


# -- costmap -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "placed",
    [(), [("BOWL", -0.75, 1.06)], [("SPOON", -0.69, 0.68)], [("TEAPOT", -1.0, 1.0)]],
    ids=["all", "relational", "cut", "unknown-type"],
)
def test_costmap_draws_three_ellipses_per_returned_component(
    bundled_placements: Placements, placed: list[tuple[str, float, float]]
) -> None:
    answer = bundled_placements.costmap("SPOON", placed=placed, **GROUP)
    fig = plot_costmap(bundled_placements, "SPOON", placed=placed, **GROUP)
    ax = main_axes(fig)
    drawn = ellipses(ax)
    assert len(drawn) == 3 * len(answer.components)
    for c in answer.components:
        mine = sorted((e for e in drawn if e.get_gid().split(":")[2] == str(c.index)), key=lambda e: e.width)
        assert [e.get_gid().split(":")[3] for e in mine] == ["1sigma", "2sigma", "3sigma"]
        assert mine[0].center == pytest.approx(c.mean)
        assert [e.width for e in mine] == pytest.approx([mine[0].width * n for n in (1, 2, 3)])
    assert answer.step.value in fig.get_suptitle()
    assert any(p.get_gid() == "table" for p in ax.patches)


def test_costmap_heat_map_is_the_answers_raster(bundled_placements: Placements) -> None:
    answer = bundled_placements.costmap("SPOON", placed=[("BOWL", -0.75, 1.06)], **GROUP)
    raster = answer.raster(0.02)
    fig = plot_costmap(
        bundled_placements, "SPOON", placed=[("BOWL", -0.75, 1.06)], resolution=0.02, scale="global", **GROUP
    )
    (image,) = main_axes(fig).images
    x0, y0 = raster.bottom_left
    assert image.get_extent() == pytest.approx([x0, x0 + raster.columns * 0.02, y0, y0 + raster.rows * 0.02])
    assert image.origin == "lower"
    shown = image.get_array()
    np.testing.assert_array_equal(shown.data[~shown.mask], raster.values[~shown.mask])
    assert (raster.values[shown.mask] < MASK_BELOW).all()
    assert [a.get_gid() for a in fig.axes] == ["overview", "costmap", "colorbar"]
    (colour_bar,) = [a for a in fig.axes if a.get_gid() == "colorbar"]
    assert colour_bar.get_ylim() == pytest.approx((0.0, 1.0))


@pytest.mark.parametrize("n", [1, 7, 50])
def test_costmap_draws_one_arrow_per_sample_along_its_yaw(bundled_placements: Placements, n: int) -> None:
    fig = plot_costmap(bundled_placements, "SPOON", samples=n, seed=4, **GROUP)
    q = quiver(main_axes(fig), "samples")
    poses = bundled_placements.costmap("SPOON", **GROUP).sample(n, 4)
    assert q.N == n
    np.testing.assert_allclose(q.get_offsets(), poses[:, :2])
    np.testing.assert_allclose(np.arctan2(q.V, q.U), poses[:, 2], atol=1e-9)


def test_costmap_without_samples_has_no_sample_arrows(bundled_placements: Placements) -> None:
    ax = main_axes(plot_costmap(bundled_placements, "SPOON", **GROUP))
    assert not [c for c in ax.collections if c.get_gid() == "samples"]


def test_costmap_labels_the_placed_objects(bundled_placements: Placements) -> None:
    placed = [("BOWL", -0.75, 1.06), ("CUP", -0.7, 0.9)]
    ax = main_axes(plot_costmap(bundled_placements, "SPOON", placed=placed, **GROUP))
    (markers,) = [c for c in ax.collections if c.get_gid() == "placed"]
    np.testing.assert_allclose(markers.get_offsets(), [(-0.75, 1.06), (-0.7, 0.9)])
    assert {"BOWL", "CUP"} <= {t.get_text() for t in ax.texts}


def test_storage_costmap_has_one_panel_and_no_table(bundled_placements: Placements) -> None:
    answer = bundled_placements.costmap(
        "SPOON", location=bundled_placements.symbolic_location("SPOON", storage=True, **GROUP), **GROUP
    )
    fig = plot_costmap(bundled_placements, "SPOON", storage=True, **GROUP)
    ax = main_axes(fig)
    assert "storage" in fig.get_suptitle()
    assert len(ellipses(ax)) == 3 * len(answer.components)
    assert not [p for p in ax.patches if p.get_gid() == "table"]


def test_costmap_says_no_free_placement(bundled_placements: Placements) -> None:
    item = bundled_placements.model.groups[bundled_placements.resolve_group(**GROUP)].items["SpoonSoup"]
    placed = [("SPOON", float(x), float(y)) for x, y in item.destination.means]
    with pytest.raises(QueryError, match="no free placement"):
        plot_costmap(bundled_placements, "SPOON", placed=placed, **GROUP)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"samples": -1}, "samples must be a non-negative integer"),
        ({"samples": 2.5}, "samples must be a non-negative integer"),
        ({"placed": [("BOWL", math.nan, 1.0)]}, "finite number"),
        ({"placed": [("BOWL", 1.0)]}, r"\(type, x, y\) triple"),
    ],
)
def test_costmap_bad_arguments(bundled_placements: Placements, kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(QueryError, match=match):
        plot_costmap(bundled_placements, "SPOON", **GROUP, **kwargs)


def test_unknown_type_and_group_are_clear_errors(bundled_placements: Placements) -> None:
    with pytest.raises(UnknownObjectTypeError, match=r"unknown object type 'TEAPOT'.*known are"):
        plot_costmap(bundled_placements, "TEAPOT", **GROUP)
    with pytest.raises(UnknownObjectTypeError, match="unknown object type 'TEAPOT'"):
        plot_orientations(bundled_placements, "TEAPOT", **GROUP)
    with pytest.raises(UnknownNameError, match=r"no human given.*\['ALICE', 'BOB'\]"):
        plot_table(bundled_placements)


# -- overlay, relations, table, demo ---------------------------------------------------------------------


def test_overlay_draws_both_types(bundled_placements: Placements) -> None:
    fig = plot_overlay(bundled_placements, "BOWL", "SPOON", **GROUP)
    ax = fig.axes[0]
    assert len(ax.images) == 2
    group = bundled_placements.model.groups[bundled_placements.resolve_group(**GROUP)]
    for vr in ("BowlLarge", "SpoonSoup"):
        mine = [e for e in ellipses(ax) if e.get_gid().split(":")[1] == vr]
        assert len(mine) == 3 * group.items[vr].destination.n_components


def test_overlay_and_relations_need_two_types(bundled_placements: Placements) -> None:
    with pytest.raises(QueryError, match="two different object types"):
        plot_overlay(bundled_placements, "SPOON", "SpoonSoup", **GROUP)
    with pytest.raises(QueryError, match="never reflexive"):
        plot_relations(bundled_placements, "BOWL", "BowlLarge", **GROUP)


def test_relations_draw_one_arrow_per_component_of_a(real_model: PlacementModel) -> None:
    group = next(iter(real_model.groups.values()))
    links = group.relations[("BowlLarge", "SpoonSoup")]
    fig = plot_relations(real_model, "BOWL", "SPOON")
    arrows = [p for p in fig.axes[0].patches if isinstance(p, FancyArrowPatch)]
    assert sorted(a.get_gid() for a in arrows) == sorted(f"relation:{i}:{j}" for i, j in enumerate(links))


def test_table_draws_every_type_of_the_group(bundled_placements: Placements) -> None:
    group = bundled_placements.model.groups[bundled_placements.resolve_group(**GROUP)]
    drawn = [e for ax in plot_table(bundled_placements, **GROUP).axes for e in ellipses(ax)]
    assert len(drawn) == sum(it.destination.n_components for it in group.items.values())
    assert {e.get_gid().split(":")[1] for e in drawn} == set(group.items)


def test_demo_draws_every_placed_object_and_its_yaw(bundled_placements: Placements) -> None:
    setting = set_table(bundled_placements, seed=3, **GROUP)
    q = quiver(plot_demo(bundled_placements, seed=3, **GROUP).axes[0], "samples")
    assert q.N == len(setting.steps) > 0
    np.testing.assert_allclose(q.get_offsets(), [(s.x, s.y) for s in setting.steps])
    np.testing.assert_allclose(np.arctan2(q.V, q.U), [s.yaw for s in setting.steps], atol=1e-9)


# -- orientations and silhouette ---------------------------------------------------------------------------


def test_orientations_one_panel_per_component(bundled_placements: Placements) -> None:
    item = bundled_placements.model.groups[bundled_placements.resolve_group(**GROUP)].items["SpoonSoup"]
    fig = plot_orientations(bundled_placements, "SPOON", **GROUP)
    assert len(fig.axes) == item.destination.n_components
    for ax, mean in zip(fig.axes, item.destination.orientation_means, strict=True):
        low, high = ax.get_xlim()
        assert (low + high) / 2 == pytest.approx(math.degrees(mean))  # centred on the component's mean
        assert 0 < high - low <= 360


def test_orientation_density_is_wrapped_so_pi_is_one_mode(real_model: PlacementModel) -> None:
    item = next(iter(real_model.groups.values())).items["SpoonSoup"]
    near_pi = [j for j, m in enumerate(item.destination.orientation_means) if abs(m) > 2.8]
    assert near_pi, "the real data has far-side spoons near ±pi (SPEC 6)"
    labels = item.destination.labels
    # place_settings has one spoon component per seat; a seat where no spoon was demonstrated has no rows
    assert any((labels == j).any() for j in near_pi), "a near-±pi component holds spoon rows"
    fig = plot_orientations(real_model, "SpoonSoup")
    assert len(fig.axes) == item.destination.n_components
    for j, ax in enumerate(fig.axes):
        (density,) = [line for line in ax.lines if line.get_label() == "fitted wrapped normal"]
        y = np.asarray(density.get_ydata())
        assert y.argmax() == pytest.approx(len(y) // 2, abs=2)  # one peak, in the middle of the panel
        widths = [p.get_width() for p in ax.patches]
        heights = [p.get_height() for p in ax.patches]
        if (labels == j).any():
            assert sum(h * w for h, w in zip(heights, widths, strict=True)) == pytest.approx(1.0)
        else:  # said, not an empty histogram
            assert not widths and "no rows" in [t.get_text() for t in ax.texts]


def test_silhouette_marks_the_chosen_k(real_data: Path) -> None:
    from costmap_learning.config import Config, FitConfig
    from costmap_learning.model.cache import fit_from_file

    thesis = Config(fit=FitConfig(method="thesis"))  # the silhouette search is the thesis method's
    models = (fit_from_file(None, thesis)[0], fit_from_file(real_data, thesis)[0])
    for source, group in zip(models, (GROUP, {}), strict=True):
        placements = Placements(source)
        item = source.groups[placements.resolve_group(**group)].items["Cup"]
        ax = plot_silhouette(source, "CUP", **group).axes[0]
        (chosen,) = [line for line in ax.lines if line.get_gid() == "chosen"]
        k = item.destination.n_components
        assert chosen.get_label() == f"chosen k={k}"
        assert list(chosen.get_xdata()) == [k]
        assert list(chosen.get_ydata()) == [pytest.approx(item.destination.silhouette[k])]
        (scores,) = [line for line in ax.lines if line.get_label() == "silhouette score"]
        assert list(scores.get_xdata()) == list(range(2, 10))


def test_ellipse_geometry_follows_the_covariance() -> None:
    width, height, angle = ellipse_geometry([[4.0, 0.0], [0.0, 1.0]], 2)
    assert (width, height) == pytest.approx((8.0, 4.0))
    assert angle % 180 == pytest.approx(0.0)
    width, height, angle = ellipse_geometry([[1.0, 0.0], [0.0, 9.0]], 1)
    assert (width, height) == pytest.approx((6.0, 2.0))
    assert angle % 180 == pytest.approx(90.0)


# -- command line ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model_file(bundled_model: PlacementModel, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("model") / "bundled.model.json"
    save_model(bundled_model, path)
    return path


def plot_parser() -> argparse.ArgumentParser:
    from costmap_learning.adapters.cli_common import add_group as _add_group
    from costmap_learning.adapters.cli_common import add_source as _add_source

    parser = argparse.ArgumentParser(prog="costmap-learning")
    add_plot_parser(parser.add_subparsers(dest="command", required=True), _add_source, _add_group)
    return parser


def run_plot(argv: list[str]) -> tuple[int, str]:
    args = plot_parser().parse_args(argv)
    out = io.StringIO()
    return args.func(args, out), out.getvalue()


COMMANDS = {
    "costmap": ["costmap", "SPOON", "--placed", "BOWL:-0.75,1.06", "--samples", "10", "--seed", "2"],
    "storage": ["costmap", "SPOON", "--storage"],
    "overlay": ["overlay", "BOWL", "SPOON"],
    "orientations": ["orientations", "SPOON"],
    "silhouette": ["silhouette", "CUP"],
    "relations": ["relations", "BOWL", "SPOON"],
    "table": ["table"],
    "demo": ["demo", "--seed", "1"],
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_plot_commands_write_a_png(model_file: Path, tmp_path: Path, name: str) -> None:
    target = tmp_path / f"{name}.png"
    argv = [
        "plot",
        *COMMANDS[name],
        "--model",
        str(model_file),
        "--human",
        "ALICE",
        "--context",
        "BRUNCH",
        "--dpi",
        "50",
        "-o",
        str(target),
    ]
    code, printed = run_plot(argv)
    assert code == 0
    assert printed.strip() == f"wrote {target}"
    assert_not_blank(np.asarray(matplotlib.image.imread(target)))


def test_plot_command_on_the_default_data(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("COSTMAP_LEARNING_CACHE", str(tmp_path / "cache"))
    target = tmp_path / "silhouette.svg"
    assert (
        run_plot(["plot", "silhouette", "CUP", "--human", "BOB", "--context", "BREAKFAST", "-o", str(target)])[0] == 0
    )
    assert target.read_text(encoding="utf-8").lstrip().startswith("<?xml")


@pytest.mark.parametrize(
    ("argv", "error", "match"),
    [
        (["costmap", "TEAPOT"], UnknownObjectTypeError, "unknown object type 'TEAPOT'"),
        (["costmap", "SPOON", "--placed", "BOWL"], QueryError, "expected TYPE:x,y"),
        (["costmap", "SPOON", "--placed", "BOWL:a,b"], QueryError, "x and y must be numbers"),
        (["costmap", "SPOON", "--samples", "-3"], QueryError, "--samples must be a non-negative integer"),
        (["overlay", "BOWL", "TEAPOT"], UnknownObjectTypeError, "unknown object type 'TEAPOT'"),
        (["relations", "SPOON", "SPOON"], QueryError, "never reflexive"),
        (["table", "--human", "CAROL"], UnknownNameError, r"unknown human 'CAROL'.*\['ALICE', 'BOB'\]"),
        (["silhouette", "CUP", "--dpi", "0"], QueryError, r"--dpi must be a number in \[10.0, 1000.0\]"),
        (["silhouette", "CUP", "--dpi", "nan"], QueryError, r"--dpi must be a number in \[10.0, 1000.0\], got nan"),
    ],
)
def test_plot_commands_bad_arguments(
    model_file: Path, tmp_path: Path, argv: list[str], error: type[Exception], match: str
) -> None:
    target = tmp_path / "x.png"
    full = ["plot", *argv, "--model", str(model_file), "--context", "BREAKFAST", "-o", str(target)]
    if "--human" not in argv:
        full += ["--human", "ALICE"]
    with pytest.raises(error, match=match):
        run_plot(full)
    assert not target.exists()


@pytest.mark.parametrize(
    ("output", "match"),
    [
        ("missing/dir/x.png", "folder .*missing/dir does not exist"),
        (".", "is a folder"),
        ("x.jpeg", r"expected a file name ending in \.png, \.pdf, \.svg"),
        ("x", "got no suffix"),
    ],
)
def test_plot_commands_unwritable_output(model_file: Path, tmp_path: Path, output: str, match: str) -> None:
    target = tmp_path / output
    with pytest.raises(QueryError, match=match):
        run_plot(
            [
                "plot",
                "table",
                "--model",
                str(model_file),
                "--human",
                "ALICE",
                "--context",
                "BREAKFAST",
                "-o",
                str(target),
            ]
        )
    with pytest.raises(QueryError, match=match):
        check_output(target)


def test_save_figure_turns_os_errors_into_query_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from costmap_learning.plots.drawing import new_figure

    fig = new_figure(2, 2)

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(fig, "savefig", refuse)
    with pytest.raises(QueryError, match=r"cannot write plot to .*Permission denied"):
        save_figure(fig, tmp_path / "x.png")


def wired() -> bool:
    from costmap_learning.adapters.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return "plot" in sub.choices


@pytest.mark.skipif(not wired(), reason="the plot command is not yet wired into adapters/cli.py")
def test_main_runs_plot_and_turns_bad_arguments_into_exit_2(
    model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from costmap_learning.adapters.cli import main

    common = ["--model", str(model_file), "--human", "ALICE", "--context", "BREAKFAST"]
    out = io.StringIO()
    assert main(["plot", "costmap", "SPOON", "--samples", "3", *common, "-o", str(tmp_path / "s.png")], out) == 0
    assert (tmp_path / "s.png").is_file()
    for argv, match in [
        (["plot", "costmap", "TEAPOT", *common, "-o", str(tmp_path / "t.png")], "unknown object type 'TEAPOT'"),
        (["plot", "costmap", "SPOON", "--placed", "BOWL", *common, "-o", str(tmp_path / "t.png")], "expected TYPE:x,y"),
        (["plot", "table", *common, "-o", str(tmp_path / "no" / "t.png")], "does not exist"),
    ]:
        assert main(argv, io.StringIO()) == 2
        err = capsys.readouterr().err
        assert err.startswith("costmap-learning: error: ") and match in err
        assert "Traceback" not in err


@pytest.mark.parametrize("command", [["costmap", "SPOON"], ["overlay", "SPOON", "CUP"]])
def test_plot_warns_about_an_unknown_placed_type_like_query(
    model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]
) -> None:
    from costmap_learning.adapters.cli import main

    common = ["--model", str(model_file), "--human", "ALICE", "--context", "BREAKFAST"]
    argv = ["plot", *command, "--placed", "BOWLL:-0.65,2.22", *common, "-o", str(tmp_path / "p.png")]
    assert main(argv, io.StringIO()) == 0
    err = capsys.readouterr().err
    assert "warning: placed object type 'BOWLL' was ignored" in err
    assert "did you mean 'BOWL'?" in err


def test_errors_are_the_packages_own() -> None:
    assert issubclass(UnknownObjectTypeError, CostmapLearningError)
    assert issubclass(QueryError, CostmapLearningError)


@pytest.mark.parametrize("command", ["costmap", "overlay"])
def test_plot_scale_option(model_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command: str) -> None:
    import costmap_learning.plots.costmaps as costmaps

    seen: list[str] = []
    name = "plot_costmap" if command == "costmap" else "plot_overlay"
    real = getattr(costmaps, name)

    def spy(*args: Any, **kwargs: Any) -> Figure:
        seen.append(kwargs["scale"])
        return real(*args, **kwargs)

    monkeypatch.setattr(costmaps, name, spy)
    types = ["SPOON"] if command == "costmap" else ["BOWL", "SPOON"]
    common = ["--model", str(model_file), "--human", "ALICE", "--context", "BRUNCH", "--dpi", "40"]
    for extra in ([], ["--scale", "log"], ["--scale", "global"]):
        assert run_plot(["plot", command, *types, *extra, *common, "-o", str(tmp_path / "s.png")])[0] == 0
    assert seen == ["component", "log", "global"]
    with pytest.raises(SystemExit) as exc:
        plot_parser().parse_args(["plot", command, *types, "--scale", "linear", "-o", "x.png"])
    assert exc.value.code == 2
