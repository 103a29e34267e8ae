"""pkm_control: a ROS 2 controller for 2-DOF parallel kinematic machine tools."""
