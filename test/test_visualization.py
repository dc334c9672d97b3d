"""RViz side: the marker scene (pure), the visualizer node (publishes a MarkerArray from a JointState and wrenches),
the description node (/robot_description latched, equal to the file) and the RViz layout."""

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from fc_impedance.analysis import markers as scene
from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.reference import CircleReference
from fc_impedance.core.urdf_model import plane_to_world

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / 'urdf' / 'two_link_arm.urdf'
RVIZ = ROOT / 'rviz' / 'fc_impedance.rviz'
Q_START = (0.0022, 1.5019)  # the paper's q(0): end effector at about (0.80, 0.75)


def by_namespace(markers):
    return {(m.namespace, m.marker_id): m for m in markers if m.action != scene.DELETE_ALL}


# ---- the scene (no ROS) -----------------------------------------------------------------------------------------

def test_plane_points_go_to_the_world_plane_of_the_urdf():
    points = [(0.8, 0.75), (0.95, 1.2)]
    assert scene.to_world(points) == tuple(tuple(plane_to_world(p)) for p in points)
    assert scene.to_world(points)[0] == (0.8, 0.0, 0.75)


def test_the_wall_cube_is_the_urdf_wall_at_the_default_settings():
    root = ET.parse(URDF).getroot()
    joint = next(j for j in root.findall('joint') if j.get('name') == 'world_to_wall')
    link = next(link for link in root.findall('link') if link.get('name') == 'wall')
    visual = link.find('visual')
    centre = (np.array(joint.find('origin').get('xyz').split(), dtype=float)
              + np.array(visual.find('origin').get('xyz').split(), dtype=float))
    size = np.array(visual.find('geometry/box').get('size').split(), dtype=float)
    wall = scene.wall_marker(scene.MarkerSettings())
    assert wall.kind == scene.CUBE and wall.action == scene.ADD
    np.testing.assert_allclose(wall.position, centre)
    np.testing.assert_allclose(wall.scale, size)
    moved = scene.wall_marker(scene.MarkerSettings(wall_position_x=1.0, wall_span_y=(0.5, 1.5)))
    assert moved.position[0] - moved.scale[0] / 2 == pytest.approx(1.0)  # the face is the plane x = 1.0
    assert moved.scale[2] == pytest.approx(1.0) and moved.position[2] == pytest.approx(1.0)


def test_the_trace_is_the_forward_kinematics_sampled_by_stamp_and_bounded():
    arm = TwoLinkArm()
    markers = scene.MarkerScene(arm, scene.MarkerSettings(sample_period_s=0.02, trace_length=20))
    for k in range(1001):  # 1 s at 1 kHz
        t = k * 0.001
        markers.add_joint_positions(t, Q_START[0] + 0.1 * t, Q_START[1])
    trace = markers.trace
    assert len(trace) == 20  # 51 samples taken (every 0.02 s of stamp time), the latest 20 kept
    np.testing.assert_allclose(trace[-1], arm.forward_kinematics([Q_START[0] + 0.1, Q_START[1]]))
    np.testing.assert_allclose(trace[-2], arm.forward_kinematics([Q_START[0] + 0.1 * 0.98, Q_START[1]]))
    strip = by_namespace(markers.markers())[(scene.TRACE_NS, 0)]
    assert strip.kind == scene.LINE_STRIP and strip.points == scene.to_world(trace)
    markers.add_joint_positions(0.0, *Q_START)  # the simulator was reset: a new trace
    assert len(markers.trace) == 1


def test_the_reference_path_is_what_arrived_on_the_topic_and_the_target_is_the_latest():
    markers = scene.MarkerScene(TwoLinkArm())
    reference = CircleReference()
    for k in range(10001):  # one lap at 1 kHz
        x, y = reference.sample_scalars(k * 0.001)[:2]
        markers.add_reference(k * 0.001, x, y)
    path = np.array(markers.reference_path)
    assert len(path) == scene.MarkerSettings().reference_length
    np.testing.assert_allclose(np.hypot(path[:, 0] - 0.8, path[:, 1] - 1.0), 0.2, atol=1e-12)
    shown = by_namespace(markers.markers())
    world = np.array(shown[(scene.REFERENCE_NS, 0)].points)
    np.testing.assert_allclose(world[:, 1], 0.0)  # the plane of motion is world x-z
    np.testing.assert_allclose(np.hypot(world[:, 0] - 0.8, world[:, 2] - 1.0), 0.2, atol=1e-12)
    np.testing.assert_allclose(shown[(scene.REFERENCE_NS, 1)].position, plane_to_world(reference.sample(10.0).position))


def test_force_arrows_start_at_the_end_effector_scaled_and_in_their_own_colours():
    arm = TwoLinkArm()
    markers = scene.MarkerScene(arm, scene.MarkerSettings(force_scale=0.002))
    shown = by_namespace(markers.markers())
    assert shown[(scene.CONTACT_FORCE_NS, 0)].action == scene.DELETE  # no state, no force yet
    markers.add_joint_positions(1.0, *Q_START)
    markers.set_contact_force(1.0, 140.0, 0.0)
    markers.set_estimated_force(1.0, 100.0, -50.0)
    shown = by_namespace(markers.markers())
    contact, estimate = shown[(scene.CONTACT_FORCE_NS, 0)], shown[(scene.ESTIMATED_FORCE_NS, 0)]
    end_effector = plane_to_world(arm.forward_kinematics(Q_START))
    assert contact.kind == scene.ARROW and contact.action == scene.ADD
    np.testing.assert_allclose(contact.points[0], end_effector)
    np.testing.assert_allclose(np.subtract(contact.points[1], contact.points[0]), [0.28, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.subtract(estimate.points[1], estimate.points[0]), [0.2, 0.0, -0.1], atol=1e-12)
    assert contact.color != estimate.color
    markers.set_contact_force(1.0, 0.0, 0.0)  # out of contact
    assert by_namespace(markers.markers())[(scene.CONTACT_FORCE_NS, 0)].action == scene.DELETE
    markers.add_joint_positions(1.0 + scene.STALE_AFTER_S + 0.01, *Q_START)  # the estimate stopped coming
    assert by_namespace(markers.markers())[(scene.ESTIMATED_FORCE_NS, 0)].action == scene.DELETE


def test_only_the_first_scene_clears_rviz_and_the_version_follows_the_inputs():
    markers = scene.MarkerScene(TwoLinkArm())
    first, second = markers.markers(), markers.markers()
    assert first[0].action == scene.DELETE_ALL and all(m.action != scene.DELETE_ALL for m in second)
    assert len(first) == len(second) + 1
    version = markers.version
    markers.add_joint_positions(0.0, *Q_START)
    assert markers.version > version


@pytest.mark.parametrize('change, message', [
    ({'trace_length': 1}, 'trace_length'),
    ({'wall_span_y': (1.3, 0.7)}, 'wall_span_y'),
    ({'force_scale': -1.0}, 'force_scale'),
    ({'sample_period_s': math.nan}, 'sample_period_s'),
])
def test_bad_settings_say_what_to_change(change, message):
    with pytest.raises(ConfigurationError, match=message):
        scene.MarkerSettings(**change)


# ---- the RViz layout --------------------------------------------------------------------------------------------

def test_the_rviz_layout_shows_the_model_tf_and_markers_in_world():
    from fc_impedance.nodes.description_node import ROBOT_DESCRIPTION_TOPIC
    from fc_impedance.nodes.visualizer_node import MARKERS_TOPIC

    config = yaml.safe_load(RVIZ.read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'world'
    displays = {display['Class']: display for display in manager['Displays']}
    model = displays['rviz_default_plugins/RobotModel']
    assert model['Description Source'] == 'Topic'
    assert model['Description Topic']['Value'] == ROBOT_DESCRIPTION_TOPIC
    assert model['Description Topic']['Durability Policy'] == 'Transient Local'
    assert displays['rviz_default_plugins/TF']['Enabled'] is True
    assert displays['rviz_default_plugins/MarkerArray']['Topic']['Value'] == MARKERS_TOPIC
    assert all(display['Class'].startswith('rviz_default_plugins/') for display in manager['Displays'])


def test_setup_installs_the_layout_and_the_executables():
    setup = (ROOT / 'setup.py').read_text()
    assert "('share/' + package_name + '/rviz', sorted(glob('rviz/*.rviz')))" in setup
    from fc_impedance.executables import NODE_MODULES

    for name in ('description', 'visualizer'):  # through the entry module that takes the signals over first
        assert re.search(re.escape(f"'{name} = fc_impedance.executables:{name}'"), setup), name
        assert NODE_MODULES[name] == f'fc_impedance.nodes.{name}_node'


# ---- the nodes ----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('message_type', ['sensor_msgs.msg.JointState', 'geometry_msgs.msg.WrenchStamped',
                                          'trajectory_msgs.msg.MultiDOFJointTrajectory'])
def test_the_stamp_is_read_from_the_serialized_message_without_decoding_it(message_type):
    import importlib

    from rclpy.serialization import serialize_message

    from fc_impedance.nodes.visualizer_node import header_stamp_ns

    module, name = message_type.rsplit('.', 1)
    msg = getattr(importlib.import_module(module), name)()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345_678_901
    msg.header.frame_id = 'world'
    assert header_stamp_ns(serialize_message(msg)) == 12_345_678_901


@pytest.mark.ros
def test_the_visualizer_publishes_markers_from_joint_states_and_wrenches(ros_nodes):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import Marker, MarkerArray

    from fc_impedance.nodes import JOINT_STATES_TOPIC, WRENCH_TOPIC
    from fc_impedance.nodes.qos import JOINT_STATE_QOS, WRENCH_QOS
    from fc_impedance.nodes.visualizer_node import MARKERS_TOPIC, WRENCH_ESTIMATE_TOPIC, VisualizerNode

    visualizer = ros_nodes.add(VisualizerNode(context=ros_nodes.context))
    probe = ros_nodes.add(Node('visualization_probe', context=ros_nodes.context))
    states = probe.create_publisher(JointState, JOINT_STATES_TOPIC, JOINT_STATE_QOS)
    wrenches = probe.create_publisher(WrenchStamped, WRENCH_TOPIC, WRENCH_QOS)
    estimates = probe.create_publisher(WrenchStamped, WRENCH_ESTIMATE_TOPIC, QoSProfile(depth=10))
    received = []
    probe.create_subscription(MarkerArray, MARKERS_TOPIC, received.append, QoSProfile(depth=5))

    state = JointState(name=['joint2', 'joint1'], position=[Q_START[1], Q_START[0]], velocity=[0.0, 0.0])
    wrench, estimate = WrenchStamped(), WrenchStamped()
    wrench.header.frame_id = estimate.header.frame_id = 'world'
    wrench.wrench.force.x, estimate.wrench.force.x, estimate.wrench.force.y = 150.0, 120.0, 10.0

    def arrows():
        found = {}
        for array in received:
            for marker in array.markers:
                if marker.type == Marker.ARROW and marker.action == Marker.ADD:
                    found[marker.ns] = marker
        return found

    def both_arrows():  # re-publish until discovery has matched (the probe's first messages may be lost)
        states.publish(state)
        wrenches.publish(wrench)
        estimates.publish(estimate)
        return {scene.CONTACT_FORCE_NS, scene.ESTIMATED_FORCE_NS} <= set(arrows())

    assert ros_nodes.spin_until(both_arrows), f'no MarkerArray with both force arrows ({len(received)} arrays)'
    found = arrows()
    contact, estimated = found[scene.CONTACT_FORCE_NS], found[scene.ESTIMATED_FORCE_NS]
    end_effector = plane_to_world(TwoLinkArm().forward_kinematics(Q_START))  # joints read by name, not order
    start, tip = ([p.x, p.y, p.z] for p in contact.points)
    np.testing.assert_allclose(start, end_effector, atol=1e-12)
    np.testing.assert_allclose(np.subtract(tip, start), [150.0 * 0.002, 0.0, 0.0], atol=1e-12)
    start, tip = ([p.x, p.y, p.z] for p in estimated.points)
    np.testing.assert_allclose(np.subtract(tip, start), [0.24, 0.0, 0.02], atol=1e-12)  # plane y -> world z
    assert contact.header.frame_id == 'world' and (contact.color.r, contact.color.g) != (estimated.color.r,
                                                                                          estimated.color.g)
    kinds = {(m.ns, m.type) for array in received for m in array.markers if m.action == Marker.ADD}
    assert (scene.WALL_NS, Marker.CUBE) in kinds
    assert visualizer.publications >= len(received)


@pytest.mark.ros
def test_visualizer_parameters_are_validated_on_set(ros_nodes):
    from rclpy.parameter import Parameter

    from fc_impedance.nodes.visualizer_node import VisualizerNode

    visualizer = ros_nodes.add(VisualizerNode(context=ros_nodes.context))
    (rejected,) = visualizer.set_parameters([Parameter('wall.span_y', value=[1.3, 0.7])])
    assert not rejected.successful and 'wall_span_y' in rejected.reason
    assert visualizer.scene.settings.wall_span_y == (0.7, 1.3)
    (accepted,) = visualizer.set_parameters([Parameter('force_scale', value=0.01)])
    assert accepted.successful and visualizer.scene.settings.force_scale == 0.01
    (read_only,) = visualizer.set_parameters([Parameter('trace_length', value=10)])
    assert not read_only.successful


@pytest.mark.ros
def test_robot_description_is_latched_and_equals_the_urdf_file(ros_nodes):
    from rclpy.node import Node
    from std_msgs.msg import String

    from fc_impedance.nodes.description_node import ROBOT_DESCRIPTION_QOS, ROBOT_DESCRIPTION_TOPIC, DescriptionNode

    description = ros_nodes.add(DescriptionNode(context=ros_nodes.context))
    assert description.urdf_path.resolve() == URDF.resolve()  # the source tree here (no colcon install)
    late = ros_nodes.add(Node('late_subscriber', context=ros_nodes.context))
    first, second = [], []
    # Subscribed after the one publication: transient local still delivers it, to every late joiner.
    late.create_subscription(String, ROBOT_DESCRIPTION_TOPIC, first.append, ROBOT_DESCRIPTION_QOS)
    assert ros_nodes.spin_until(lambda: first), 'no latched /robot_description'
    late.create_subscription(String, ROBOT_DESCRIPTION_TOPIC, second.append, ROBOT_DESCRIPTION_QOS)
    assert ros_nodes.spin_until(lambda: second), 'a second late subscriber got nothing'
    assert first[0].data == second[0].data == URDF.read_text()
    assert len(first) == 1


@pytest.mark.ros
def test_description_takes_urdf_path_and_refuses_what_is_not_a_urdf(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from fc_impedance.nodes.description_node import DescriptionNode

    other = tmp_path / 'other.urdf'
    other.write_text('<robot name="other"><link name="base_link"/></robot>')
    node = DescriptionNode(context=ros_context, parameter_overrides=[Parameter('urdf_path', value=str(other))])
    try:
        assert node.urdf == other.read_text()
        assert node.describe_parameter('urdf_path').read_only
    finally:
        node.destroy_node()
    for path, text, message in ((tmp_path / 'missing.urdf', None, 'cannot read'),
                                (tmp_path / 'broken.urdf', '<robot>', 'not well-formed'),
                                (tmp_path / 'sdf.urdf', '<sdf/>', 'root element must be <robot>')):
        if text is not None:
            path.write_text(text)
        with pytest.raises(ConfigurationError, match=message):
            DescriptionNode(context=ros_context, parameter_overrides=[Parameter('urdf_path', value=str(path))])


def test_recorder_visualizer_and_description_report_health_on_diagnostics(ros_nodes, tmp_path):
    """Every node's health on /diagnostics (the loop nodes are covered in test_node_inputs.py)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node as RclpyNode
    from rclpy.parameter import Parameter as RclpyParameter

    from fc_impedance.nodes.description_node import DescriptionNode
    from fc_impedance.nodes.diagnostics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC
    from fc_impedance.nodes.recorder_node import Recorder
    from fc_impedance.nodes.visualizer_node import VisualizerNode

    context = ros_nodes.context
    recorder = ros_nodes.add(Recorder(context=context, parameter_overrides=[
        RclpyParameter('output', value=str(tmp_path / 'bag'))]))
    ros_nodes.add(VisualizerNode(context=context))
    ros_nodes.add(DescriptionNode(context=context))
    seen = {}
    listener = ros_nodes.add(RclpyNode('diagnostics_listener', context=context))
    listener.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                 lambda msg: seen.update({s.name: s for s in msg.status}), DIAGNOSTICS_QOS)
    names = {'fc_impedance: recorder', 'fc_impedance: visualizer', 'fc_impedance: description'}
    assert ros_nodes.spin_until(lambda: names <= set(seen)), sorted(seen)
    assert seen['fc_impedance: recorder'].message in ('recording', 'waiting for publishers of every recorded topic')
    recorder.close()
