"""Pictures of costmap answers: what a planner is told for one object type, and two types on one table.

Heat maps
---------
The heat map is the answer's raster (see :mod:`costmap_learning.query.answer`) drawn with one of three
scales (:data:`SCALES`):

- ``"component"`` (the default): every component's own density divided by its peak, the largest of them per
  cell, so every returned component shows its shape at full strength whatever its weight (the weights are
  in the labels);
- ``"log"``: the raster's values on a log colour scale from :data:`LOG_FLOOR` to 1, so a component of weight
  0.02 still shows while the colours keep meaning the raster's values;
- ``"global"``: the raster's values on a linear scale, exactly as :meth:`CostmapAnswer.raster` gives them; a
  low-weight component is faint.

Cells below :data:`MASK_BELOW` are masked and the colour map fades to transparent towards its low end, so
the table and everything under the heat map show through where the costmap is (nearly) zero.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import Colormap, ListedColormap, LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.patches import Rectangle

from costmap_learning.config import TableRect
from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import CostmapLearningError, QueryError
from costmap_learning.model.records import CostmapParams
from costmap_learning.plots.drawing import (
    component_colour,
    draw_component_ellipses,
    draw_table,
    draw_yaw_arrows,
    group_title,
    new_figure,
    set_limits,
    table_figure,
)
from costmap_learning.plots.footprints import footprint_of, footprint_patch
from costmap_learning.plots.labels import place_labels
from costmap_learning.query.answer import CostmapAnswer, Raster, Step
from costmap_learning.query.placements import PlacedObject, Placements, parse_placed

__all__ = ["LOG_FLOOR", "MASK_BELOW", "SCALES", "component_scaled", "heat_colormap", "plot_costmap", "plot_overlay"]

SCALES = ("component", "log", "global")
"""The heat map scales; the first is the default."""

LOG_FLOOR = 1e-3
"""Lowest value of the log colour scale, relative to the raster's maximum."""

MASK_BELOW = 1e-3
"""Cells whose (scaled) value is below this are not drawn at all."""

_STEP_TEXT = {
    Step.ALL: "nothing is placed, so every component is returned",
    Step.CUT: "only objects of this type are placed; the components they occupy are dropped",
    Step.RELATIONAL: "followed the relations of the placed objects",
    Step.FALLBACK: "no relation left a free component, so only the occupied components were dropped",
}

_SCALE_LABEL = {
    "log": "costmap value (density / its maximum), log scale",
    "global": "costmap value (density / its maximum)",
    "component": "density / the peak of its own component",
}


def _check_samples(samples: Any) -> int:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 0:
        raise QueryError(f"samples must be a non-negative integer, got {samples!r}")
    return int(samples)


def _check_scale(scale: Any) -> str:
    if not isinstance(scale, str) or scale not in SCALES:
        raise QueryError(f"scale must be one of {', '.join(SCALES)}, got {scale!r}")
    return scale


def heat_colormap(name: str) -> Colormap:
    """Matplotlib's colour map ``name`` with an opacity that rises from 0 at its low end to 0.9 at 40 %."""
    base = colormaps[name].resampled(256)
    colours = base(np.linspace(0.0, 1.0, 256))
    colours[:, 3] = 0.9 * np.clip(np.linspace(0.0, 1.0, 256) / 0.4, 0.0, 1.0)
    return ListedColormap(colours, name=f"{name}_fading").with_extremes(bad=(0.0, 0.0, 0.0, 0.0))


def component_scaled(answer: CostmapAnswer, raster: Raster) -> npt.NDArray[np.float64]:
    """Per cell, the largest over the answer's components of the component's density divided by its peak.

    Parameters
    ----------
    answer : CostmapAnswer
    raster : Raster
        A raster of ``answer``; its grid is used.

    Returns
    -------
    ndarray, shape (raster.rows, raster.columns)
        In [0, 1]; zero where the raster is (outside every component's 3-sigma box, and poses the answer's
        footprint exclusion leaves out).
    """
    r = raster.resolution
    x0, y0 = raster.bottom_left
    xs = x0 + (np.arange(raster.columns) + 0.5) * r
    ys = y0 + (np.arange(raster.rows) + 0.5) * r
    out = np.zeros((raster.rows, raster.columns))
    for c in answer.components:
        inv = np.linalg.inv(np.asarray(c.covariance, dtype=np.float64))
        dx = (xs - c.mean[0])[None, :]
        dy = (ys - c.mean[1])[:, None]
        q = inv[0, 0] * dx * dx + (inv[0, 1] + inv[1, 0]) * dx * dy + inv[1, 1] * dy * dy
        in_x = (xs + 0.5 * r >= c.box.x) & (xs - 0.5 * r <= c.box.x + c.box.width)
        in_y = (ys + 0.5 * r >= c.box.y) & (ys - 0.5 * r <= c.box.y + c.box.height)
        out = np.maximum(out, np.where(in_y[:, None] & in_x[None, :], np.exp(-0.5 * q), 0.0))
    return np.where(raster.values > 0.0, out, 0.0)


def _draw_heat(ax: Axes, answer: CostmapAnswer, raster: Raster, scale: str, cmap: str) -> AxesImage:
    x0, y0 = raster.bottom_left
    extent = (x0, x0 + raster.columns * raster.resolution, y0, y0 + raster.rows * raster.resolution)
    values = component_scaled(answer, raster) if scale == "component" else np.asarray(raster.values)
    norm: Normalize = LogNorm(LOG_FLOOR, 1.0, clip=True) if scale == "log" else Normalize(0.0, 1.0)
    image = ax.imshow(
        np.ma.masked_less(values, MASK_BELOW),
        extent=extent,
        origin="lower",
        cmap=heat_colormap(cmap),
        norm=norm,
        interpolation="nearest",
        zorder=1,
    )
    image.set_gid(f"heat:{scale}")
    return image


def _colour_bar(fig: Figure, ax: Axes | list[Axes], image: AxesImage, label: str, shrink: float = 0.6) -> None:
    """A colour bar beside ``ax`` in a slot of its own, so it never covers anything drawn in the axes."""
    bar = fig.colorbar(image, ax=ax, location="right", shrink=shrink, pad=0.02, aspect=25)
    bar.ax.set_gid("colorbar")
    bar.set_label(label, fontsize=7)
    bar.ax.tick_params(labelsize=6)


def _draw_points(
    ax: Axes,
    params: CostmapParams,
    returned: set[int],
    object_type: str,
    labelled: bool = True,
) -> tuple[list[float], list[float]]:
    """Training points, coloured by their component; points of components not returned are faded."""
    for j in range(params.n_components):
        rows = params.labels == j
        if not rows.any():
            continue
        kept = j in returned
        ax.scatter(
            params.points[rows, 0],
            params.points[rows, 1],
            s=14 if labelled else 8,
            color=component_colour(j),
            alpha=0.9 if kept else 0.3,
            edgecolors="white",
            linewidths=0.4,
            zorder=3,
            label=(
                f"{object_type} component {j} ({int(rows.sum())} rows){'' if kept else ', not returned'}"
                if labelled
                else None
            ),
        )
    return params.points[:, 0].tolist(), params.points[:, 1].tolist()


def _placed_yaw(placements: Placements, key: GroupKey, p: PlacedObject) -> tuple[str, float | None]:
    """The VR type of a placed object and the mean yaw of its type's component nearest to it (None if unknown)."""
    try:
        item = placements.resolve_item(key, p.object_type)
    except CostmapLearningError:
        return p.object_type, None
    d = item.destination
    j = int(np.argmin(np.hypot(d.means[:, 0] - p.x, d.means[:, 1] - p.y)))
    return item.object_type, float(d.orientation_means[j])


def _draw_placed(
    ax: Axes,
    placements: Placements,
    key: GroupKey,
    placed: Sequence[PlacedObject],
    ignored: set[str],
    labelled: bool = True,
) -> tuple[list[float], list[float]]:
    """Each placed object as its nominal footprint (a box turned to the mean yaw of its nearest component).

    Returns the extents of the footprints, for the limits.
    """
    xs: list[float] = []
    ys: list[float] = []
    for i, p in enumerate(placed):
        vr, yaw = _placed_yaw(placements, key, p)
        fp = footprint_of(p.object_type, vr)
        unknown = p.object_type in ignored
        patch = footprint_patch(
            fp,
            p.x,
            p.y,
            yaw or 0.0,
            facecolor="#8c8c8c",
            alpha=0.45,
            edgecolor="#222222",
            linewidth=1.0,
            linestyle="--" if unknown else "-",
            zorder=4,
            label="placed objects (nominal footprints)" if labelled and i == 0 else None,
        )
        patch.set_gid(f"footprint:{i}:{p.object_type}")
        ax.add_patch(patch)
        reach = 0.5 * max(fp.length, fp.width)
        xs += [p.x - reach, p.x + reach]
        ys += [p.y - reach, p.y + reach]
    centres = ax.scatter(
        [p.x for p in placed], [p.y for p in placed], s=8 if labelled else 4, color="#222222", zorder=9
    )
    centres.set_gid("placed")
    return xs, ys


def _arrow_tips(
    xs: npt.ArrayLike, ys: npt.ArrayLike, yaws: npt.ArrayLike, length: float
) -> tuple[list[float], list[float]]:
    """The tips of arrows ``length`` metres long from (``xs``, ``ys``) along ``yaws`` (shape (n,) each)."""
    x = np.asarray(xs, dtype=np.float64)
    y = np.asarray(ys, dtype=np.float64)
    yaw = np.asarray(yaws, dtype=np.float64)
    return (x + length * np.cos(yaw)).tolist(), (y + length * np.sin(yaw)).tolist()


def plot_costmap(
    placements: Placements,
    object_type: str,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    placed: Iterable[Any] = (),
    storage: bool = False,
    samples: int = 0,
    seed: int = 0,
    equal_weights: bool = False,
    resolution: float = 0.01,
    scale: str = "component",
    table_rect: TableRect | None = None,
) -> Figure:
    """Draw the costmap answer for ``object_type`` given the ``placed`` objects.

    A destination costmap gets two panels: the whole table (gid ``overview``) with the heat map on it,
    every training point of the item and the returned components' 3-sigma boxes; and the answer zoomed
    (gid ``costmap``) with the heat map, the training points coloured by component, the 1, 2 and 3 sigma
    ellipses, mean yaw and weight of every returned component, and ``samples`` sampled poses as arrows.
    Placed objects are drawn at their nominal footprint (:mod:`costmap_learning.plots.footprints`). The
    colour bar has a slot of its own beside the zoom. A storage costmap gets the zoom only, titled with the
    storage location. The title names the step of the costmap algorithm that produced the answer.

    Parameters
    ----------
    placements : Placements
        The query API; the answer is exactly what :meth:`Placements.costmap` returns.
    object_type : str
        Planner or VR type.
    kitchen, human, table, context : str
        The group, resolved as in any query.
    placed : iterable of (type, x, y)
        Objects already placed, in the data's frame.
    storage : bool
        Draw the storage costmap instead of the destination costmap.
    samples : int
        Number of poses to sample from the answer and draw as arrows.
    seed : int
        Seed of the samples.
    equal_weights : bool
        As in :meth:`Placements.costmap`.
    resolution : float
        Raster cell size, metres.
    scale : {"component", "log", "global"}
        Colour scale of the heat map; see the module docstring.
    table_rect : TableRect, optional
        The table (default IslandArea); not drawn for the storage costmap.

    Returns
    -------
    Figure

    Raises
    ------
    QueryError
        For an unknown type or group name, bad placed objects, a bad sample count or scale, or no free
        placement.
    """
    n_samples = _check_samples(samples)
    scale = _check_scale(scale)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    item = placements.resolve_item(key, object_type)
    objects = parse_placed(placed)
    location = item.storage_location if storage else None
    answer = placements.costmap(
        object_type,
        location=location,
        placed=objects,
        equal_weights=equal_weights,
        kitchen=kitchen,
        human=human,
        table=table,
        context=context,
    )
    raster = answer.raster(resolution)
    params = item.storage if answer.step is Step.STORAGE else item.destination
    rect = table_rect or TableRect()
    on_table = answer.step is not Step.STORAGE
    returned = set(answer.indices)
    ignored = {i.object_type for i in answer.ignored}

    fig = new_figure(9.4, 7.8) if on_table else new_figure(7.4, 5.8)
    overview: Axes | None = None
    grid = None
    if on_table:
        grid = fig.add_gridspec(1, 2, width_ratios=(1.0, 2.3))
        overview = fig.add_subplot(grid[0])
        ax = fig.add_subplot(grid[1])
    else:
        ax = fig.add_subplot()
    ax.set_gid("costmap")

    # the answer, zoomed onto its boxes, the placed objects and the samples
    image = _draw_heat(ax, answer, raster, scale, "YlOrRd")
    x0, y0 = raster.bottom_left
    xs = [x0, x0 + raster.columns * raster.resolution]
    ys = [y0, y0 + raster.rows * raster.resolution]
    poses = answer.sample(n_samples, seed)
    xs += poses[:, 0].tolist()
    ys += poses[:, 1].tolist()
    if objects:
        fx, fy = _draw_placed(ax, placements, key, objects, ignored)
        xs += fx
        ys += fy
    # arrows scale with the view, so they read the same for a cup's and a plate's costmap
    length = 0.06 * max(max(xs) - min(xs), max(ys) - min(ys), 0.1)
    if on_table:
        draw_table(ax, rect)
    _draw_points(ax, params, returned, item.object_type)
    for c in answer.components:
        draw_component_ellipses(
            ax,
            item.object_type,
            c.index,
            c.mean,
            c.covariance,
            component_colour(c.index),
            label=f"component {c.index}: 1σ, 2σ, 3σ" if c.index == min(returned) else None,
        )
    means = np.array([c.mean for c in answer.components])
    mean_yaws = [c.orientation.mean for c in answer.components]
    arrows = draw_yaw_arrows(
        ax,
        means[:, 0],
        means[:, 1],
        mean_yaws,
        1.5 * length,
        color="black",
        width=0.006,
        zorder=7,
        label="mean yaw of a component",
    )
    arrows.set_gid("orientation")
    tx, ty = _arrow_tips(means[:, 0], means[:, 1], mean_yaws, 1.5 * length)
    mean_tips = list(zip(tx, ty, strict=True))
    xs += tx
    ys += ty
    if n_samples:
        quiver = draw_yaw_arrows(
            ax,
            poses[:, 0],
            poses[:, 1],
            poses[:, 2],
            length,
            color="#1b3a8a",
            width=0.003,
            alpha=0.7,
            zorder=6,
            label=f"{n_samples} sampled poses (seed {seed})",
        )
        quiver.set_gid("samples")
        tx, ty = _arrow_tips(poses[:, 0], poses[:, 1], poses[:, 2], length)
        xs += tx
        ys += ty
    set_limits(ax, xs, ys, margin=0.03)
    ax.set_title(f"storage location {location}" if location else "the answer", fontsize=8)
    _colour_bar(fig, ax, image, _SCALE_LABEL[scale])
    if overview is not None:
        _draw_overview(overview, placements, key, answer, raster, scale, params, objects, ignored, rect)
    if grid is not None and overview is not None:
        # both equal-aspect panels as tall as the figure allows: slots as wide as their data are
        ratios = [_aspect(overview), 1.15 * _aspect(ax)]
        grid.set_width_ratios(ratios)
        fig.set_size_inches(min(max(5.4 * sum(ratios) + 2.6, 7.0), 13.0), 7.8)
    fig.legend(loc="outside lower center", fontsize=7, ncols=2, frameon=False)
    fig.suptitle(_costmap_title(answer, key, location), fontsize=9)

    # labels last, once every limit and the layout are final
    anchors = [c.mean for c in answer.components] + [(p.x, p.y) for p in objects]
    texts = [f"component {c.index}\nw={c.weight:.2f}" for c in answer.components] + [
        f"{p.object_type}{' (ignored)' if p.object_type in ignored else ''}" for p in objects
    ]
    gids = [f"label:component:{c.index}" for c in answer.components] + [
        f"label:placed:{p.object_type}" for p in objects
    ]
    place_labels(ax, anchors, texts, gids=gids, obstacles=mean_tips, fontsize=7, zorder=10)
    if overview is not None and objects:
        place_labels(
            overview,
            [(p.x, p.y) for p in objects],
            [p.object_type for p in objects],
            gids=[f"label:placed:{p.object_type}" for p in objects],
            fontsize=6,
            fontweight="bold",
            zorder=10,
        )
    return fig


def _aspect(ax: Axes) -> float:
    """Width over height of the axes' data limits."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    return float((x1 - x0) / (y1 - y0))


def _costmap_title(answer: CostmapAnswer, key: GroupKey, location: str | None) -> str:
    """What was asked and which step answered, each said once."""
    if location is not None:
        title = f"{answer.object_type} storage costmap: kept in {location}; placed objects play no part"
    else:
        title = f"{answer.object_type} destination costmap, {answer.step.value} step: {_STEP_TEXT[answer.step]}"
    title += f"\n{group_title(key)}"
    if answer.relations:
        title += "\nrelations followed: " + ", ".join(
            f"{r.base_type}[{r.base_component}] → {r.target_type}[{r.target_component}]" for r in answer.relations
        )
    if answer.ignored:
        title += "\nignored (unknown type): " + ", ".join(i.object_type for i in answer.ignored)
    return title


def _draw_overview(
    ax: Axes,
    placements: Placements,
    key: GroupKey,
    answer: CostmapAnswer,
    raster: Raster,
    scale: str,
    params: CostmapParams,
    placed: Sequence[PlacedObject],
    ignored: set[str],
    rect: TableRect,
) -> None:
    """The whole table with the heat map on it, every training point of the item, the returned 3σ boxes."""
    ax.set_gid("overview")
    draw_table(ax, rect, labelled=False)
    _draw_heat(ax, answer, raster, scale, "YlOrRd")
    xs, ys = _draw_points(ax, params, set(answer.indices), answer.object_type, labelled=False)
    xs += [rect.x_min, rect.x_max]
    ys += [rect.y_min, rect.y_max]
    for c in answer.components:
        box = Rectangle(
            (c.box.x, c.box.y),
            c.box.width,
            c.box.height,
            fill=False,
            linestyle="--",
            edgecolor=component_colour(c.index),
            linewidth=1.0,
            zorder=4,
        )
        box.set_gid(f"box:{c.index}")
        ax.add_patch(box)
        xs += [c.box.x, c.box.x + c.box.width]
        ys += [c.box.y, c.box.y + c.box.height]
    if placed:
        fx, fy = _draw_placed(ax, placements, key, placed, ignored, labelled=False)
        xs += fx
        ys += fy
    set_limits(ax, xs, ys, margin=0.05)
    ax.set_title("the whole table; dashed: returned 3σ boxes", fontsize=8)


def plot_overlay(
    placements: Placements,
    type_a: str,
    type_b: str,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    placed: Iterable[Any] = (),
    resolution: float = 0.01,
    scale: str = "component",
    table_rect: TableRect | None = None,
) -> Figure:
    """Draw the destination costmaps of two object types on one table, as the thesis showed bowls and spoons.

    Each type gets its own heat map colour (``scale`` as in :func:`plot_costmap`), its training points and
    the 1, 2 and 3 sigma ellipses of its returned components. ``placed`` is passed to both queries, so the
    two answers are those a planner would get for the same table state.

    Returns
    -------
    Figure

    Raises
    ------
    QueryError
        For an unknown type or group name, bad placed objects, a bad scale, or no free placement.
    """
    scale = _check_scale(scale)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    items = [placements.resolve_item(key, t) for t in (type_a, type_b)]
    if items[0].object_type == items[1].object_type:
        raise QueryError(
            f"plot overlay needs two different object types, got {type_a!r} and {type_b!r} "
            f"(both mean {items[0].object_type})"
        )
    objects = parse_placed(placed)  # (type, x, y) records, validated once
    fig, ax, xs, ys = table_figure(5.8, 9.0, table_rect)
    cmaps = (("Blues", "#1f5fa8"), ("Oranges", "#d9620b"))
    steps = []
    ignored: set[str] = set()
    for name, item, (cmap, colour) in zip((type_a, type_b), items, cmaps, strict=True):
        answer = placements.costmap(name, placed=objects, kitchen=kitchen, human=human, table=table, context=context)
        ignored |= {i.object_type for i in answer.ignored}
        steps.append(f"{item.object_type}: {answer.step.value}")
        raster = answer.raster(resolution)
        image = _draw_heat(ax, answer, raster, scale, cmap)
        _colour_bar(fig, ax, image, f"{item.object_type}: {_SCALE_LABEL[scale]}", shrink=0.4)
        x0, y0 = raster.bottom_left
        xs += [x0, x0 + raster.columns * raster.resolution]
        ys += [y0, y0 + raster.rows * raster.resolution]
        d = item.destination
        ax.scatter(
            d.points[:, 0],
            d.points[:, 1],
            s=12,
            color=colour,
            alpha=0.8,
            edgecolors="white",
            linewidths=0.4,
            zorder=3,
            label=f"{item.object_type} training points ({item.n_samples})",
        )
        xs += d.points[:, 0].tolist()
        ys += d.points[:, 1].tolist()
        for c in answer.components:
            draw_component_ellipses(
                ax,
                item.object_type,
                c.index,
                c.mean,
                c.covariance,
                colour,
                label=f"{item.object_type} 1/2/3σ" if c is answer.components[0] else None,
            )
    if objects:
        fx, fy = _draw_placed(ax, placements, key, objects, ignored)
        xs += fx
        ys += fy
    set_limits(ax, xs, ys)
    ax.set_title(
        f"{items[0].object_type} and {items[1].object_type} destination costmaps\n"
        f"steps: {', '.join(steps)}\n{group_title(key)}",
        fontsize=8,
    )
    fig.legend(loc="outside lower center", fontsize=7, ncols=2, frameon=False)
    if objects:
        place_labels(
            ax,
            [(p.x, p.y) for p in objects],
            [p.object_type for p in objects],
            gids=[f"label:placed:{p.object_type}" for p in objects],
            fontsize=7,
            fontweight="bold",
            zorder=10,
        )
    return fig
