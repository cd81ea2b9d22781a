"""The picture of a demo table setting: every object :func:`set_table` placed, its footprint and its yaw."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from costmap_learning.config import TableRect
from costmap_learning.plots.drawing import (
    ARROW_LENGTH,
    draw_yaw_arrows,
    group_title,
    set_limits,
    table_figure,
    type_colour,
)
from costmap_learning.plots.footprints import footprint_of, footprint_patch
from costmap_learning.plots.labels import place_labels
from costmap_learning.query.placements import Placements
from costmap_learning.query.table_setting import TableSetting, set_table

__all__ = ["plot_demo", "plot_setting"]


def plot_demo(
    placements: Placements,
    *,
    kitchen: str = "",
    human: str = "",
    table: str = "",
    context: str = "",
    seed: int = 0,
    table_rect: TableRect | None = None,
) -> Figure:
    """Set the table of one group with :func:`set_table` and draw the result.

    Parameters
    ----------
    placements : Placements
    kitchen, human, table, context : str
        The group, resolved as in any query.
    seed : int
        Seed of :func:`set_table`; the same seed draws the same table.
    table_rect : TableRect, optional
        The table outline (default IslandArea).

    Returns
    -------
    Figure
    """
    setting = set_table(placements, kitchen=kitchen, human=human, table=table, context=context, seed=seed)
    return plot_setting(setting, table_rect=table_rect, title=f"demo table setting (seed {seed})")


def plot_setting(setting: TableSetting, *, table_rect: TableRect | None = None, title: str = "") -> Figure:
    """Draw a finished :class:`TableSetting`: footprint, centre and yaw arrow per placed object, numbered in order.

    Each object is drawn at its nominal footprint (:mod:`costmap_learning.plots.footprints`) turned by its
    yaw. The yaw arrows are one quiver with gid ``samples`` holding one arrow per placed object. The order
    numbers (gid ``order:<n>``) are set where they overlap neither each other nor a centre, with a leader
    line when they had to move away from their object.
    """
    fig, ax, xs, ys = table_figure(7.8, 8.4, table_rect)
    types = list(dict.fromkeys(s.object_type for s in setting.steps))
    for n, otype in enumerate(types):
        steps = [s for s in setting.steps if s.object_type == otype]
        fp = footprint_of(otype)
        for i, s in enumerate(steps):
            patch = footprint_patch(
                fp,
                s.x,
                s.y,
                s.yaw,
                facecolor=type_colour(n),
                alpha=0.3,
                edgecolor=type_colour(n),
                linewidth=0.8,
                zorder=3,
            )
            patch.set_gid(f"footprint:{otype}:{i}")
            ax.add_patch(patch)
            reach = 0.5 * max(fp.length, fp.width)
            xs += [s.x - reach, s.x + reach]
            ys += [s.y - reach, s.y + reach]
        ax.scatter(
            [s.x for s in steps],
            [s.y for s in steps],
            s=22,
            color=type_colour(n),
            edgecolors="black",
            linewidths=0.5,
            zorder=5,
            label=f"{otype} ({len(steps)}, {fp.kind})",
        )
    if setting.steps:
        poses = np.array([(s.x, s.y, s.yaw) for s in setting.steps])
        quiver = draw_yaw_arrows(ax, poses[:, 0], poses[:, 1], poses[:, 2], color="black", width=0.004, zorder=6)
        quiver.set_gid("samples")
        tips_x = poses[:, 0] + ARROW_LENGTH * np.cos(poses[:, 2])
        tips_y = poses[:, 1] + ARROW_LENGTH * np.sin(poses[:, 2])
        xs += [*poses[:, 0].tolist(), *tips_x.tolist()]
        ys += [*poses[:, 1].tolist(), *tips_y.tolist()]
    else:
        ax.text(0.5, 0.5, "nothing was placed", transform=ax.transAxes, ha="center")
    set_limits(ax, xs, ys)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    ax.set_title(
        f"{title}{chr(10) if title else ''}{len(setting.steps)} objects at nominal footprints, numbered in the "
        f"order placed; arrows show yaw\n{group_title(setting.group)}",
        fontsize=8,
    )
    if setting.steps:
        place_labels(
            ax,
            [(s.x, s.y) for s in setting.steps],
            [str(order) for order in range(1, len(setting.steps) + 1)],
            obstacles=list(zip(tips_x.tolist(), tips_y.tolist(), strict=True)),
            marker_radius=3.5,
            gids=[f"order:{order}" for order in range(1, len(setting.steps) + 1)],
            fontsize=6,
            zorder=8,
        )
    return fig
