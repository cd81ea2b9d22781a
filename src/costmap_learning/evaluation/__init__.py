"""How good the answers are: held-out scores of each fit method (``costmap-learning evaluate``, issue 10).

It sits after :mod:`costmap_learning.query` in the data flow: it loads nothing itself, fits with
:mod:`costmap_learning.model` and asks with :mod:`costmap_learning.query`, like a planner would. The metrics
are defined in the README's "Quality" section and in :mod:`costmap_learning.evaluation.protocol`.
"""

from costmap_learning.evaluation.metrics import LogLikelihoodSummary, NextObjectSummary
from costmap_learning.evaluation.protocol import DEFAULT_METHODS, NEARBY_RADIUS, evaluate, known_methods
from costmap_learning.evaluation.report import EvaluationReport, MethodScores

__all__ = [
    "DEFAULT_METHODS",
    "NEARBY_RADIUS",
    "EvaluationReport",
    "LogLikelihoodSummary",
    "MethodScores",
    "NextObjectSummary",
    "evaluate",
    "known_methods",
]
