"""costmap_learning: learn where a particular person puts things from VR demonstrations, and tell a robot.

Data flow, one subpackage per stage::

    demonstrations/  CSV in (loader, generator)  →  model/  fitted costmaps and relations (fit, save, cache)
    →  query/  symbolic locations and costmap answers  →  adapters/  CLI, ROS node  (and plots/)

The public API::

    from costmap_learning import load_or_fit, Placements
    model, _ = load_or_fit(None)              # the bundled data, fitted or from the cache
    answer = Placements(model).costmap("SPOON", placed=[("BOWL", -0.75, 1.06)])

The names below are imported on first use, so ``import costmap_learning.srv`` (what ``rosservice`` and
``rossrv`` do, possibly under a Python that lacks numpy) needs only genpy.
"""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING, Any

from costmap_learning._version import __version__

if TYPE_CHECKING:
    from costmap_learning.demonstrations import DEFAULT_DATA, LoadReport, load_demonstrations
    from costmap_learning.errors import CostmapLearningError
    from costmap_learning.model import PlacementModel, fit_from_file, load_model, load_or_fit, save_model
    from costmap_learning.query import CostmapAnswer, Placements, Step, Vocabulary

_EXPORTS = {
    "DEFAULT_DATA": "costmap_learning.demonstrations",
    "LoadReport": "costmap_learning.demonstrations",
    "load_demonstrations": "costmap_learning.demonstrations",
    "CostmapLearningError": "costmap_learning.errors",
    "PlacementModel": "costmap_learning.model",
    "fit_from_file": "costmap_learning.model",
    "load_model": "costmap_learning.model",
    "load_or_fit": "costmap_learning.model",
    "save_model": "costmap_learning.model",
    "CostmapAnswer": "costmap_learning.query",
    "Placements": "costmap_learning.query",
    "Step": "costmap_learning.query",
    "Vocabulary": "costmap_learning.query",
}

__all__ = [
    "DEFAULT_DATA",
    "CostmapAnswer",
    "CostmapLearningError",
    "LoadReport",
    "PlacementModel",
    "Placements",
    "Step",
    "Vocabulary",
    "__version__",
    "fit_from_file",
    "load_demonstrations",
    "load_model",
    "load_or_fit",
    "save_model",
]


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'costmap_learning' has no attribute {name!r}")
    try:
        module = importlib.import_module(_EXPORTS[name])
    except ImportError as error:
        missing = error.name or ""
        if missing.partition(".")[0] == __name__:
            raise
        # AttributeError, not ImportError: `from costmap_learning import srv` probes attributes first.
        raise AttributeError(
            f"module 'costmap_learning' has no attribute {name!r}: {sys.executable} cannot import {missing!r} "
            f"({error}), which costmap_learning needs; only costmap_learning.srv works under it. Use the "
            "Python costmap_learning was installed for, e.g. the repository's .venv/bin/python"
        ) from error
    value = getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
