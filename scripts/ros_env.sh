# Sourced by the scripts: keep DDS discovery on this machine, give this run
# its own domain (unless the caller chose one) and its own log folder.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((RANDOM % 100 + 1))}
export ROS_LOG_DIR=${ROS_LOG_DIR:-$(mktemp -d -t pkm_control_ros_log.XXXXXX)}
