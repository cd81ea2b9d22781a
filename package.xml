<?xml version="1.0"?>
<!--
  ROS 1 manifest, so that rospack and roslaunch find this repository as the package
  costmap_learning when its root is on ROS_PACKAGE_PATH:

    export ROS_PACKAGE_PATH=/path/to/costmap_learning:$ROS_PACKAGE_PATH
    roslaunch costmap_learning costmap_learning.launch

  The Python package itself is built and installed with pip (pyproject.toml); the service classes of
  src/costmap_learning/srv/*.srv are generated with genpy on first import, so Python users need no catkin
  build. Lisp and C++ clients (CRAM) build the package in a catkin workspace, which generates the service
  types with every installed generator (CMakeLists.txt):

    mkdir -p ~/ws/src && ln -s /path/to/costmap_learning ~/ws/src/ && cd ~/ws && catkin_make
    source devel/setup.bash
    rosrun costmap_learning costmap_learning_node
-->
<package format="2">
  <name>costmap_learning</name>
  <version>0.1.0</version>
  <description>
    Learns where a person puts things on a table from VR demonstrations and serves placement costmaps and
    symbolic locations to a robot planner (CRAM) through the get_costmap and get_symbolic_location services.
  </description>
  <maintainer email="maintainers@users.noreply.costmaplearning.example">costmap_learning maintainers</maintainer>
  <license>BSD-2-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>

  <build_depend>message_generation</build_depend>
  <exec_depend>message_runtime</exec_depend>

  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosservice</exec_depend>
  <exec_depend>python3-genpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
</package>
