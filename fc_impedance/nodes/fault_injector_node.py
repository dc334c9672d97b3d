"""``fault_injector``: a relay that drops, delays, duplicates, reorders, corrupts and adds noise to one stream of the
loop, for fault-injection tests (the logic is fc_impedance.core.faults.FaultInjector; this node is the glue).

It reads ``input_topic`` and publishes the disturbed stream on ``output_topic``; the consumer is remapped onto it and
no node's code changes, e.g. in one process (``Graph(extra_ros_args=...)``, the remap is node-specific):

    -r impedance_controller:/joint_states:=/joint_states_faulty   (stream joint_states)
    -r impedance_controller:/wall/wrench:=/wall/wrench_faulty     (stream wrench)

or ``ros2 run fc_impedance impedance_controller --ros-args -r /joint_states:=/joint_states_faulty`` in its own
process. Lockstep: when a step gets no valid new joint state (dropped, delayed, held for a reorder, corrupted) nothing
would answer the simulator, so with ``lockstep_hold`` the injector publishes the command the simulator applied last
(the effort of the incoming state: a zero-order hold) on /effort_controller/commands, tagged with the stamp of the
step it holds for (the simulator applies only tagged commands once paired). A delay of d steps then means what it
means on a real bus: the command for step k is computed from the state of step k - d (forwarded with its own
stamp, so the controller can measure its age), and the first d steps are held.

Start-up: the input is read only once the output has ``wait_for_subscribers`` matched subscriptions (and the hold
command a subscriber), so the simulator, which waits for its /joint_states subscribers, starts when the relay can
deliver. Parameters: FAULT_INJECTOR_SPECS (read-only: a run's faults are fixed when it starts); health on
/diagnostics with the counts.
"""

import time

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.faults import (
    FAULT_INJECTOR_SPECS,
    FaultInjector,
    StateSample,
    WrenchSample,
    fault_config_from_parameters,
)
from fc_impedance.core.stamps import NS_PER_S
from fc_impedance.nodes import (
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    WRENCH_TOPIC,
    run_node,
)
from fc_impedance.nodes.diagnostics import OK, DiagnosticsPublisher
from fc_impedance.nodes.qos import COMMAND_QOS, JOINT_STATE_QOS, WRENCH_QOS
from fc_impedance.nodes.ros_parameters import declare_specs, read_specs
from fc_impedance.nodes.wire import HOLD_STAMP_LABEL, CommandCodec, JointStateCodec

#: A hold for a step the simulator re-sends is published again only this long (wall s) after the first (as the
#: controller's RESEND_AFTER_S): sooner, the first one is more likely on its way than lost.
HOLD_RESEND_AFTER_S = 0.5
CONNECT_PERIOD_S = 0.02
STREAMS = {'joint_states': (JointState, JOINT_STATES_TOPIC, JOINT_STATE_QOS),
           'wrench': (WrenchStamped, WRENCH_TOPIC, WRENCH_QOS)}


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def state_sample(msg) -> StateSample:
    return StateSample(stamp_ns(msg.header.stamp), tuple(msg.name), tuple(msg.position), tuple(msg.velocity),
                       tuple(msg.effort))


def state_message(sample: StateSample, frame_id: str = '') -> JointState:
    msg = JointState(name=list(sample.names), position=list(sample.position), velocity=list(sample.velocity),
                     effort=list(sample.effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(sample.ns, NS_PER_S)
    msg.header.frame_id = frame_id
    return msg


def wrench_sample(msg) -> WrenchSample:
    force, torque = msg.wrench.force, msg.wrench.torque
    return WrenchSample(stamp_ns(msg.header.stamp), (force.x, force.y, force.z), (torque.x, torque.y, torque.z))


def wrench_message(sample: WrenchSample, frame_id: str = '') -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(sample.ns, NS_PER_S)
    msg.header.frame_id = frame_id
    force, torque = msg.wrench.force, msg.wrench.torque
    force.x, force.y, force.z = sample.force
    torque.x, torque.y, torque.z = sample.torque
    return msg


class FaultInjectorNode(Node):
    """Relays one stream through a FaultInjector."""

    def __init__(self, node_name: str = 'fault_injector', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_specs(self, FAULT_INJECTOR_SPECS)
        params = read_specs(self, FAULT_INJECTOR_SPECS)
        self._params = params
        self.stream = params['stream']
        self.injector = FaultInjector(fault_config_from_parameters(params), self.stream)
        msg_type, default_topic, self._qos = STREAMS[self.stream]
        self._msg_type = msg_type
        self.input_topic = params['input_topic'] or default_topic
        self.output_topic = params['output_topic'] or f'{self.input_topic}_faulty'
        if self.output_topic == self.input_topic:
            raise ConfigurationError(f'fault_injector output_topic must differ from input_topic ({self.input_topic})')
        if self.stream == 'joint_states':
            self._to_sample, self._to_message = state_sample, self._state_message
            self._names = tuple(params['joint_names'])
            self._writer = JointStateCodec(self._names)  # the usual shape, serialised in place (as the simulator)
        else:
            self._to_sample, self._to_message = wrench_sample, wrench_message
        self._publisher = self.create_publisher(msg_type, self.output_topic, self._qos)
        hold = self.stream == 'joint_states' and params['lockstep_hold']
        self._hold_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS) if hold else None
        self._hold_writer = CommandCodec(len(params['joint_names']), HOLD_STAMP_LABEL)
        self._effort_reader = JointStateCodec(params['joint_names'])
        self._subscription = None
        self._last_hold_wall = -HOLD_RESEND_AFTER_S
        self.holds_published = 0
        self.messages_published = 0
        self._connect_timer = self.create_timer(CONNECT_PERIOD_S, self._connect,
                                                clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.diagnostics = DiagnosticsPublisher(self, 'fc_impedance (test harness)', self.health)
        self.get_logger().info(f'{self.stream}: {self.input_topic} -> {self.output_topic}, '
                               f'{self.describe()}')

    def _state_message(self, sample: StateSample, frame_id: str = ''):
        joints = len(self._names)
        if (sample.names == self._names and not frame_id and len(sample.position) == len(sample.velocity) == joints
                and len(sample.effort) == joints):
            return self._writer.write(sample.ns, sample.position, sample.velocity, sample.effort)
        return state_message(sample, frame_id)

    def _applied_effort(self, msg) -> tuple:
        """What the simulator reports it applied over the last period (the effort of our joints), else zeros."""
        try:
            return self._effort_reader.read_effort_message(msg)
        except FcImpedanceError:
            return (0.0,) * len(self._params['joint_names'])

    def describe(self) -> str:
        config = self.injector.config
        parts = [f'{name} {getattr(config, name):g}' for name in
                 ('drop_rate', 'duplicate_rate', 'reorder_rate', 'corrupt_rate', 'noise_std')
                 if getattr(config, name) > 0.0]
        if config.delay_steps:
            parts.append(f'delay {config.delay_steps} step(s)')
        window = f'from t = {config.start_s:g} s' + ('' if config.end_s is None else f' to {config.end_s:g} s')
        return f"{', '.join(parts) or 'no faults'} {window}"

    @property
    def connected(self) -> bool:
        return self._subscription is not None

    def _connect(self) -> None:
        """Start reading once the output can be delivered (see the module docstring)."""
        if self._subscription is not None:
            return
        if self._publisher.get_subscription_count() < self._params['wait_for_subscribers']:
            return
        if self._hold_pub is not None and self._hold_pub.get_subscription_count() < 1:
            return
        self._subscription = self.create_subscription(self._msg_type, self.input_topic, self._on_message, self._qos)
        self.destroy_timer(self._connect_timer)

    def _on_message(self, msg) -> None:
        output = self.injector.push(self._to_sample(msg))
        frame_id = msg.header.frame_id
        for sample in output.emit:
            self._publisher.publish(self._to_message(sample, frame_id))
            self.messages_published += 1
        if output.hold and self._hold_pub is not None:
            now = time.monotonic()
            if output.repeat and now - self._last_hold_wall < HOLD_RESEND_AFTER_S:
                return
            # Tagged with the step it stands in for, like the controller's answers: the simulator pairs on it.
            self._hold_pub.publish(self._hold_writer.write(stamp_ns(msg.header.stamp), self._applied_effort(msg)))
            self._last_hold_wall = now
            self.holds_published += 1

    def health(self):
        values = {'stream': self.stream, 'input': self.input_topic, 'output': self.output_topic,
                  'connected': self.connected, 'holds_published': self.holds_published, **self.injector.counts,
                  **{f'corrupted_{kind}': count for kind, count in self.injector.corrupted_kinds.items()}}
        state = 'relaying' if self.connected else 'waiting for the output to be matched'
        return OK, f'{state}: {self.describe()}', values


def main(args=None) -> int:
    return run_node(FaultInjectorNode, 'fault_injector', 'Fault-injecting relay of one stream of the loop (tests).',
                    args)


if __name__ == '__main__':
    raise SystemExit(main())
