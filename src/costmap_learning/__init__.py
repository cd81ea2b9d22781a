"""costmap_learning: learn where a particular person puts things from VR demonstrations, and tell a robot.

Data flow, one subpackage per stage::

    demonstrations/  CSV in (loader, generator)  →  model/  fitted costmaps and relations (fit, save, cache)
    →  query/  symbolic locations and costmap answers  →  adapters/  CLI, ROS node  (and plots/)

The public API::

    from costmap_learning import load_or_fit, Placements
    model, _ = load_or_fit(None)              # the bundled data, fitted or from the cache
    answer = Placements(model).costmap("SPOON", placed=[("BOWL", -0.75, 1.06)])
"""

from costmap_learning._version import __version__
from costmap_learning.demonstrations import DEFAULT_DATA, LoadReport, load_demonstrations
from costmap_learning.errors import CostmapLearningError
from costmap_learning.model import PlacementModel, fit_from_file, load_model, load_or_fit, save_model
from costmap_learning.query import CostmapAnswer, Placements, Step, Vocabulary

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
