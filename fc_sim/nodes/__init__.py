"""ROS 2 nodes of the plant side: the simulator (fc_sim.nodes.simulator_node)."""
