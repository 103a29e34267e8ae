"""Test isolation: every pytest run gets its own ROS domain and log folder.

Set here, before any test imports rclpy, so that in-process nodes and the
node processes the tests start (they inherit the environment) share one
domain that no other run on the machine uses.  .ci/run sets the same
variables; an explicit ROS_DOMAIN_ID from the caller is kept.
"""

import os
import random
import sys
import tempfile

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if not os.environ.get('ROS_DOMAIN_ID'):
    # Fast DDS derives ports from the domain id; 1..100 stays clear of
    # the default domain 0 and of the ephemeral port range.
    os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))
if not os.environ.get('ROS_LOG_DIR'):
    os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='pkm_control_ros_log_')

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
