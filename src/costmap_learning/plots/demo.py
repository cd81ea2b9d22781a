"""The picture of a demo table setting: every object :func:`set_table` placed, and its yaw."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from costmap_learning.config import TableRect
from costmap_learning.plots.drawing import draw_yaw_arrows, group_title, set_limits, table_figure, type_colour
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
    """Draw a finished :class:`TableSetting`: a marker and a yaw arrow per placed object, numbered in order.

    The yaw arrows are one quiver with gid ``samples`` holding one arrow per placed object.
    """
    fig, ax, xs, ys = table_figure(7.6, 8.0, table_rect)
    types = list(dict.fromkeys(s.object_type for s in setting.steps))
    for n, otype in enumerate(types):
        steps = [s for s in setting.steps if s.object_type == otype]
        ax.scatter(
            [s.x for s in steps],
            [s.y for s in steps],
            s=60,
            color=type_colour(n),
            edgecolors="black",
            linewidths=0.6,
            zorder=5,
            label=f"{otype} ({len(steps)})",
        )
    if setting.steps:
        poses = np.array([(s.x, s.y, s.yaw) for s in setting.steps])
        quiver = draw_yaw_arrows(ax, poses[:, 0], poses[:, 1], poses[:, 2], color="black", width=0.005, zorder=6)
        quiver.set_gid("samples")
        for order, s in enumerate(setting.steps, 1):
            ax.annotate(str(order), (s.x, s.y), xytext=(-9, 4), textcoords="offset points", fontsize=6, zorder=7)
        xs += poses[:, 0].tolist()
        ys += poses[:, 1].tolist()
    else:
        ax.text(0.5, 0.5, "nothing was placed", transform=ax.transAxes, ha="center")
    set_limits(ax, xs, ys)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    ax.set_title(
        f"{title}{chr(10) if title else ''}{len(setting.steps)} objects, numbered in the order placed; "
        f"arrows show yaw\n{group_title(setting.group)}",
        fontsize=8,
    )
    return fig
