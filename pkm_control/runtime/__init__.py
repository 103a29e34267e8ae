"""What runs every control cycle, without ROS: the trajectory follower and the simulated drives."""
