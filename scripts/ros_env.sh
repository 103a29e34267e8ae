# Sourced by the scripts: keep DDS discovery on this machine, give this run
# its own domain (unless the caller chose one) and its own log folder.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
# Fast DDS (the RMW here) finds processes started together in about a
# second instead of three or four (config/fastdds_discovery.xml says why).
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/config/fastdds_discovery.xml}
# A random id alone collides when several runs share the host; an exclusive
# flock per id, held on fd 9 by this shell and what it execs, does not
# (the pytest plugin claims ids in the same files).
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  for _ in $(seq 300); do
    _pkm_domain=$((RANDOM % 100 + 1))
    if command -v flock >/dev/null; then
      exec 9>"${TMPDIR:-/tmp}/pkm_control_domain_$_pkm_domain.lock"
      flock -n 9 || continue
    fi
    export ROS_DOMAIN_ID=$_pkm_domain
    break
  done
  export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((RANDOM % 100 + 1))}
  unset _pkm_domain
fi
export ROS_LOG_DIR=${ROS_LOG_DIR:-$(mktemp -d -t pkm_control_ros_log.XXXXXX)}
