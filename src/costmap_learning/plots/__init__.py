"""Pictures of what was learned and of what a planner is told (matplotlib, Agg canvas, no display needed).

Every function returns a :class:`matplotlib.figure.Figure`; save it with ``fig.savefig("x.png")``.

- :func:`plot_costmap`: one costmap answer, with training points, sigma ellipses, placed objects, samples;
- :func:`plot_overlay`: two object types' destination costmaps on one table;
- :func:`plot_orientations`: per component, the observed yaws and the fitted wrapped-normal density;
- :func:`plot_silhouette`: the silhouette score per k and the chosen k;
- :func:`plot_relations`: arrows from each component of one type to its related component of another;
- :func:`plot_table`: every type's destination components of a group;
- :func:`plot_demo`: the table :func:`~costmap_learning.query.table_setting.set_table` sets.

The submodules import matplotlib, which takes a while; this package imports them on first use, so the
command line starts fast when no plot is asked for.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from costmap_learning.plots.costmaps import plot_costmap, plot_overlay
    from costmap_learning.plots.demo import plot_demo, plot_setting
    from costmap_learning.plots.learned import plot_orientations, plot_relations, plot_silhouette, plot_table

__all__ = [
    "plot_costmap",
    "plot_demo",
    "plot_orientations",
    "plot_overlay",
    "plot_relations",
    "plot_setting",
    "plot_silhouette",
    "plot_table",
]

_HOME = {
    "plot_costmap": "costmaps",
    "plot_overlay": "costmaps",
    "plot_demo": "demo",
    "plot_setting": "demo",
    "plot_orientations": "learned",
    "plot_relations": "learned",
    "plot_silhouette": "learned",
    "plot_table": "learned",
}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)
