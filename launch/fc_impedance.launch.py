"""The whole graph of one scenario: simulator, trajectory and impedance controller (recorder, visualizer and
description on request), each node its own process, all reading one scenario file.

    ros2 launch fc_impedance fc_impedance.launch.py [config:=FILE] [mode:=hogan|force_cancel|adaptive]
        [timing:=lockstep|realtime] [record:=BAG_DIR] [visualize:=true] [engine:=NAME]
        [respawn:=true] [respawn_delay:=SECONDS]

An empty argument keeps the scenario file's value. The overrides are node-qualified (``-p impedance_controller:mode:=
...``) because a plain ``-p`` does not beat a node's own section of the file. The launch ends when the simulator
does (the scenario's ``duration_s``, with ``exit_when_finished``); Ctrl-C stops every node (exit 0).

``respawn``: launch starts the controller again whenever its process ends while launch is not shutting down (a
crash, kill -9, but also an exit of its own, such as exit 2 on a bad parameter, which then repeats),
``respawn_delay`` seconds later (default 0: at once). A lockstep simulator waits for the new process: it re-sends
the pending step until one answers, up to its ``lockstep_timeout_s``, whose default covers a respawned Python
controller on a loaded machine. The new process's laws start from their initial state at the pending step.

``engine`` is passed to the simulator as its parameter ``engine``; a simulator that does not declare that parameter
ignores it (rclpy drops overrides of undeclared parameters), so only the empty default has an effect there.
"""

import math

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.laws import MODES
from fc_impedance.core.parameters import load_parameter_file

PACKAGE = 'fc_impedance'
TIMINGS = ('lockstep', 'realtime')


def _seconds(name: str, text: str) -> float:
    """A launch argument that is a number of seconds >= 0 (empty: 0), or one line naming it."""
    try:
        value = float(text or 0.0)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0.0:
        raise ConfigurationError(f'launch argument {name} must be a number of seconds >= 0, got {text!r}')
    return value


def _nodes(context):
    """The nodes for the arguments as given (evaluated here so that empty arguments can mean 'the file's value')."""
    def argument(name):
        return LaunchConfiguration(name).perform(context).strip()

    config = argument('config')
    load_parameter_file(config)  # a missing or malformed file: one line from launch, before any node starts
    overrides = {'impedance_controller': {'mode': argument('mode')},
                 'simulator': {'timing': argument('timing'), 'engine': argument('engine')},
                 'recorder': {'output': argument('record')}}

    def node(executable, name=None, **kwargs):
        ros_arguments = ['--params-file', config]
        for parameter, value in overrides.get(name or executable, {}).items():
            if value:
                ros_arguments += ['-p', f'{name or executable}:{parameter}:={value}']
        return Node(package=PACKAGE, executable=executable, output='screen', ros_arguments=ros_arguments, **kwargs)

    nodes = [node('simulator', on_exit=Shutdown(reason='the simulator ended')),
             node('trajectory'),
             node('impedance_controller', respawn=argument('respawn') == 'true',
                  respawn_delay=_seconds('respawn_delay', argument('respawn_delay')))]
    if argument('record'):
        nodes.append(node('recorder'))
    if argument('visualize') == 'true':
        nodes += [node('visualizer'), node('description')]
    return nodes


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'case1_force_cancel.yaml']),
            description='scenario parameter file (one section per node)'),
        DeclareLaunchArgument('mode', default_value='', choices=['', *MODES],
                              description="the controller's law; empty: the scenario's"),
        DeclareLaunchArgument('timing', default_value='', choices=['', *TIMINGS],
                              description="the simulator's timing; empty: the scenario's"),
        DeclareLaunchArgument('record', default_value='',
                              description='bag directory to record into (the recorder node); empty: no recording'),
        DeclareLaunchArgument('visualize', default_value='false', choices=['true', 'false'],
                              description='also run the visualizer (RViz markers) and description nodes'),
        DeclareLaunchArgument('engine', default_value='',
                              description="the simulator's plant engine (its parameter engine); empty: the "
                                          "scenario's"),
        DeclareLaunchArgument('respawn', default_value='false', choices=['true', 'false'],
                              description='start the controller again whenever its process ends (not when '
                                          'launch stops it)'),
        DeclareLaunchArgument('respawn_delay', default_value='0.0',
                              description='seconds between the death of the controller and its respawn'),
        OpaqueFunction(function=_nodes),
    ])
