"""A hand-made simulator for one controller node: joint states, references, wrenches and /clock as a test writes
them, and the commands it receives (test_node_inputs.py, test_ros_graph.py)."""

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.nodes import CLOCK_TOPIC, COMMAND_TOPIC, JOINT_STATES_TOPIC, REFERENCE_TOPIC, WRENCH_TOPIC
from fc_impedance.nodes.qos import CLOCK_PUBLISHER_QOS, COMMAND_QOS, JOINT_STATE_QOS, REFERENCE_QOS, WRENCH_QOS
from fc_impedance.nodes.wire import ClockCodec, JointStateCodec, ReferenceCodec, WrenchCodec


class FakeSimulator(Node):
    """Hand-made joint states, references and wrenches for a controller; counts its commands."""

    def __init__(self, context):
        super().__init__('fake_simulator', context=context)
        self.commands = []
        self.states = self.create_publisher(JointState, JOINT_STATES_TOPIC, JOINT_STATE_QOS)
        self.references = self.create_publisher(MultiDOFJointTrajectory, REFERENCE_TOPIC, REFERENCE_QOS)
        self.wrenches = self.create_publisher(WrenchStamped, WRENCH_TOPIC, WRENCH_QOS)
        self.clock = self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_PUBLISHER_QOS)
        self.command_subscription = self.create_subscription(
            Float64MultiArray, COMMAND_TOPIC, lambda msg: self.commands.append(tuple(msg.data)), COMMAND_QOS)
        self._state = JointStateCodec(['joint1', 'joint2'])
        self._reference = ReferenceCodec('base_link')
        self._wrench = WrenchCodec('base_link')
        self._clock = ClockCodec()

    def matched(self, wrench=False):
        return (self.states.get_subscription_count() >= 1 and self.references.get_subscription_count() >= 1
                and self.command_subscription.get_publisher_count() >= 1 and self.clock.get_subscription_count() >= 1
                and (not wrench or self.wrenches.get_subscription_count() >= 1))

    def reference(self, ns, sample=(0.8, 0.8, 0.0, 0.0, 0.0, 0.0)):
        """The reference (x_d, y_d, x_d', y_d', x_d'', y_d'') in the plane z = 0."""
        self.references.publish(self._reference.write(ns, (*sample[0:2], 0.0), (0.0, 0.0, 0.0, 1.0),
                                                      (*sample[2:4], 0.0), (*sample[4:6], 0.0)))

    def state(self, ns, names=('joint1', 'joint2'), position=(0.0022, 1.5019), velocity=(0.0, 0.0), clock=None):
        """A joint state stamped ``ns``, after /clock at ``clock`` (default: ``ns``, as a simulator in lockstep)."""
        self.clock.publish(self._clock.write(ns if clock is None else clock))
        if names == ('joint1', 'joint2') and len(position) == len(velocity) == 2:
            self.states.publish(self._state.write(ns, position, velocity, (0.0, 0.0)))
        else:
            msg = JointState(name=list(names), position=list(position), velocity=list(velocity))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            self.states.publish(msg)

    def wrench(self, ns, fx, fy=0.0):
        self.wrenches.publish(self._wrench.write(ns, (fx, fy, 0.0)))
