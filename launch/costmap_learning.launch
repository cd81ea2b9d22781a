<!--
  Starts the costmap_learning node, which serves get_costmap, get_symbolic_location and
  get_costmap_grid in the namespace it is launched in.

    roslaunch costmap_learning costmap_learning.launch
    roslaunch costmap_learning costmap_learning.launch data:=/path/to/demonstrations.csv
    roslaunch costmap_learning costmap_learning.launch model:=/path/to/fitted.model.json equal_weights:=true

  An empty data and model fit the bundled demonstrations; an empty minimum_sample_size or config keeps the
  package defaults. `costmap-learning ros -h` lists every private parameter. nodes/costmap_learning_node re-executes itself with the repository's .venv Python when
  there is one (or with $COSTMAP_LEARNING_PYTHON); launch_prefix is passed to roslaunch for anything else,
  e.g. launch_prefix:="/opt/venv/bin/python".
-->
<launch>
  <arg name="data" default="" doc="demonstration CSV; empty: the bundled data"/>
  <arg name="model" default="" doc="a saved model to serve instead of fitting data"/>
  <arg name="config" default="" doc="fit configuration file (TOML); empty: defaults"/>
  <arg name="minimum_sample_size" default="" doc="rows an object type needs; empty: the config's (10)"/>
  <arg name="equal_weights" default="false" doc="answer with equal component weights"/>
  <arg name="publish_grid" default="true" doc="publish the last answer on ~costmap_grid and ~samples"/>
  <arg name="lenient_names" default="false" doc="unknown names at one-member levels fall back to that member"/>
  <arg name="max_grid_cells" default="1000000" doc="most cells per get_costmap_grid reply"/>
  <arg name="frame_id" default="map" doc="frame of the published grid and markers"/>
  <arg name="node_name" default="costmap_learning_node"/>
  <arg name="ns" default="/" doc="namespace of the node and its services; CRAM expects /"/>
  <arg name="output" default="screen"/>
  <arg name="launch_prefix" default=""/>

  <group ns="$(arg ns)">
    <node pkg="costmap_learning" type="costmap_learning_node" name="$(arg node_name)"
          output="$(arg output)" launch-prefix="$(arg launch_prefix)" required="true">
      <param name="data" type="str" value="$(arg data)"/>
      <param name="model" type="str" value="$(arg model)"/>
      <param name="config" type="str" value="$(arg config)"/>
      <param name="minimum_sample_size" type="str" value="$(arg minimum_sample_size)"/>
      <param name="equal_weights" type="bool" value="$(arg equal_weights)"/>
      <param name="publish_grid" type="bool" value="$(arg publish_grid)"/>
      <param name="lenient_names" type="bool" value="$(arg lenient_names)"/>
      <param name="max_grid_cells" type="int" value="$(arg max_grid_cells)"/>
      <param name="frame_id" type="str" value="$(arg frame_id)"/>
    </node>
  </group>
</launch>
