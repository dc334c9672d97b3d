"""``visualizer``: the run as RViz markers (visualization_msgs/MarkerArray on /fc_impedance/markers).

A thin node over fc_impedance.analysis.markers.MarkerScene (the scene as plain data; see there for what is drawn):
it feeds the scene from /joint_states (read by joint name), /reference, /wall/wrench and the controller's
/impedance_controller/wrench_estimate (geometry_msgs/WrenchStamped; drawn only while it is published), and publishes
the whole scene up to ``publish_rate_hz`` times a second on the wall clock (a steady timer, so also while sim time
runs faster than real time or is paused): when something changed, else once every KEEPALIVE_S for a late RViz.
About 2 ms of CPU a publication here with full buffers (1000 points; serialisation is most of it). Frame ``world``
of two_link_arm.urdf; forward kinematics with the core's TwoLinkArm, the arm read from the URDF (``urdf_path``) with
arm_parameters_from_urdf.

QoS. Subscriptions: best effort, volatile, depth 10: an observer, compatible with every publisher whatever its
reliability and durability, that never holds up the loop's reliable writers; a lost sample costs one point of the
trace at most. Markers: reliable, volatile, depth 1: each array is the whole scene, only the latest matters.
The subscriptions are raw: a callback reads only the stamp, decodes the message if it adds a point to the trace or
the reference path and otherwise keeps it as the latest, decoded at the next publication (about 20x fewer decoded
messages at 1 kHz; in one process with the lockstep graph this keeps the loop's rate).

Wrenches. The graph's wrenches carry the plane's components in force.x, force.y (frame base_link, the plane of
two_link_arm.urdf); ``force_components: world`` reads force.x, force.y, force.z as world axes instead (the plane's y
is world z), e.g. for an F/T broadcaster's wrench transformed to world.

Parameters: VISUALIZER_SPECS. force_scale, the wall and force_components can be changed while running.
"""

import struct

from geometry_msgs.msg import Point, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from fc_impedance.analysis import markers as scene
from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.parameters import ParameterSpec
from fc_impedance.core.stamps import NS_PER_S
from fc_impedance.core.urdf_model import arm_parameters_from_urdf, world_to_plane
from fc_impedance.nodes import (
    JOINT_STATES_TOPIC,
    REFERENCE_TOPIC,
    WRENCH_TOPIC,
    run_node,
)
from fc_impedance.nodes.description_node import URDF_PATH_DEFAULT, resolve_urdf_path
from fc_impedance.nodes.diagnostics import OK, DiagnosticsPublisher
from fc_impedance.nodes.ros_parameters import candidate_values, declare_specs, read_specs
from fc_impedance.nodes.wire import JointStateCodec, ReferenceCodec

#: two_link_arm.urdf's fixed frame, where the markers are drawn.
WORLD_FRAME = 'world'


def stamp_ns(stamp) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


_STAMP = {True: struct.Struct('<iI'), False: struct.Struct('>iI')}


def header_stamp_ns(raw: bytes) -> int:
    """header.stamp (ns) of a serialized message that starts with a std_msgs/Header, without decoding it: CDR puts
    the stamp's sec and nanosec right after the 4-byte encapsulation header (byte 1 odd: little endian)."""
    sec, nanosec = _STAMP[bool(raw[1] & 1)].unpack_from(raw, 4)
    return sec * NS_PER_S + nanosec


MARKERS_TOPIC = '/fc_impedance/markers'
WRENCH_ESTIMATE_TOPIC = '/impedance_controller/wrench_estimate'
OBSERVER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
MARKERS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: An unchanged scene is published again after this long (wall s), for an RViz that joined since.
KEEPALIVE_S = 1.0

_DEFAULTS = scene.MarkerSettings()
VISUALIZER_SPECS = [
    ParameterSpec('publish_rate_hz', 20.0, 'MarkerArray publications per second (wall clock)', 0.1, 1000.0,
                  read_only=True),
    ParameterSpec('urdf_path', '', f'URDF file of the arm model (forward kinematics); {URDF_PATH_DEFAULT}',
                  read_only=True),
    ParameterSpec('joint_names', ['joint1', 'joint2'], "the arm's two joints in the URDF (JointState is read by name)",
                  read_only=True),
    ParameterSpec('force_scale', _DEFAULTS.force_scale, 'force arrow length per newton (m/N)', 0.0, 10.0),
    ParameterSpec('sample_period_s', _DEFAULTS.sample_period_s, 'stamp time between two points of the trace and of '
                  'the reference path (s); 0 keeps every message', 0.0, 100.0, read_only=True),
    ParameterSpec('trace_length', _DEFAULTS.trace_length, 'end-effector trace: points kept', 2, 100000,
                  read_only=True),
    ParameterSpec('reference_length', _DEFAULTS.reference_length, 'reference path: points kept', 2, 100000,
                  read_only=True),
    ParameterSpec('wall.position_x', _DEFAULTS.wall_position_x, "the wall is the plane x = position_x (m); set it to "
                  "the simulator's wall.point[0]", -100.0, 100.0),
    ParameterSpec('wall.span_y', list(_DEFAULTS.wall_span_y), "the wall's extent along the plane's y (m): [low, high]"),
    ParameterSpec('force_components', 'plane', 'force.x, force.y of the wrench topics are the plane\'s x, y (plane: '
                  'what the simulator and controller publish) or force.x, y, z are world axes (world)',
                  choices=('plane', 'world')),
]

_KINDS = {scene.CUBE: Marker.CUBE, scene.SPHERE: Marker.SPHERE, scene.LINE_STRIP: Marker.LINE_STRIP,
          scene.ARROW: Marker.ARROW}
_ACTIONS = {scene.ADD: Marker.ADD, scene.DELETE: Marker.DELETE, scene.DELETE_ALL: Marker.DELETEALL}


def settings_from_parameters(params: dict) -> scene.MarkerSettings:
    return scene.MarkerSettings(force_scale=params['force_scale'], sample_period_s=params['sample_period_s'],
                                trace_length=params['trace_length'], reference_length=params['reference_length'],
                                wall_position_x=params['wall.position_x'], wall_span_y=tuple(params['wall.span_y']))


class MarkerConverter:
    """MarkerData -> visualization_msgs/Marker. Point messages are cached by coordinates: the line strips repeat
    almost all their points from one publication to the next, and building a Point costs about 2 us."""

    def __init__(self, frame_id: str = WORLD_FRAME, cache_limit: int = 10000):
        self.frame_id = frame_id
        self._points = {}
        self._cache_limit = cache_limit

    def _point(self, xyz) -> Point:
        point = self._points.get(xyz)
        if point is None:
            if len(self._points) >= self._cache_limit:
                self._points.clear()
            point = self._points[xyz] = Point(x=xyz[0], y=xyz[1], z=xyz[2])
        return point

    def marker(self, data: scene.MarkerData) -> Marker:
        msg = Marker(ns=data.namespace, id=data.marker_id, type=_KINDS[data.kind], action=_ACTIONS[data.action])
        msg.header.frame_id = self.frame_id  # stamp 0: RViz takes the latest transform
        if data.action != scene.ADD:
            return msg
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = data.position
        msg.pose.orientation.w = 1.0
        msg.scale.x, msg.scale.y, msg.scale.z = data.scale
        msg.color.r, msg.color.g, msg.color.b, msg.color.a = data.color
        msg.points = [self._point(xyz) for xyz in data.points]
        return msg

    def array(self, markers) -> MarkerArray:
        return MarkerArray(markers=[self.marker(data) for data in markers])


class VisualizerNode(Node):
    """Publishes the scene of the run as RViz markers."""

    def __init__(self, node_name: str = 'visualizer', **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            declare_specs(self, VISUALIZER_SPECS)
            self._params = params = read_specs(self, VISUALIZER_SPECS)
            self.urdf_path = resolve_urdf_path(params['urdf_path'])
            joint_names = params['joint_names']
            if len(joint_names) != 2:
                raise ConfigurationError(f'parameter joint_names must name the 2 joints, got {joint_names!r}')
            self.arm = TwoLinkArm(arm_parameters_from_urdf(self.urdf_path, joint_names=joint_names))
            self.scene = scene.MarkerScene(self.arm, settings_from_parameters(params))
        except (ConfigurationError, ParameterException):
            self.destroy_node()
            raise
        self._joint_reader = JointStateCodec(joint_names)
        self._reference_reader = ReferenceCodec()
        self._world_components = params['force_components'] == 'world'
        self._converter = MarkerConverter()
        self.publications = 0
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._published_version = None
        self._published_at = None  # steady ns

        self._pending = {}  # handler -> the latest serialized message not yet given to the scene
        self._publisher = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKERS_QOS)
        for cls, topic, due, take in (
                (JointState, JOINT_STATES_TOPIC, self.scene.trace_due, self._take_joint_state),
                (MultiDOFJointTrajectory, REFERENCE_TOPIC, self.scene.reference_due, self._take_reference),
                (WrenchStamped, WRENCH_TOPIC, None, self._take_wrench),
                (WrenchStamped, WRENCH_ESTIMATE_TOPIC, None, self._take_estimate)):
            self.create_subscription(cls, topic, self._receiver(cls, due, take), OBSERVER_QOS, raw=True)
        self.create_timer(1.0 / params['publish_rate_hz'], self._on_timer, clock=self._wall_clock)
        self.diagnostics = DiagnosticsPublisher(
            self, 'fc_impedance', lambda: (OK, f'{self.publications} marker arrays published',
                                           {'publications': self.publications}))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(f'markers on {MARKERS_TOPIC} at {params["publish_rate_hz"]:g} Hz, arm from '
                               f'{self.urdf_path}')

    # ---- parameters -----------------------------------------------------------------------------------------------
    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            settings_from_parameters(candidate_values(self._params, VISUALIZER_SPECS, parameters))
        except ConfigurationError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        params = candidate_values(self._params, VISUALIZER_SPECS, parameters)
        if params != self._params:
            self._params = params
            self.scene.update_settings(settings_from_parameters(params))
            self._world_components = params['force_components'] == 'world'

    # ---- inputs ---------------------------------------------------------------------------------------------------
    def _receiver(self, cls, due, take):
        """Callback of a raw subscription: decode now what adds a point to a path (``due(stamp)``), keep the rest
        as the latest message, decoded when the scene is published (most messages are never decoded: 1 kHz in,
        50 points and 20 publications a second out)."""
        pending = self._pending

        def receive(raw: bytes) -> None:
            if due is not None and due(header_stamp_ns(raw) / NS_PER_S):
                pending.pop(take, None)  # older than this one
                take(deserialize_message(raw, cls))
            else:
                pending[take] = (raw, cls)

        return receive

    def take_pending(self) -> None:
        """Give the scene the latest message of every topic (states first: the forces' age is measured against
        them)."""
        pending = self._pending
        for take in (self._take_joint_state, self._take_reference, self._take_wrench, self._take_estimate):
            item = pending.pop(take, None)
            if item is not None:
                take(deserialize_message(*item))

    def _take_joint_state(self, msg) -> None:
        try:
            ns, (q1, q2), _ = self._joint_reader.read_message(msg)
        except FcImpedanceError as error:
            self.get_logger().warning(f'{JOINT_STATES_TOPIC}: {error}', throttle_duration_sec=5.0)
            return
        self.scene.add_joint_positions(ns / NS_PER_S, q1, q2)

    def _take_reference(self, msg) -> None:
        try:
            ns, _, position, *_ = self._reference_reader.read_message(msg)
        except FcImpedanceError as error:
            self.get_logger().warning(f'{REFERENCE_TOPIC}: {error}', throttle_duration_sec=5.0)
            return
        self.scene.add_reference(ns / NS_PER_S, position[0], position[1])

    def _plane_force(self, msg):
        force = msg.wrench.force
        if self._world_components:
            fx, fy = world_to_plane([force.x, force.y, force.z])
            return stamp_ns(msg.header.stamp) / NS_PER_S, float(fx), float(fy)
        return stamp_ns(msg.header.stamp) / NS_PER_S, force.x, force.y

    def _take_wrench(self, msg) -> None:
        self.scene.set_contact_force(*self._plane_force(msg))

    def _take_estimate(self, msg) -> None:
        self.scene.set_estimated_force(*self._plane_force(msg))

    # ---- output ---------------------------------------------------------------------------------------------------
    def _on_timer(self) -> None:
        now = self._wall_clock.now().nanoseconds
        if (self._pending or self.scene.version != self._published_version or self._published_at is None
                or now - self._published_at >= KEEPALIVE_S * NS_PER_S):
            self.publish_markers()
            self._published_at = now

    def publish_markers(self) -> None:
        """Publish the whole scene now, with the latest message of every topic."""
        self.take_pending()
        self._published_version = self.scene.version
        self._publisher.publish(self._converter.array(self.scene.markers()))
        self.publications += 1


def main(args=None) -> int:
    return run_node(VisualizerNode, 'visualizer', 'RViz markers of the run: wall, reference, trace, forces.', args,
                    freeze_gc=False)


if __name__ == '__main__':
    raise SystemExit(main())
