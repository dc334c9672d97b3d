"""``impedance_controller``: the ROS face of ``fc_impedance.core.controller.ImpedanceController``.

The node holds the parameters (CONTROLLER_SPECS, validated by the core: a rejected set returns the reason and changes
nothing), converts messages, runs two steady-clock timers (the status, and the supervisor's wall-clock checks) and
publishes what the core returns; every decision is the core's (docs/architecture.md).

Topics: subscribes /joint_states (read by joint name, from the bytes), /reference and, while the mode is hogan,
/wall/wrench (volatile, as ros2_control's force_torque_sensor_broadcaster publishes it); publishes
/effort_controller/commands (tagged with the stamp each answers), in the sensorless modes the wrench estimate on
~/wrench_estimate (WrenchStamped in base_frame; computed only while someone subscribes), a DiagnosticStatus on
~/status (5 Hz wall, latched) and its health on /diagnostics. Services: ~/reset (a new episode), ~/reset_fault
(leave the latched safe state and the wrench fallback). Force control's topics and services (~/target_wrench,
~/start_force_control, ~/stop_force_control, ~/calibrate, ~/force_setpoint) are in ``force_control_io``.
"""

import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.builders import model_from_parameters
from fc_impedance.core.controller import ERROR as CORE_ERROR
from fc_impedance.core.controller import WARN as CORE_WARN
from fc_impedance.core.controller import ImpedanceController
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import CONTROLLER_SPECS
from fc_impedance.core.realtime import apply_realtime_scheduling
from fc_impedance.nodes import (
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    REFERENCE_TOPIC,
    WRENCH_TOPIC,
    PublisherNames,
    clock_now_ns,
    log_at,
    run_node,
)
from fc_impedance.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, key_values
from fc_impedance.nodes.force_control_io import ForceControlIO
from fc_impedance.nodes.qos import (
    COMMAND_QOS,
    JOINT_STATE_QOS,
    REFERENCE_QOS,
    STATUS_QOS,
    STREAM_DEPTH,
    WRENCH_QOS,
    create_publisher,
    create_subscription,
)
from fc_impedance.nodes.ros_parameters import candidate_values, declare_specs, read_specs
from fc_impedance.nodes.wire import CommandCodec, InvalidMessageError, JointStateCodec, ReferenceCodec, WrenchCodec
from fc_impedance.stop import STOP

#: Where robot_state_publisher (and the description node) publish the URDF, latched.
ROBOT_DESCRIPTION_TOPIC = '/robot_description'
STATUS_PERIOD_S = 0.2
#: Period of the supervisor timer: stale states, wrench timeouts, estimate subscribers (wall s).
SUPERVISOR_PERIOD_S = 0.01
#: ~/wrench_estimate: a per-step stream like the commands (reliable, volatile: a late subscriber gets the next one).
ESTIMATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
LEVELS = {CORE_ERROR: ERROR, CORE_WARN: WARN}


class ImpedanceControllerNode(Node):
    """The impedance controller node (see the module docstring); ``core`` is the controller itself."""

    def __init__(self, node_name: str = 'impedance_controller', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_specs(self, CONTROLLER_SPECS)
        params = read_specs(self, CONTROLLER_SPECS)
        self._on_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._clock = self.get_clock()
        self._logger = self.get_logger()
        model = model_from_parameters(params, 'model')  # ConfigurationError, with the reason
        self._state_sub = create_subscription(self, JointState, JOINT_STATES_TOPIC, self._on_state_bytes,
                                              JOINT_STATE_QOS, raw=True)
        self._state_publishers = PublisherNames(self, self._state_sub.topic_name)  # after remapping
        self.core = ImpedanceController(params, model, sim_time=self._on_sim_time, log=self._log,
                                        describe_state_source=self._describe_state_source,
                                        name=self.get_fully_qualified_name())
        self._states = JointStateCodec(params['joint_names'], params['joint_states.allow_extra_joints'])
        self._references = ReferenceCodec(model.base_frame)
        self._commands = CommandCodec(model.dof)
        self._estimates = WrenchCodec(model.base_frame)
        self._command_pub = create_publisher(self, Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
        create_subscription(self, MultiDOFJointTrajectory, REFERENCE_TOPIC, self._on_reference_bytes, REFERENCE_QOS,
                            raw=True)
        self._wrench_sub = None
        self._follow_wrench_stream()
        self._estimate_pub = create_publisher(self, WrenchStamped, '~/wrench_estimate', ESTIMATE_QOS)
        self.create_service(Trigger, '~/reset_fault', self._on_reset_fault)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._force_control = ForceControlIO(self, self.core, model.base_frame)
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        self._status = DiagnosticStatus(name=self.get_fully_qualified_name(), hardware_id='fc_impedance')
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(STATUS_PERIOD_S, self.publish_status, clock=steady)
        self.create_timer(SUPERVISOR_PERIOD_S, self._supervise, clock=steady)
        self.diagnostics = DiagnosticsPublisher(self, 'fc_impedance', self.health)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        # Last: every thread of the process (the middleware's receive threads too) exists by now.
        self.scheduling = apply_realtime_scheduling(params['realtime.sched_priority'], params['realtime.cpu'])
        for warning in self.scheduling.warnings:
            self._logger.warning(warning)
        self._logger.info(f"mode {self.mode} at {params['control_rate_hz']:g} Hz, "
                          f"{'sim time' if self._on_sim_time else 'wall time'}; tolerates "
                          f'{self.core.tolerated_delay_steps} period(s) of state delay sustained over '
                          f"{params['latency.window_steps']} states; {self.scheduling.describe()}")

    # ---- what tests and tools read ----------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self.core.mode

    @property
    def has_wrench_subscription(self) -> bool:
        return self._wrench_sub is not None

    def run_finished(self) -> None:
        """The plant finished its scenario (an in-process bring-up knows): silence is not staleness."""
        self.core.run_finished()

    def status_values(self) -> dict:
        return self.core.status_values()

    def health(self):
        level, message, values = self.core.health(time.monotonic())
        return LEVELS.get(level, OK), message, values

    def publish_status(self) -> None:
        status = self._status
        status.level, status.message, values = self.health()
        status.values = key_values(values)
        self._status_pub.publish(status)

    # ---- glue -------------------------------------------------------------------------------------------------------
    def _log(self, level: str, text: str) -> None:
        log_at(self._logger, level, text)

    def _describe_state_source(self) -> str:
        return f'{self._state_sub.topic_name} ({self._state_publishers.describe()})'

    def _publish(self, command) -> None:
        """Publish what the core answered (a command, its estimate), and the status at once after a fault."""
        if command is not None:
            self._command_pub.publish(self._commands.write(command.ns, command.efforts))
            if command.estimate is not None:
                self._estimate_pub.publish(self._estimates.write(command.ns, command.estimate[:3],
                                                                 command.estimate[3:]))
            self._force_control.after_step(command.ns)
        if self.core.status_changed:
            self.core.status_changed = False
            self.publish_status()

    def _follow_wrench_stream(self) -> None:
        """A subscription to the wrench exactly while the mode asked for needs it."""
        wanted = self.core.wants_wrench
        if wanted and self._wrench_sub is None:
            self.core.wrench_stream_started()
            self._wrench_sub = create_subscription(self, WrenchStamped, WRENCH_TOPIC, self._on_wrench, WRENCH_QOS)
        elif not wanted and self._wrench_sub is not None:
            self.destroy_subscription(self._wrench_sub)
            self._wrench_sub = None
            self.core.wrench_stream_stopped()

    # ---- parameters -----------------------------------------------------------------------------------------------
    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            self.core.check(candidate_values(self.core.params, CONTROLLER_SPECS, parameters))
        except ConfigurationError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        params = candidate_values(self.core.params, CONTROLLER_SPECS, parameters)
        command = self.core.reconfigure(params, time.monotonic())
        self._states.allow_extra_joints = params['joint_states.allow_extra_joints']
        self._follow_wrench_stream()
        self._publish(command)

    # ---- inputs ---------------------------------------------------------------------------------------------------
    def _on_state_bytes(self, raw: bytes) -> None:
        """What the bytes already tell (our joints named? the stamp) first; the full reading only if needed."""
        core, codec = self.core, self._states
        wall = time.monotonic()
        names = codec.names_present(raw)
        if names == 'none':
            core.foreign_state()
            return
        if names == 'all' and not core.screen_stamp(codec.stamp_ns(raw), wall):
            return
        try:
            ns, q, dq = codec.read(raw)
        except InvalidMessageError as error:
            if error.kind == 'foreign':
                core.foreign_state()
            else:
                core.reject_state(error.kind, str(error), wall)
            return
        if core.steps == 0 and self._command_pub.get_subscription_count() < 1:
            return  # start-up: nobody would hear the answer yet; the simulator sends the state again
        self._publish(core.on_state(ns, q, dq, clock_now_ns(self._clock), wall))

    def _on_reference_bytes(self, raw: bytes) -> None:
        wall = time.monotonic()
        try:
            ns, frame, position, quaternion, velocity, acceleration = self._references.read(raw)
        except InvalidMessageError as error:
            self.core.reject_input('reference', str(error), wall)
            return
        self._publish(self.core.on_reference(ns, frame, position, quaternion, velocity, acceleration, wall))

    def _on_wrench(self, msg) -> None:
        ns, frame, values = WrenchCodec.read_message(msg)
        self._publish(self.core.on_wrench(ns, frame, values, time.monotonic()))

    def _supervise(self) -> None:
        wanted = self._estimate_pub.get_subscription_count() > 0
        if wanted and not self.core.estimate_wanted and not self.core.estimating_every_step:
            self.core.config.estimator.reset()  # it was not fed while nobody listened
        self.core.estimate_wanted = wanted
        self._publish(self.core.tick(time.monotonic()))

    # ---- services -------------------------------------------------------------------------------------------------
    def _on_reset(self, request, response):
        self.core.reset()
        response.success = True
        response.message = f'new episode {self.core.episodes}: laws reset; waiting for the first joint state'
        return response

    def _on_reset_fault(self, request, response):
        response.success, response.message = True, self.core.reset_fault()
        return response


def robot_description_from_topic(timeout_s: float | None = None, context=None):
    """The URDF text on /robot_description (transient local: robot_state_publisher's latched message), or
    ConfigurationError after the timeout. A probe node of the controller's name reads its parameters (so the file's
    impedance_controller section applies) and is gone before the controller starts."""
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    probe = Node('impedance_controller', context=context)
    try:
        wanted = probe.declare_parameter('robot_description_topic', False).value
        if not wanted:
            return None
        timeout = timeout_s if timeout_s is not None else probe.declare_parameter(
            'robot_description_timeout_s', 30.0).value
        received = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)
        probe.create_subscription(String, ROBOT_DESCRIPTION_TOPIC, lambda msg: received.append(msg.data), qos)
        executor = SingleThreadedExecutor(context=probe.context)
        executor.add_node(probe)
        deadline = time.monotonic() + timeout
        while not received and time.monotonic() < deadline and probe.context.ok():
            STOP.check()  # a signal ends the wait (run_node: exit 0)
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        if not received:
            raise ConfigurationError(f'no URDF on {ROBOT_DESCRIPTION_TOPIC} within {timeout:g} s (is '
                                     'robot_state_publisher or the description node running?)')
        return received[0]
    finally:
        probe.destroy_node()


def _controller():
    """The controller node; with robot_description_topic, its model from /robot_description."""
    text = robot_description_from_topic()
    if text is None:
        return ImpedanceControllerNode()
    node = ImpedanceControllerNode(parameter_overrides=[Parameter('robot_description', value=text)])
    node.get_logger().info(f'model from {ROBOT_DESCRIPTION_TOPIC} ({len(text)} characters of URDF)')
    return node


def main(args=None) -> int:
    return run_node(_controller, 'impedance_controller',
                    'Impedance controller node (modes hogan, force_cancel, adaptive).', args)


if __name__ == '__main__':
    raise SystemExit(main())
