"""Launch the node set on a full ROS 2 install, as pkm-bringup does.

``ros2 launch pkm_control pkm_control.launch.py architecture:=orthoglide``

The three nodes with config/common.yaml and the machine's parameter file, in
one namespace.  Keep it a thin mirror of pkm_control/tools/bringup.py
(NODES, the parameter files).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ('sim_axes_node', 'trajectory_node', 'ik_node')


def nodes(context):
    architecture = LaunchConfiguration('architecture').perform(context)
    params_file = LaunchConfiguration('params_file').perform(context)
    # As pkm-bringup: the family's common file, then the machine's (the
    # preset's, with its architecture said again, or the user's own).
    config = os.path.join(get_package_share_directory('pkm_control'), 'config')
    parameters = [os.path.join(config, 'common.yaml'), params_file]
    if not params_file:
        parameters[1:] = [os.path.join(config, f'{architecture}.yaml'),
                          {'architecture': architecture}]
    namespace = LaunchConfiguration('namespace').perform(context)
    actions = []
    for name in NODES:
        condition = UnlessCondition(LaunchConfiguration('no_sim')) \
            if name == 'sim_axes_node' else None
        actions.append(Node(package='pkm_control', executable=name, name=name,
                            namespace=namespace, output='screen', condition=condition,
                            parameters=parameters))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('architecture', default_value='orthoglide',
                              description='biglide1, biglide2 or orthoglide'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='parameter file (default config/<architecture>.yaml)'),
        DeclareLaunchArgument('namespace', default_value=''),
        DeclareLaunchArgument('no_sim', default_value='false',
                              description='true when real drives publish joint_states'),
        OpaqueFunction(function=nodes),
    ])
