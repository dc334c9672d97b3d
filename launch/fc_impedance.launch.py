"""The whole graph of one scenario: simulator, trajectory and impedance controller (recorder, visualizer and
description on request), each node its own process, all reading one scenario file.

    ros2 launch fc_impedance fc_impedance.launch.py [config:=FILE] [mode:=hogan|force_cancel|adaptive]
        [timing:=lockstep|realtime] [record:=BAG_DIR] [visualize:=true] [engine:=NAME]

An empty argument keeps the scenario file's value. The overrides are node-qualified (``-p impedance_controller:mode:=
...``) because a plain ``-p`` does not beat a node's own section of the file. The launch ends when the simulator
does (the scenario's ``duration_s``, with ``exit_when_finished``); Ctrl-C stops every node (exit 0).

``engine`` is passed to the simulator as its parameter ``engine``; a simulator that does not declare that parameter
ignores it (rclpy drops overrides of undeclared parameters), so only the empty default has an effect there.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from fc_impedance.core.laws import MODES
from fc_impedance.core.parameters import load_parameter_file

PACKAGE = 'fc_impedance'
TIMINGS = ('lockstep', 'realtime')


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
             node('impedance_controller')]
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
        OpaqueFunction(function=_nodes),
    ])
