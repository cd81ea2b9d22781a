"""Pictures of what was learned: orientation models, the choice of k, relations, and a group's table."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch

from costmap_learning.circular import wrapped_normal_pdf
from costmap_learning.config import TableRect
from costmap_learning.errors import QueryError
from costmap_learning.model.records import PlacementModel
from costmap_learning.plots.drawing import (
    as_placements,
    component_colour,
    draw_destinations,
    draw_yaw_arrows,
    group_title,
    new_figure,
    set_limits,
    table_figure,
    type_colour,
)
from costmap_learning.query.placements import Placements

__all__ = ["plot_orientations", "plot_relations", "plot_silhouette", "plot_table"]

_PI_TICKS = (-math.pi, -math.pi / 2, 0.0, math.pi / 2, math.pi)
_PI_LABELS = ("−π", "−π/2", "0", "π/2", "π")


def plot_orientations(
    source: Placements | PlacementModel,
    object_type: str,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    storage: bool = False,
    bins: int = 24,
) -> Figure:
    """One panel per component: a histogram of the observed yaws and the fitted wrapped-normal density.

    The rows of a component are those whose most probable component it is (the fit's labels). The axis
    runs from -pi to pi and the density is wrapped, so a component whose yaws lie around ±pi shows one
    mode split across the two edges of the panel, never two fitted modes.

    Parameters
    ----------
    source : Placements or PlacementModel
    object_type : str
        Planner or VR type.
    kitchen, human, table, context : str
        The group, resolved as in any query.
    storage : bool
        The storage costmap's components instead of the destination's.
    bins : int
        Histogram bins on [-pi, pi].

    Returns
    -------
    Figure
        With exactly one Axes per component.
    """
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise QueryError(f"bins must be a positive integer, got {bins!r}")
    placements = as_placements(source)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    item = placements.resolve_item(key, object_type)
    params = item.storage if storage else item.destination
    k = params.n_components
    ncols = min(k, 3)
    nrows = math.ceil(k / ncols)
    fig = new_figure(3.2 * ncols, 2.6 * nrows + 0.5)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[k:]:
        ax.remove()
    grid = np.linspace(-math.pi, math.pi, 721)
    edges = np.linspace(-math.pi, math.pi, bins + 1)
    for j, ax in enumerate(axes[:k]):
        yaws = params.yaws[params.labels == j]
        mean = float(params.orientation_means[j])
        variance = float(params.orientation_variances[j])
        colour = component_colour(j)
        if yaws.size:
            ax.hist(
                yaws,
                bins=edges,
                density=True,
                color=colour,
                alpha=0.45,
                edgecolor="white",
                label=f"observed ({yaws.size})",
            )
        else:
            ax.text(0.5, 0.5, "no rows", transform=ax.transAxes, ha="center", va="center", fontsize=8)
        ax.plot(
            grid, wrapped_normal_pdf(grid, mean, variance), color="black", linewidth=1.5, label="fitted wrapped normal"
        )
        ax.axvline(mean, color=colour, linestyle="--", linewidth=1.0)
        ax.set_xlim(-math.pi, math.pi)
        ax.set_xticks(_PI_TICKS, _PI_LABELS)
        ax.set_xlabel("yaw (rad)", fontsize=8)
        ax.set_ylabel("density", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(
            f"component {j}: mean {math.degrees(mean):+.0f}°, σ {math.degrees(math.sqrt(variance)):.0f}°",
            fontsize=8,
        )
        ax.legend(fontsize=6, loc="upper left")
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
    """Every object type's destination components of one group on the table: 2-sigma ellipses and mean yaws.

    Returns
    -------
    Figure
    """
    placements = as_placements(source)
    key = placements.resolve_group(kitchen=kitchen, human=human, table=table, context=context)
    group = placements.model.groups[key]
    fig, ax, xs, ys = table_figure(7.6, 8.0, table_rect)
    for n, (otype, item) in enumerate(group.items.items()):
        colour = type_colour(n)
        d = item.destination
        point_xs, point_ys = draw_destinations(
            ax,
            otype,
            d,
            colour,
            point_size=5,
            point_alpha=0.3,
            mean_size=30,
            linewidths=0.6,
            label=f"{otype} (k={d.n_components})",
        )
        draw_yaw_arrows(ax, d.means[:, 0], d.means[:, 1], d.orientation_means, color=colour, width=0.005, zorder=6)
        xs += point_xs
        ys += point_ys
    set_limits(ax, xs, ys)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    left_out = f"\nleft out (too few rows): {', '.join(group.left_out)}" if group.left_out else ""
    ax.set_title(
        f"learned destinations: 2σ ellipses and mean yaw per component\n{group_title(key)}{left_out}",
        fontsize=8,
    )
    return fig
