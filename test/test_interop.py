"""Interop with a real ROS 2 system: ros2_control's QoS, a shared /joint_states, explicit episodes, the
standard QoS override parameters, and the mid-run switch to hogan with a volatile wrench subscription.

ros2_control's endpoints, exactly as they are created upstream: joint_state_broadcaster and
force_torque_sensor_broadcaster publish with ``rclcpp::SystemDefaultsQoS()`` (reliable, volatile, keep last 10);
JointGroupEffortController (forward_command_controller) subscribes its commands with ``rclcpp::SystemDefaultsQoS()``.
"""

import math

import numpy as np
import pytest
from conftest import CONFIG, DEADLINE_S
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.nodes import COMMAND_TOPIC, JOINT_STATES_TOPIC, REFERENCE_TOPIC, WRENCH_TOPIC
from fc_impedance.nodes.controller_node import ImpedanceControllerNode
from fc_impedance.nodes.wire import ReferenceCodec
from fc_impedance.tools.bringup import Graph
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

#: rclcpp::SystemDefaultsQoS() as the RMW resolves it for Fast DDS: reliable, volatile, keep last 10.
ROS2_CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)


def offline(name, duration):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    scenario.simulator['duration_s'] = duration
    return run_scenario(scenario)


class Ros2ControlArm(Node):
    """The far side of a real arm: joint_state_broadcaster (with a gripper's joints in the same message),
    force_torque_sensor_broadcaster and the JointGroupEffortController's command subscription, ros2_control's QoS."""

    def __init__(self, context):
        super().__init__('ros2_control_arm', context=context)
        self.states = self.create_publisher(JointState, JOINT_STATES_TOPIC, ROS2_CONTROL_QOS)
        self.wrenches = self.create_publisher(WrenchStamped, WRENCH_TOPIC, ROS2_CONTROL_QOS)
        self.references = self.create_publisher(MultiDOFJointTrajectory, REFERENCE_TOPIC, ROS2_CONTROL_QOS)
        self.commands = []
        self.command_subscription = self.create_subscription(
            Float64MultiArray, COMMAND_TOPIC, lambda msg: self.commands.append(tuple(msg.data)), ROS2_CONTROL_QOS)
        self._reference = ReferenceCodec('base_link')

    def matched(self):
        return (self.states.get_subscription_count() >= 1 and self.wrenches.get_subscription_count() >= 1
                and self.references.get_subscription_count() >= 1
                and self.command_subscription.get_publisher_count() >= 1)

    def publish(self, ns, names=('gripper_left', 'joint2', 'gripper_right', 'joint1'), force=30.0):
        stamp = divmod(ns, 1_000_000_000)
        self.references.publish(self._reference.write(ns, (0.8, 0.8, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3,
                                                      (0.0,) * 3))
        wrench = WrenchStamped()
        wrench.header.stamp.sec, wrench.header.stamp.nanosec = stamp
        wrench.header.frame_id = 'base_link'  # the frame of the plane of the paper's arm
        wrench.wrench.force.x = force
        self.wrenches.publish(wrench)
        positions = {'joint1': 0.0022, 'joint2': 1.5019, 'gripper_left': 0.01, 'gripper_right': 0.01}
        state = JointState(name=list(names), position=[positions[n] for n in names], velocity=[0.0] * len(names),
                           effort=[0.0] * len(names))
        state.header.stamp.sec, state.header.stamp.nanosec = stamp
        self.states.publish(state)


def test_hogan_works_against_ros2_control_qos_on_a_shared_joint_states(ros_nodes):
    """Off sim time, as on a real arm: every endpoint matches ros2_control's, and hogan uses the measured force."""
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('mode', value='hogan'), Parameter('latency.check', value=False)]))
    arm = ros_nodes.add(Ros2ControlArm(ros_nodes.context))
    assert ros_nodes.spin_until(arm.matched), 'a ros2_control endpoint did not match the controller'
    forces = (0.0, 40.0)
    for index, force in enumerate(forces):
        arm.publish((index + 1) * 1_000_000, force=force)
        assert ros_nodes.spin_until(lambda n=index + 1: len(arm.commands) >= n)
    arm.publish(3_000_000, names=('gripper_left', 'gripper_right'))  # another broadcaster's joints: ignored
    arm.publish(4_000_000, names=('joint1', 'gripper_left'))          # only one of ours: rejected, reported
    assert ros_nodes.spin_until(lambda: controller.core.rejections['partial'] == 1)
    assert controller.core.foreign_states == 1 and len(arm.commands) == 2 and controller.core.steps == 2
    assert not controller.core.wrench_fallback and controller.core.active_mode == 'hogan'
    # The measured force entered the law: the same state with 40 N more on the wall commands a different torque.
    assert arm.commands[0] != arm.commands[1]
    assert all(math.isfinite(value) for command in arm.commands for value in command)
    print(f'\n[interop] ros2_control QoS: commands {arm.commands}, foreign states ignored '
          f'{controller.core.foreign_states}, partial rejected {controller.core.rejections["partial"]}')


def test_a_foreign_zero_stamp_state_mid_run_neither_resets_the_laws_nor_stalls_lockstep():
    duration = 0.6
    with Graph(CONFIG / 'case2_adaptive.yaml', duration=duration) as graph:
        node = Node('foreign_tool', context=graph.context)
        graph.add_node(node)
        foreign = node.create_publisher(JointState, JOINT_STATES_TOPIC, ROS2_CONTROL_QOS)
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.k >= 300, DEADLINE_S)
        assert graph.spin_until(lambda: foreign.get_subscription_count() >= 1, DEADLINE_S)
        weights = graph.controller.core.weights
        # What several tools publish: a state stamped 0 with our joints, and one of other joints.
        foreign.publish(JointState(name=['joint1', 'joint2'], position=[0.0, 0.0], velocity=[0.0, 0.0]))
        foreign.publish(JointState(name=['finger'], position=[0.0], velocity=[0.0]))
        assert graph.spin_until(lambda: graph.controller.core.rejections['stamp_back'] >= 1, DEADLINE_S)
        assert graph.spin_until(lambda: graph.controller.core.foreign_states >= 1, DEADLINE_S)
        assert graph.controller.core.episodes == 1
        assert np.abs(graph.controller.core.weights - weights).max() > 0.0 or graph.simulator.done  # still adapting
        graph.run(timeout_sec=120)
        series = graph.time_series()
        controller = graph.controller
    assert controller.core.episodes == 1 and controller.core.steps == round(duration * 1000)
    assert '/impedance_controller/reset' in controller.core.last_rejection
    # Nothing of the foreign messages entered the loop: the torques are the offline runner's, bit for bit.
    np.testing.assert_array_equal(series.torque, offline('case2_adaptive', duration).torque)


def test_a_switch_to_hogan_mid_run_takes_effect_at_the_first_step_whose_wrench_arrived():
    duration = 0.8
    with Graph(CONFIG / 'case1_force_cancel.yaml', duration=duration) as graph:
        node = Node('test_switcher', context=graph.context)
        graph.add_node(node)
        client = AsyncParameterClient(node, 'impedance_controller')
        assert client.wait_for_services(timeout_sec=DEADLINE_S)
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.k >= 200, DEADLINE_S)
        future = client.set_parameters([Parameter('mode', value='hogan')])
        assert graph.spin_until(future.done, DEADLINE_S)
        assert future.result().results[0].successful
        asked_at = graph.simulator.k
        graph.run(timeout_sec=120)
        controller = graph.controller
        series = graph.time_series()
    switched = controller.core.mode_switch_ns
    print(f'\n[interop] switch to hogan asked at step {asked_at}, in effect from step '
          f'{None if switched is None else round(switched / 1e6)}')
    assert controller.mode == controller.core.active_mode == 'hogan' and not controller.core.pending_mode
    assert switched is not None and switched >= asked_at * 1_000_000
    assert controller.core.wrench_fallbacks == 0  # the volatile subscription got every wrench from its first on
    # Free space (first contact at 1.35 s): hogan and force-cancel command the same torques.
    np.testing.assert_array_equal(series.torque, offline('case1_force_cancel', duration).torque)


def test_qos_of_every_stream_is_overridable_with_the_standard_parameters(ros_nodes):
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('qos_overrides./wall/wrench.subscription.reliability', value='best_effort'),
        Parameter('qos_overrides./wall/wrench.subscription.depth', value=5),
        Parameter('qos_overrides./effort_controller/commands.publisher.depth', value=10)]))
    infos = {info.node_name: info for info in controller.get_subscriptions_info_by_topic(WRENCH_TOPIC)}
    qos = infos['impedance_controller'].qos_profile
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT  # the graph does not carry the depth: see the parameter
    assert qos.durability == DurabilityPolicy.VOLATILE  # the default: matches any reliable or volatile publisher
    assert controller.get_parameter('qos_overrides./wall/wrench.subscription.depth').value == 5
    assert controller.get_parameter('qos_overrides./effort_controller/commands.publisher.depth').value == 10
    (publisher,) = controller.get_publishers_info_by_topic(COMMAND_TOPIC)
    assert publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert controller.get_parameter('qos_overrides./joint_states.subscription.durability').value == 'volatile'


def test_a_bad_qos_override_is_refused_in_one_line(ros_context):
    with pytest.raises(ConfigurationError) as error:
        ImpedanceControllerNode(context=ros_context, parameter_overrides=[
            Parameter('qos_overrides./joint_states.subscription.reliability', value='sometimes')])
    message = str(error.value)
    assert '\n' not in message and 'qos_overrides./joint_states.subscription' in message and 'sometimes' in message
