"""ROS 1 adapter: the node that serves CRAM's ``get_costmap`` and ``get_symbolic_location`` (SPEC 5.1).

One module per job:

- :mod:`.parameters`: every private parameter with its default, validated once (no rospy);
- :mod:`.arguments`: the ``costmap-learning ros`` command line, flags and ROS arguments (no rospy);
- :mod:`.services`: the service handlers and message translation, the only importer of the generated
  service types (:mod:`costmap_learning.srv`);
- :mod:`.publishing`: the cost grid and sampled poses published for rviz;
- :mod:`.master_watch`: registering again after a restart of the ROS master;
- :mod:`.node`: wires them together and spins.

Importing this package imports neither rospy nor the service types.
"""

__all__: list[str] = []
