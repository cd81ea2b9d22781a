"""Pictures of costmap answers: what a planner is told for one object type, and two types on one table."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from costmap_learning.config import TableRect
from costmap_learning.errors import QueryError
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
from costmap_learning.query.answer import CostmapAnswer, Step
from costmap_learning.query.placements import Placements, parse_placed

__all__ = ["plot_costmap", "plot_overlay"]

_STEP_TEXT = {
    Step.STORAGE: "where it is kept; placed objects play no part",
    Step.ALL: "all components (nothing placed)",
    Step.CUT: "cut (occupied components dropped)",
    Step.RELATIONAL: "relational (followed the relations of the placed objects)",
    Step.FALLBACK: "fallback to the cut (no relation left a free component)",
}


def _check_samples(samples: Any) -> int:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 0:
        raise QueryError(f"samples must be a non-negative integer, got {samples!r}")
    return int(samples)


def _draw_heat(ax: Axes, answer: CostmapAnswer, resolution: float, cmap: str, alpha: float) -> Any:
    raster = answer.raster(resolution)
    x0, y0 = raster.bottom_left
    extent = (x0, x0 + raster.columns * raster.resolution, y0, y0 + raster.rows * raster.resolution)
    values = np.ma.masked_less_equal(raster.values, 0.0)
    return ax.imshow(
        values,
        extent=extent,
        origin="lower",
        cmap=cmap,
        vmin=0.0,
        vmax=1.0,
        alpha=alpha,
        interpolation="nearest",
        zorder=1,
    ), extent


def _colour_bar(fig: Figure, ax: Axes, image: Any, label: str, slot: int) -> None:
    """A colour bar beside the (equal-aspect) axes; ``slot`` stacks several from the top."""
    cax = ax.inset_axes((1.04, 0.55 - 0.5 * slot, 0.05, 0.4))
    bar = fig.colorbar(image, cax=cax)
    bar.set_label(label, fontsize=7)
    bar.ax.tick_params(labelsize=6)


def _draw_points(
    ax: Axes,
    params: CostmapParams,
    returned: set[int],
    object_type: str,
    colour: Any = None,
    labelled: bool = True,
) -> tuple[list[float], list[float]]:
    """Training points, coloured by their component; points of components not returned are faded."""
    for j in range(params.n_components):
        rows = params.labels == j
        if not rows.any():
            continue
        kept = j in returned
        c = colour if colour is not None else component_colour(j)
        ax.scatter(
            params.points[rows, 0],
            params.points[rows, 1],
            s=14,
            color=c,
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
    table_rect: TableRect | None = None,
) -> Figure:
    """Draw the costmap answer for ``object_type`` given the ``placed`` objects.

    The picture holds the answer's raster as a heat map with a colour bar, the item's training points
    coloured by component, the 1, 2 and 3 sigma ellipses of every returned component, the mean yaw of
    every returned component, the table outline, the placed objects and ``samples`` sampled poses as
    arrows. The title names the step of the costmap algorithm that produced the answer.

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
    table_rect : TableRect, optional
        The table outline (default IslandArea); not drawn for the storage costmap.

    Returns
    -------
    Figure

    Raises
    ------
    QueryError
        For an unknown type or group name, bad placed objects, a bad sample count, or no free placement.
    """
    n_samples = _check_samples(samples)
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
    params = item.storage if answer.step is Step.STORAGE else item.destination
    rect = table_rect or TableRect()

    on_table = answer.step is not Step.STORAGE
    placed_xy = list(objects)
    returned = set(answer.indices)

    fig = new_figure(9.0, 7.6) if on_table else new_figure(7.0, 5.6)
    if on_table:
        grid = fig.add_gridspec(1, 2, width_ratios=(1.0, 2.3))
        _draw_overview(fig.add_subplot(grid[0]), answer, params, placed_xy, rect)
        ax = fig.add_subplot(grid[1])
    else:
        ax = fig.add_subplot()
    ax.set_gid("costmap")

    # the answer, zoomed onto its boxes, the placed objects and the samples
    image, extent = _draw_heat(ax, answer, resolution, "YlOrRd", 0.85)
    _colour_bar(fig, ax, image, "costmap value (density / max)", 0)
    poses = answer.sample(n_samples, seed)
    xs = [extent[0], extent[1], *(p[1] for p in placed_xy), *poses[:, 0].tolist()]
    ys = [extent[2], extent[3], *(p[2] for p in placed_xy), *poses[:, 1].tolist()]
    # arrows scale with the view, so they read the same for a cup's and a plate's costmap
    length = 0.06 * max(max(xs) - min(xs), max(ys) - min(ys), 0.1)
    if on_table:
        draw_table(ax, rect)
    _draw_points(ax, params, returned, item.object_type)
    for c in answer.components:
        colour = component_colour(c.index)
        draw_component_ellipses(
            ax,
            item.object_type,
            c.index,
            c.mean,
            c.covariance,
            colour,
            label=f"component {c.index}: 1σ, 2σ, 3σ" if c.index == min(returned) else None,
        )
        ax.annotate(
            f"component {c.index}\nw={c.weight:.2f}",
            c.mean,
            xytext=(8, 8),
            textcoords="offset points",
            fontsize=7,
            color="black",
            zorder=8,
        )
    means = np.array([c.mean for c in answer.components])
    mean_yaws = draw_yaw_arrows(
        ax,
        means[:, 0],
        means[:, 1],
        [c.orientation.mean for c in answer.components],
        1.5 * length,
        color="black",
        width=0.006,
        zorder=7,
        label="mean yaw of a component",
    )
    mean_yaws.set_gid("orientation")
    if placed_xy:
        _draw_placed(ax, placed_xy)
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
    set_limits(ax, xs, ys, margin=0.05)
    ax.set_title("the answer", fontsize=8)
    fig.legend(loc="outside lower center", fontsize=7, ncols=2, frameon=False)

    kind = "destination" if on_table else "storage"
    title = (
        f"{answer.object_type} {kind} costmap, step: {answer.step.value}: {_STEP_TEXT[answer.step]}\n{group_title(key)}"
    )
    if answer.relations:
        title += "\nrelations followed: " + ", ".join(
            f"{r.base_type}[{r.base_component}] → {r.target_type}[{r.target_component}]" for r in answer.relations
        )
    if answer.ignored:
        title += "\nignored (unknown type): " + ", ".join(i.object_type for i in answer.ignored)
    fig.suptitle(title, fontsize=9)
    return fig


def _draw_overview(
    ax: Axes,
    answer: CostmapAnswer,
    params: CostmapParams,
    placed: Sequence[tuple[str, float, float]],
    rect: TableRect,
) -> None:
    """Where the answer lies among everything learned for the item: all points, the returned 3σ boxes."""
    ax.set_gid("overview")
    xs, ys = _draw_points(ax, params, set(answer.indices), answer.object_type, labelled=False)
    draw_table(ax, rect, labelled=False)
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
        _draw_placed(ax, placed, labelled=False)
        xs += [p[1] for p in placed]
        ys += [p[2] for p in placed]
    set_limits(ax, xs, ys, margin=0.05)
    ax.set_title("everything learned; dashed: returned 3σ boxes", fontsize=8)


def _draw_placed(ax: Axes, placed: Sequence[tuple[str, float, float]], labelled: bool = True) -> None:
    """The placed objects as black crosses, each labelled with its type."""
    xs = [p[1] for p in placed]
    ys = [p[2] for p in placed]
    markers = ax.scatter(
        xs,
        ys,
        marker="X",
        s=90 if labelled else 40,
        color="#222222",
        edgecolors="white",
        linewidths=1.0,
        zorder=9,
        label="placed objects" if labelled else None,
    )
    markers.set_gid("placed")
    for otype, x, y in placed:
        ax.annotate(
            otype,
            (x, y),
            xytext=(6, -10),
            textcoords="offset points",
            fontsize=7,
            fontweight="bold",
            color="#222222",
            zorder=7,
        )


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
    table_rect: TableRect | None = None,
) -> Figure:
    """Draw the destination costmaps of two object types on one table, as the thesis showed bowls and spoons.

    Each type gets its own heat map colour, its training points and the 1, 2 and 3 sigma ellipses of its
    returned components. ``placed`` is passed to both queries, so the two answers are those a planner
    would get for the same table state.

    Returns
    -------
    Figure

    Raises
    ------
    QueryError
        For an unknown type or group name, bad placed objects, or no free placement.
    """
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    items = [placements.resolve_item(key, t) for t in (type_a, type_b)]
    if items[0].object_type == items[1].object_type:
        raise QueryError(
            f"plot overlay needs two different object types, got {type_a!r} and {type_b!r} "
            f"(both mean {items[0].object_type})"
        )
    objects = parse_placed(placed)  # (type, x, y) records, validated once
    fig, ax, xs, ys = table_figure(5.4, 9.0, table_rect)
    cmaps = (("Blues", "#1f5fa8"), ("Oranges", "#d9620b"))
    steps = []
    for n, (name, item, (cmap, colour)) in enumerate(zip((type_a, type_b), items, cmaps, strict=True)):
        answer = placements.costmap(name, placed=objects, kitchen=kitchen, human=human, table=table, context=context)
        steps.append(f"{item.object_type}: {answer.step.value}")
        image, extent = _draw_heat(ax, answer, resolution, cmap, 0.6)
        _colour_bar(fig, ax, image, f"{item.object_type} costmap value", n)
        xs += [extent[0], extent[1]]
        ys += [extent[2], extent[3]]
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
        _draw_placed(ax, objects)
        xs += [p[1] for p in objects]
        ys += [p[2] for p in objects]
    set_limits(ax, xs, ys)
    ax.set_title(
        f"{items[0].object_type} and {items[1].object_type} destination costmaps\n"
        f"steps: {', '.join(steps)}\n{group_title(key)}",
        fontsize=8,
    )
    fig.legend(loc="outside lower center", fontsize=7, ncols=2, frameon=False)
    return fig
