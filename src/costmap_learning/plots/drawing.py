"""Shared drawing primitives of the plots: figures, the table outline, sigma ellipses, model look-ups.

Every plot is drawn in the frame of the demonstrations (the map frame), in metres, with x to the right and
y up, the same frame the query API answers in. Artists that tests count carry a ``gid``:

- ``table``: the table outline;
- ``ellipse:<type>:<component>:<n>sigma``: the n-sigma ellipse of one component;
- ``placed``: the markers of the placed objects;
- ``samples``: the quiver of sampled poses (one arrow per sample);
- ``orientation``: the quiver of the component mean yaws.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Rectangle
from matplotlib.quiver import Quiver
from matplotlib.typing import ColorType

from costmap_learning.config import TableRect
from costmap_learning.demonstrations.records import GroupKey
from costmap_learning.errors import QueryError
from costmap_learning.model.records import CostmapParams, PlacementModel
from costmap_learning.query.placements import Placements

__all__ = [
    "ARROW_LENGTH",
    "SIGMAS",
    "arrow_components",
    "as_placements",
    "component_colour",
    "draw_component_ellipses",
    "draw_destinations",
    "draw_table",
    "draw_yaw_arrows",
    "ellipse_geometry",
    "group_title",
    "new_figure",
    "set_limits",
    "table_figure",
    "type_colour",
]

SIGMAS = (1, 2, 3)
"""The Mahalanobis radii of the ellipses drawn around every component."""

ARROW_LENGTH = 0.08
"""Length of a yaw arrow, metres."""

_TAB10 = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
_TAB20 = (
    *_TAB10,
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
    "#ff9896",
    "#c5b0d5",
    "#c49c94",
    "#f7b6d2",
    "#c7c7c7",
    "#dbdb8d",
    "#9edae5",
)


def new_figure(width: float, height: float) -> Figure:
    """A figure on the Agg canvas, so it renders and saves without a display (no pyplot involved)."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def table_figure(
    width: float, height: float, table_rect: TableRect | None = None
) -> tuple[Figure, Axes, list[float], list[float]]:
    """A figure of one axes that holds the table outline (default IslandArea).

    Parameters
    ----------
    width, height : float
        Figure size, inches.
    table_rect : TableRect, optional
        The table.

    Returns
    -------
    fig : Figure
    ax : Axes
    xs, ys : list of float
        The table's x and y extents, for the caller to extend with what it draws and pass to :func:`set_limits`.
    """
    rect = table_rect or TableRect()
    fig = new_figure(width, height)
    ax = fig.add_subplot()
    draw_table(ax, rect)
    return fig, ax, [rect.x_min, rect.x_max], [rect.y_min, rect.y_max]


def component_colour(index: int) -> tuple[float, float, float, float]:
    """The colour of mixture component ``index``, the same in every plot."""
    return to_rgba(_TAB10[index % len(_TAB10)])


def type_colour(position: int) -> tuple[float, float, float, float]:
    """The colour of the ``position``-th object type of a group."""
    return to_rgba(_TAB20[position % len(_TAB20)])


def as_placements(source: Placements | PlacementModel) -> Placements:
    """The query API over ``source``; a model is wrapped with the default vocabulary."""
    if isinstance(source, Placements):
        return source
    if isinstance(source, PlacementModel):
        return Placements(source)
    raise QueryError(f"expected a Placements or a PlacementModel, got {type(source).__name__}")


def group_title(key: GroupKey) -> str:
    """``kitchen / human / table / context``."""
    return " / ".join(key)


def ellipse_geometry(covariance: npt.ArrayLike, n_sigma: float) -> tuple[float, float, float]:
    """Width, height and angle (degrees) of the ``n_sigma`` Mahalanobis ellipse of a 2-D covariance.

    Parameters
    ----------
    covariance : array_like, shape (2, 2)
    n_sigma : float

    Returns
    -------
    width, height : float
        Full axis lengths, metres; width along the major axis.
    angle : float
        Counter-clockwise angle of the major axis from +x, degrees.
    """
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    values = np.clip(values, 0.0, None)
    major = vectors[:, 1]
    angle = math.degrees(math.atan2(float(major[1]), float(major[0])))
    return 2.0 * n_sigma * math.sqrt(values[1]), 2.0 * n_sigma * math.sqrt(values[0]), angle


def draw_component_ellipses(
    ax: Axes,
    object_type: str,
    index: int,
    mean: Sequence[float],
    covariance: npt.ArrayLike,
    colour: ColorType,
    *,
    sigmas: Sequence[int] = SIGMAS,
    label: str | None = None,
) -> list[Ellipse]:
    """Draw the ellipses of one component (1, 2 and 3 sigma by default), the inner ones bolder."""
    drawn = []
    for n in sigmas:
        width, height, angle = ellipse_geometry(covariance, n)
        patch = Ellipse(
            (float(mean[0]), float(mean[1])),
            width,
            height,
            angle=angle,
            fill=False,
            edgecolor=colour,
            linewidth=2.0 - 0.4 * n,
            linestyle="-" if n == 1 else ("--" if n == 2 else ":"),
            label=label if n == sigmas[0] else None,
        )
        patch.set_gid(f"ellipse:{object_type}:{index}:{n}sigma")
        ax.add_patch(patch)
        drawn.append(patch)
    return drawn


def draw_destinations(
    ax: Axes,
    object_type: str,
    params: CostmapParams,
    colour: ColorType,
    *,
    point_size: float,
    point_alpha: float,
    mean_size: float,
    **mean_style: Any,
) -> tuple[list[float], list[float]]:
    """Draw a fitted destination costmap: its training points (faint), its component means, their 2-sigma ellipses.

    Parameters
    ----------
    ax : Axes
    object_type : str
        The VR type, for the ellipses' gids.
    params : CostmapParams
        The item's destination costmap.
    colour : color
        One colour for everything drawn.
    point_size, point_alpha : float
        Marker size and opacity of the training points.
    mean_size : float
        Marker size of the component means.
    **mean_style
        Passed on to the scatter of the means (``marker``, ``linewidths``, ``label``).

    Returns
    -------
    xs, ys : list of float
        The coordinates of the training points, for :func:`set_limits`.
    """
    ax.scatter(params.points[:, 0], params.points[:, 1], s=point_size, color=colour, alpha=point_alpha, zorder=2)
    ax.scatter(
        params.means[:, 0],
        params.means[:, 1],
        s=mean_size,
        color=colour,
        edgecolors="black",
        zorder=5,
        **mean_style,
    )
    for j in range(params.n_components):
        draw_component_ellipses(ax, object_type, j, params.means[j], params.covariances[j], colour, sigmas=(2,))
    return params.points[:, 0].tolist(), params.points[:, 1].tolist()


def draw_table(ax: Axes, table: TableRect, labelled: bool = True) -> Rectangle:
    """The table outline, with its name in the top-left corner; ``labelled`` adds it to the legend."""
    rect = Rectangle(
        (table.x_min, table.y_min),
        table.x_max - table.x_min,
        table.y_max - table.y_min,
        fill=True,
        facecolor="#f3efe6",
        edgecolor="#5a4632",
        linewidth=1.5,
        zorder=0,
        label=f"table {table.name}" if labelled else None,
    )
    rect.set_gid("table")
    ax.add_patch(rect)
    ax.annotate(
        table.name,
        (table.x_min, table.y_max),
        xytext=(3, -3),
        textcoords="offset points",
        ha="left",
        va="top",
        fontsize=7,
        color="#5a4632",
    )
    return rect


def set_limits(ax: Axes, xs: Sequence[float], ys: Sequence[float], margin: float = 0.08) -> None:
    """Equal-aspect limits covering every given coordinate with ``margin`` metres to spare."""
    ax.set_xlim(min(xs) - margin, max(xs) + margin)
    ax.set_ylim(min(ys) - margin, max(ys) + margin)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m, map frame)")


def arrow_components(
    yaws: npt.ArrayLike, length: float = ARROW_LENGTH
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The (u, v) of arrows of ``length`` metres pointing along ``yaws`` (shape (n,) each)."""
    yaw = np.asarray(yaws, dtype=np.float64)
    return length * np.cos(yaw), length * np.sin(yaw)


def draw_yaw_arrows(
    ax: Axes,
    xs: npt.ArrayLike,
    ys: npt.ArrayLike,
    yaws: npt.ArrayLike,
    length: float = ARROW_LENGTH,
    **style: Any,
) -> Quiver:
    """One quiver of arrows ``length`` metres long from (``xs``, ``ys``) along ``yaws`` (shape (n,) each).

    The arrows are drawn to data scale, so their length is in metres whatever the view; ``style`` is passed on
    to :meth:`~matplotlib.axes.Axes.quiver` (``color``, ``width``, ``zorder``, ``label``...).
    """
    u, v = arrow_components(yaws, length)
    return ax.quiver(xs, ys, u, v, angles="xy", scale_units="xy", scale=1.0, **style)
