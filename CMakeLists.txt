# catkin build of costmap_learning: generates the service types of srv/*.srv with every message generator
# installed (genpy, genlisp, gencpp, ...), for planners and clients built in a catkin workspace (CRAM).
#
#   mkdir -p ~/ws/src && ln -s /path/to/costmap_learning ~/ws/src/ && cd ~/ws && catkin_make
#   source devel/setup.bash
#
# The Python package itself is not built by catkin: it is installed with pip (pyproject.toml). In the
# devel space, the top-level costmap_learning/__init__.py beside the generated costmap_learning/srv is
# not genpy's empty file but a relay (cmake/devel_relay.py.in) that adds this repository's
# src/costmap_learning to the package's __path__ and runs its __init__.py. So with the devel space on
# PYTHONPATH, `import costmap_learning` is still the whole package, and costmap_learning.srv is the
# catkin-generated module; without the devel space, costmap_learning.srv generates the same classes with
# genpy on first import. Both come from the same .srv files and have the same MD5 sums.
cmake_minimum_required(VERSION 3.7.2)
project(costmap_learning)

find_package(catkin REQUIRED COMPONENTS message_generation geometry_msgs)

add_service_files(
  DIRECTORY srv
  FILES GetCostmap.srv GetSymbolicLocation.srv GetCostmapGrid.srv AddDemonstrations.srv ModelInfo.srv
)

# Must precede generate_messages(): genpy writes an empty __init__.py there only when none exists.
set(COSTMAP_LEARNING_SOURCE_PACKAGE ${PROJECT_SOURCE_DIR}/src/${PROJECT_NAME})
configure_file(
  cmake/devel_relay.py.in
  ${CATKIN_DEVEL_PREFIX}/${genpy_INSTALL_DIR}/${PROJECT_NAME}/__init__.py
  @ONLY
)

generate_messages(DEPENDENCIES geometry_msgs)

catkin_package(CATKIN_DEPENDS message_runtime geometry_msgs)
