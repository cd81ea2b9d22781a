"""Text labels placed beside the points they name so that no two overlap and none leaves its axes.

Labels are placed greedily in display space after the figure's layout has been computed: each label tries
positions on rings of growing radius around its anchor and takes the first whose box stays inside the axes
and clear of the labels placed before it and of the obstacles (the markers of every anchor, by default).
A label set away from its anchor gets a thin leader line. Offsets are stored in points, so the result holds
at any dpi.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.text import Annotation, Text
from matplotlib.transforms import Bbox

__all__ = ["RINGS", "place_labels", "text_box"]

RINGS = (3.0, 7.0, 12.0, 18.0, 26.0, 36.0, 50.0, 70.0)
"""Gaps between an anchor and its label's box that are tried in turn, points."""

_DIRECTIONS = 16
_LEADER_FROM = 10.0
"""Labels set further than this from their anchor (points) get a leader line."""


def text_box(text: Text, renderer: Any) -> Bbox:
    """The window extent of the text itself, without an annotation's leader line."""
    return Text.get_window_extent(text, renderer)


def _overlap(a: Bbox, b: Bbox) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w * h if w > 0 and h > 0 else 0.0


def _inside(box: Bbox, frame: Bbox, pad: float) -> bool:
    x0, y0, x1, y1 = (float(v) for v in box.extents)
    return bool(x0 >= frame.x0 + pad and x1 <= frame.x1 - pad and y0 >= frame.y0 + pad and y1 <= frame.y1 - pad)


def place_labels(
    ax: Axes,
    anchors: Sequence[tuple[float, float]],
    texts: Sequence[str],
    *,
    marker_radius: float = 4.0,
    obstacles: Sequence[tuple[float, float]] = (),
    gids: Sequence[str] | None = None,
    backing: bool = True,
    **style: Any,
) -> list[Annotation]:
    """Annotate each anchor with its text where it overlaps no other label, no marker and stays in ``ax``.

    Parameters
    ----------
    ax : Axes
        Its limits must be final; the figure's layout is computed here (a draw without rendering).
    anchors : sequence of (x, y)
        Data coordinates of the points the labels name.
    texts : sequence of str
        One label per anchor.
    marker_radius : float
        Radius, points, kept clear around every anchor and obstacle.
    obstacles : sequence of (x, y)
        Further data points no label may cover (e.g. arrow tips).
    gids : sequence of str, optional
        A gid per label.
    backing : bool
        Draw each label on a translucent white box, so it reads over a heat map; the box is kept clear too.
    **style
        Passed on to :meth:`~matplotlib.axes.Axes.annotate` (``fontsize``, ``color``, ``zorder``...).

    Returns
    -------
    list of Annotation
        In the order of ``anchors``. Where no clear place exists, the one with the least overlap is used.
    """
    fig = ax.get_figure(root=True)
    if fig is None or not anchors:
        return []
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    px_per_pt = fig.dpi / 72.0
    frame = ax.get_window_extent(renderer)
    points = ax.transData.transform(np.asarray(anchors, dtype=np.float64).reshape(-1, 2))
    blocked = [*points]
    if obstacles:
        blocked += [*ax.transData.transform(np.asarray(obstacles, dtype=np.float64).reshape(-1, 2))]
    r = marker_radius * px_per_pt
    taken: list[Bbox] = [Bbox.from_extents(x - r, y - r, x + r, y + r) for x, y in blocked]
    pad = 2.0 * px_per_pt if backing else 0.0
    if backing:
        style.setdefault(
            "bbox", {"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.75, "edgecolor": "none"}
        )
    angles = [math.pi / 4 + 2.0 * math.pi * i / _DIRECTIONS for i in range(_DIRECTIONS)]
    placed = []
    for n, ((ax_x, ax_y), text) in enumerate(zip(points, texts, strict=True)):
        probe = ax.annotate(text, (0.0, 0.0), xycoords="figure pixels", ha="center", va="center", **style)
        size = text_box(probe, renderer)
        probe.remove()
        half_w, half_h = size.width / 2.0 + pad, size.height / 2.0 + pad
        best: tuple[float, float, float, float] | None = None  # overlap, gap, dx, dy (pixels)
        for gap in RINGS:
            g = gap * px_per_pt
            for a in angles:
                c, s = math.cos(a), math.sin(a)
                dx = c * (g + half_w + r) if abs(c) > 1e-9 else 0.0
                dy = s * (g + half_h + r) if abs(s) > 1e-9 else 0.0
                box = Bbox.from_extents(ax_x + dx - half_w, ax_y + dy - half_h, ax_x + dx + half_w, ax_y + dy + half_h)
                if not _inside(box, frame, 2.0):
                    continue
                cost = sum(_overlap(box, t) for t in taken)
                if best is None or cost < best[0]:
                    best = (cost, gap, dx, dy)
                if cost == 0.0:
                    break
            if best is not None and best[0] == 0.0:
                break
        if best is None:  # the axes is smaller than the label: keep it on its anchor
            best = (0.0, 0.0, 0.0, 0.0)
        _, gap, dx, dy = best
        arrow = {"arrowstyle": "-", "color": "#555555", "linewidth": 0.5, "shrinkA": 0.0, "shrinkB": r / px_per_pt}
        ann = ax.annotate(
            text,
            (float(anchors[n][0]), float(anchors[n][1])),
            xycoords="data",
            xytext=(dx / px_per_pt, dy / px_per_pt),
            textcoords="offset points",
            ha="center",
            va="center",
            arrowprops=arrow if gap >= _LEADER_FROM else None,
            **style,
        )
        if gids is not None:
            ann.set_gid(gids[n])
        taken.append(Bbox.from_extents(ax_x + dx - half_w, ax_y + dy - half_h, ax_x + dx + half_w, ax_y + dy + half_h))
        placed.append(ann)
    return placed
