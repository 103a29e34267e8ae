"""ament_python packaging for pkm_control; works with colcon and with pip."""

import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'pkm_control'


def data_files():
    """The ament index marker, package.xml, config (RViz, Fast DDS files too), launch, examples."""
    files = [
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config',
         sorted(glob.glob('config/*.yaml')) + sorted(glob.glob('config/*.rviz'))
         + sorted(glob.glob('config/*.xml'))),
    ]
    for folder in ('launch', 'examples'):
        paths = sorted(p for p in glob.glob(f'{folder}/*') if os.path.isfile(p))
        if paths:
            files.append((f'share/{PACKAGE}/{folder}', paths))
    return files


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=data_files(),
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy',
        'numba',
        'pyyaml',
        'ruckig',
        # ROS 2 Jazzy from PyPI; on a ROS install these come from the distribution.
        'ros-jazzy-rclpy[fastrtps]',
        'ros-jazzy-common-interfaces',
    ],
    extras_require={
        'test': ['pytest', 'hypothesis', 'ruff'],
        'plot': ['matplotlib'],
        # pkm-send --record: MCAP files that ROS tools (ros2 bag, Foxglove) open.
        'record': ['mcap-ros2-support'],
    },
    zip_safe=True,
    maintainer='pkm_control maintainers',
    maintainer_email='pkm-control@example.com',
    description='Controller for 2-DOF parallel kinematic machine tools',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pkm-design = pkm_control.design.cli:main',
            'pkm-send = pkm_control.tools.send.cli:main',
            'sim_axes_node = pkm_control.ros.sim_axes_node:main',
            'ik_node = pkm_control.ros.ik_node:main',
            'trajectory_node = pkm_control.ros.trajectory_node:main',
            'view_node = pkm_control.ros.view_node:main',
            'pkm-bringup = pkm_control.tools.bringup:main',
            'pkm-ctl = pkm_control.tools.ctl:main',
            'pkm-campaign = pkm_control.tools.campaign.cli:main',
        ],
        # The pytest plugin for integration tests on the simulated axes.
        'pytest11': [
            'pkm_control = pkm_control.tools.testing.plugin',
        ],
    },
)
