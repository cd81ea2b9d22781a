"""Pictures of what was learned: orientation models, the choice of k, relations, and a group's table."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch
from matplotlib.ticker import FuncFormatter, MaxNLocator

from costmap_learning.circular import circular_difference, wrapped_normal_pdf
from costmap_learning.config import TableRect
from costmap_learning.errors import QueryError
from costmap_learning.model.records import PlacementModel
from costmap_learning.plots.drawing import (
    ARROW_LENGTH,
    as_placements,
    component_colour,
    draw_component_ellipses,
    draw_destinations,
    draw_table,
    draw_yaw_arrows,
    group_title,
    new_figure,
    set_limits,
    table_figure,
    type_colour,
)
from costmap_learning.plots.labels import place_labels
from costmap_learning.query.placements import Placements

__all__ = ["plot_orientations", "plot_relations", "plot_silhouette", "plot_table"]

MAX_BINS = 3600
"""Most histogram bins in one orientation panel."""


def _wrap_degrees(value: float) -> float:
    """An angle in degrees, wrapped into (-180, 180]."""
    wrapped = math.remainder(value, 360.0)
    return 180.0 if wrapped == -180.0 else wrapped


def _degree_label(value: float, _position: object = None) -> str:
    return f"{_wrap_degrees(value):.0f}°"


def plot_orientations(
    source: Placements | PlacementModel,
    object_type: str,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    storage: bool = False,
    bins_per_sigma: float = 3.0,
) -> Figure:
    """One panel per component: a histogram of the observed yaws and the fitted wrapped-normal density.

    The rows of a component are those whose most probable component it is (the fit's labels). Every panel
    is centred on its component's mean yaw and reaches far enough to hold all of its rows (at most half a
    turn each way), so a component around ±180° is one peak in the middle of its panel; tick labels are
    wrapped into (-180°, 180°]. Everything is in degrees: the yaws, the density (per degree), the mean and σ
    in the titles. Bins are σ / ``bins_per_sigma`` wide.

    Parameters
    ----------
    source : Placements or PlacementModel
    object_type : str
        Planner or VR type.
    kitchen, human, table, context : str
        The group, resolved as in any query.
    storage : bool
        The storage costmap's components instead of the destination's.
    bins_per_sigma : float
        Histogram bins per standard deviation of the component's yaw, at least 1.

    Returns
    -------
    Figure
        With exactly one Axes per component.
    """
    if (
        isinstance(bins_per_sigma, bool)
        or not isinstance(bins_per_sigma, (int, float))
        or not (math.isfinite(bins_per_sigma) and 1.0 <= bins_per_sigma <= 100.0)
    ):
        raise QueryError(f"bins_per_sigma must be a number in [1, 100], got {bins_per_sigma!r}")
    placements = as_placements(source)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    item = placements.resolve_item(key, object_type)
    params = item.storage if storage else item.destination
    k = params.n_components
    ncols = min(k, 3)
    nrows = math.ceil(k / ncols)
    fig = new_figure(3.3 * ncols, 2.7 * nrows + 0.6)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[k:]:
        ax.remove()
    for j, ax in enumerate(axes[:k]):
        mean = math.degrees(float(params.orientation_means[j]))
        sigma = math.degrees(math.sqrt(float(params.orientation_variances[j])))
        # each yaw as mean + its signed circular difference from the mean: one unbroken axis around the mean
        yaws = mean + np.degrees(circular_difference(params.yaws[params.labels == j], math.radians(mean)))
        reach = max(5.0 * sigma, 5.0, 1.05 * float(np.max(np.abs(yaws - mean), initial=0.0)))
        half = min(180.0, reach)
        width = max(sigma / float(bins_per_sigma), 2.0 * half / MAX_BINS)
        n_bins = max(1, math.ceil(2.0 * half / width))
        edges = mean - half + width * np.arange(n_bins + 1)
        colour = component_colour(j)
        if yaws.size:
            ax.hist(
                yaws,
                bins=edges,
                density=True,
                color=colour,
                alpha=0.55,
                label=f"observed ({yaws.size}), bins {width:.1f}°",
            )
        else:
            ax.text(0.5, 0.5, "no rows", transform=ax.transAxes, ha="center", va="center", fontsize=8)
        grid = np.linspace(mean - half, mean + half, 721)
        density = wrapped_normal_pdf(np.radians(grid), math.radians(mean), float(params.orientation_variances[j]))
        ax.plot(grid, density * math.pi / 180.0, color="black", linewidth=1.3, label="fitted wrapped normal")
        ax.axvline(mean, color=colour, linestyle="--", linewidth=1.0)
        ax.set_xlim(mean - half, mean + half)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
        ax.xaxis.set_major_formatter(FuncFormatter(_degree_label))
        ax.set_xlabel("yaw (°), centred on the component mean", fontsize=7)
        ax.set_ylabel("density (1/°)", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.set_title(f"component {j}: mean {_wrap_degrees(mean):+.0f}°, σ {sigma:.1f}°", fontsize=8)
        ax.legend(fontsize=6, loc="best")
    kind = "storage" if storage else "destination"
    fig.suptitle(f"{item.object_type} {kind} yaws per component\n{group_title(key)}", fontsize=9)
    return fig


def plot_silhouette(
    source: Placements | PlacementModel,
    object_type: str,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
) -> Figure:
    """The silhouette score of k-means on the destinations for every tried k, with the chosen k marked.

    The marker of the chosen k is a Line2D labelled ``chosen k=<k>`` (gid ``chosen``).

    Returns
    -------
    Figure
    """
    placements = as_placements(source)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    item = placements.resolve_item(key, object_type)
    params = item.destination
    chosen = params.n_components
    fig = new_figure(5.6, 3.8)
    ax = fig.add_subplot()
    scores = dict(sorted(params.silhouette.items()))
    if scores:
        ax.plot(list(scores), list(scores.values()), marker="o", color="#1f77b4", label="silhouette score")
        ax.set_xticks(list(scores))
    else:
        ax.text(0.5, 0.5, "k was fixed; no silhouette scores", transform=ax.transAxes, ha="center")
    if chosen in scores:
        (marker,) = ax.plot(
            [chosen],
            [scores[chosen]],
            marker="*",
            markersize=18,
            color="#d62728",
            linestyle="none",
            label=f"chosen k={chosen}",
        )
        ax.annotate(
            f"k={chosen}",
            (chosen, scores[chosen]),
            xytext=(8, 8),
            textcoords="offset points",
            color="#d62728",
            fontsize=9,
        )
    else:
        marker = ax.axvline(chosen, color="#d62728", linestyle="--", label=f"chosen k={chosen}")
    marker.set_gid("chosen")
    ax.margins(x=0.08, y=0.15)
    ax.set_xlabel("number of components k")
    ax.set_ylabel("silhouette score")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(
        f"{item.object_type}: choice of the destination component count ({item.n_samples} rows)\n{group_title(key)}",
        fontsize=9,
    )
    return fig


def plot_relations(
    source: Placements | PlacementModel,
    type_a: str,
    type_b: str,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    table_rect: TableRect | None = None,
) -> Figure:
    """Arrows from each destination component of ``type_a`` to its related component of ``type_b``.

    The arrow ``A_i → B_j`` reads "a B that belongs with the A in component i goes in component j". Each
    arrow is a FancyArrowPatch with gid ``relation:<i>:<j>``; there is one per component of A.

    Returns
    -------
    Figure
    """
    placements = as_placements(source)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    item_a, item_b = (placements.resolve_item(key, t) for t in (type_a, type_b))
    if item_a.object_type == item_b.object_type:
        raise QueryError(
            f"relations link two different object types, got {type_a!r} and {type_b!r} "
            f"(both mean {item_a.object_type}); relations are never reflexive"
        )
    links = placements.model.groups[key].relations[(item_a.object_type, item_b.object_type)]
    fig, ax, xs, ys = table_figure(6.0, 8.0, table_rect)
    for n, item in enumerate((item_a, item_b)):
        colour = type_colour(2 * n)
        d = item.destination
        point_xs, point_ys = draw_destinations(
            ax,
            item.object_type,
            d,
            colour,
            point_size=10,
            point_alpha=0.35,
            mean_size=60,
            marker="o" if n == 0 else "s",
            label=f"{item.object_type} components",
        )
        for j in range(d.n_components):
            ax.annotate(
                f"{'AB'[n]}{j}",
                d.means[j],
                xytext=(5, 5),
                textcoords="offset points",
                fontsize=8,
                color=colour,
                fontweight="bold",
                zorder=6,
            )
        xs += point_xs
        ys += point_ys
    for i, j in enumerate(links):
        start = item_a.destination.means[i]
        end = item_b.destination.means[j]
        arrow = FancyArrowPatch(
            (float(start[0]), float(start[1])),
            (float(end[0]), float(end[1])),
            arrowstyle="-|>",
            mutation_scale=14,
            color="#222222",
            linewidth=1.4,
            zorder=7,
            shrinkA=4,
            shrinkB=4,
        )
        arrow.set_gid(f"relation:{i}:{j}")
        ax.add_patch(arrow)
    fig.legend(
        handles=[
            *ax.get_legend_handles_labels()[0],
            Line2D([], [], color="#222222", marker=">", label="A_i → related B_j"),
        ],
        fontsize=7,
        loc="outside lower center",
        ncols=2,
        frameon=False,
    )
    set_limits(ax, xs, ys)
    pairs = ", ".join(f"A{i}→B{j}" for i, j in enumerate(links))
    ax.set_title(f"relations A={item_a.object_type} → B={item_b.object_type}\n{pairs}\n{group_title(key)}", fontsize=8)
    return fig


def plot_table(
    source: Placements | PlacementModel,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    table_rect: TableRect | None = None,
) -> Figure:
    """Small multiples: one panel per object type of a group, each with the whole table.

    A panel (gid ``table:<type>``) shows the type's training points, the 2-sigma ellipse, mean and mean yaw
    of each destination component in the component's colour, and each component's weight ``w`` next to its
    mean. A group with seats (``place_settings``) also shows each seat: a square at its origin on the table
    edge and an arrow along its forward axis (gid ``seat:<type>:<seat>``). All panels share their limits,
    so positions compare across types.

    Returns
    -------
    Figure
    """
    placements = as_placements(source)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    group = placements.model.groups[key]
    rect = table_rect or TableRect()
    items = list(group.items.items())
    n = max(len(items), 1)
    ncols = min(n, 5)
    nrows = math.ceil(n / ncols)
    xs = [rect.x_min, rect.x_max, *(float(v) for _, it in items for v in it.destination.points[:, 0])]
    ys = [rect.y_min, rect.y_max, *(float(v) for _, it in items for v in it.destination.points[:, 1])]
    span_x = max(xs) - min(xs) + 0.1
    span_y = max(ys) - min(ys) + 0.1
    panel_w = 2.0
    fig = new_figure(panel_w * ncols + 0.4, nrows * (panel_w * span_y / span_x + 0.5) + 0.8)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True).ravel()
    for ax in axes[len(items) :]:
        ax.set_axis_off()
    for ax, (otype, item) in zip(axes, items, strict=False):
        ax.set_gid(f"table:{otype}")
        draw_table(ax, rect, labelled=False)
        if group.seats is not None:  # place_settings: each seat's origin and forward axis
            for s, seat in enumerate(group.seats.seats):
                tip = (seat.x + 0.15 * math.cos(seat.facing), seat.y + 0.15 * math.sin(seat.facing))
                arrow = ax.annotate(
                    "",
                    xy=tip,
                    xytext=(seat.x, seat.y),
                    arrowprops={"arrowstyle": "->", "color": "dimgray", "lw": 0.8},
                    zorder=4,
                )
                arrow.set_gid(f"seat:{otype}:{s}")
                ax.plot([seat.x], [seat.y], marker="s", color="dimgray", markersize=3, zorder=4)
        d = item.destination
        for j in range(d.n_components):
            colour = component_colour(j)
            rows = d.labels == j
            ax.scatter(d.points[rows, 0], d.points[rows, 1], s=4, color=colour, alpha=0.45, zorder=2)
            draw_component_ellipses(ax, otype, j, d.means[j], d.covariances[j], colour, sigmas=(2,))
        ax.scatter(
            d.means[:, 0],
            d.means[:, 1],
            s=16,
            color=[component_colour(j) for j in range(d.n_components)],
            edgecolors="black",
            linewidths=0.5,
            zorder=5,
        )
        draw_yaw_arrows(ax, d.means[:, 0], d.means[:, 1], d.orientation_means, color="black", width=0.012, zorder=6)
        set_limits(ax, xs, ys, margin=0.05)
        ax.set_title(f"{otype}\nk={d.n_components}, {item.n_samples} rows", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_xlabel("")
        ax.set_ylabel("")
    fig.supxlabel("x (m, map frame)", fontsize=8)
    fig.supylabel("y (m, map frame)", fontsize=8)
    left_out = f"\nleft out (too few rows): {', '.join(group.left_out)}" if group.left_out else ""
    fig.suptitle(
        "learned destinations per object type: 2σ ellipse, mean yaw and weight w of each component\n"
        f"{group_title(key)}{left_out}",
        fontsize=9,
    )
    for ax, (otype, item) in zip(axes, items, strict=False):
        d = item.destination
        tips = d.means + ARROW_LENGTH * np.column_stack([np.cos(d.orientation_means), np.sin(d.orientation_means)])
        place_labels(
            ax,
            [(float(x), float(y)) for x, y in d.means],
            [f"w={w:.2f}" for w in d.weights],
            obstacles=[(float(x), float(y)) for x, y in tips],
            marker_radius=3.0,
            gids=[f"weight:{otype}:{j}" for j in range(d.n_components)],
            fontsize=5.5,
            zorder=9,
        )
    return fig
