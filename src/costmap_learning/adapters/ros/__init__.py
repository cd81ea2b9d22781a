"""ROS 1 adapter: the node that serves CRAM's ``get_costmap`` and ``get_symbolic_location`` (SPEC 5.1).

This package is the only place that imports rospy and the generated service types
(:mod:`costmap_learning.srv`). Importing it does neither; :mod:`costmap_learning.adapters.ros.node` does.
"""

__all__: list[str] = []
