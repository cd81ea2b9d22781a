"""Result out: thin adapters that translate between a transport and the core (CLI, ROS node)."""
