"""``simulator``: the simulated arm and wall (``fc_sim.core``) behind the loop's topics, in lockstep or in real time.

Publishes /clock (t_k = k T, when ``publish_clock``), /joint_states (stamp t_k; position, velocity, effort = the torque
being applied) and /wall/wrench (stamp t_k, in base_frame: the force of the arm on the wall); takes
/effort_controller/commands. Services ~/reset (std_srvs/Trigger: back to t = 0 and the initial state, the handshake
again) and ~/pause (std_srvs/SetBool); a latched DiagnosticStatus on ~/status (waiting, handshake, running, paused,
finished, failed) and its health on /diagnostics.

When to publish, which command to apply and when to give up is ``fc_sim.core.lockstep.StepProtocol``'s; the node
publishes, steps the plant (any engine of ``fc_sim.core.plants``), runs the timers and reports. A runaway (a joint
faster than ``max_joint_speed``) stops the run with a DivergenceError naming the time and the state ('failed'). When
``duration_s`` is reached the final state (t = duration) goes out and the node reports 'finished'; the executable then
waits for the subscribers' acknowledgements and exits when ``exit_when_finished``.
"""

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.realtime import apply_realtime_scheduling
from fc_impedance.core.stamps import step_stamp_ns
from fc_impedance.nodes import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    PROGRESS_TOPIC,
    WRENCH_TOPIC,
    PublisherNames,
    log_at,
    run_node,
    wait_for_acks,
)
from fc_impedance.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, key_values
from fc_impedance.nodes.progress import read_progress
from fc_impedance.nodes.qos import (
    CLOCK_PUBLISHER_QOS,
    COMMAND_QOS,
    JOINT_STATE_QOS,
    PROGRESS_READER_QOS,
    STATUS_QOS,
    WRENCH_QOS,
    create_publisher,
    create_subscription,
)
from fc_impedance.nodes.ros_parameters import candidate_values, declare_specs, read_specs
from fc_impedance.nodes.wire import ClockCodec, CommandCodec, JointStateCodec, WrenchCodec
from fc_sim.core.lockstep import ERROR as PROTOCOL_ERROR
from fc_sim.core.lockstep import FAILED, FINISHED, RUNNING, StepProtocol
from fc_sim.core.lockstep import WARN as PROTOCOL_WARN
from fc_sim.core.plants import plane_wall_from_parameters, plant_from_parameters
from fc_sim.core.scenario import SIMULATOR_SPECS

#: Period of the supervisor timer: matching, re-sends, timeouts, status (wall s).
SUPERVISOR_PERIOD_S = 0.02
STATUS_PERIOD_S = 0.5
LEVELS = {PROTOCOL_ERROR: ERROR, PROTOCOL_WARN: WARN}


#: The step protocol's state the node shows as its own (the bring-up, the tests and the executable read them):
#: k (the step about to be applied, its state out), phase, paused, error, the command counts, resends, the real-time
#: counts, started_wall / finished_wall (monotonic), steps (0: unlimited), finished, failed, done.
PROTOCOL_FIELDS = frozenset({
    'k', 'phase', 'paused', 'error', 'commands', 'ignored_commands', 'rejected_commands', 'resends', 'ticks',
    'missed_cycles', 'command_timeouts', 'started_wall', 'finished_wall', 'steps', 'finished', 'failed', 'done'})


class SimulatorNode(Node):
    """Integrates the plant; publishes state, wrench and clock; steps in lockstep or on a wall timer."""

    def __getattr__(self, name):
        if name in PROTOCOL_FIELDS and 'protocol' in self.__dict__:
            return getattr(self.protocol, name)
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    def __init__(self, node_name: str = 'simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_specs(self, SIMULATOR_SPECS)
        params = self._params = read_specs(self, SIMULATOR_SPECS)
        self.timing = params['timing']
        if self.timing == 'lockstep' and not params['publish_clock']:
            raise ConfigurationError('timing lockstep needs publish_clock true: the nodes on sim time follow /clock')
        self._period = 1.0 / params['control_rate_hz']
        self.plant = plant_from_parameters(params)  # ConfigurationError on bad input
        self._initial = (np.asarray(params['initial_positions'], dtype=float),
                         np.asarray(params['initial_velocities'], dtype=float))
        self._logger = self.get_logger()
        if params['publish_clock'] and self.get_parameter('use_sim_time').value:
            # The simulator is the clock: following its own /clock back would cost a message per step and serve
            # nothing (its stamps come from the step count, its timers run on the steady clock).
            self.set_parameters([Parameter('use_sim_time', value=False)])
        self._clock_pub = (create_publisher(self, ClockMsg, CLOCK_TOPIC, CLOCK_PUBLISHER_QOS)
                           if params['publish_clock'] else None)
        self._state_pub = create_publisher(self, JointState, JOINT_STATES_TOPIC, JOINT_STATE_QOS)
        self._wrench_pub = create_publisher(self, WrenchStamped, WRENCH_TOPIC, WRENCH_QOS)
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        self._command_sub = create_subscription(self, Float64MultiArray, COMMAND_TOPIC, self._on_command_bytes,
                                                COMMAND_QOS, raw=True)
        self._publishers = [self._state_pub, self._wrench_pub] + ([self._clock_pub] if self._clock_pub else [])
        self.scheduling = apply_realtime_scheduling(params['realtime.sched_priority'], params['realtime.cpu'])
        for warning in self.scheduling.warnings:
            self._logger.warning(warning)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/pause', self._on_pause)
        self._states = JointStateCodec(params['joint_names'])
        self._wrenches = WrenchCodec(params['base_frame'])
        self._clocks = ClockCodec()
        self._commands = CommandCodec(len(params['joint_names']))
        self._status = DiagnosticStatus(name=self.get_fully_qualified_name(), hardware_id='fc_sim')
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._command_publishers_text = PublisherNames(self, COMMAND_TOPIC)
        self._tick_timer = None
        self.series_log = None
        self._keep_series = False
        self._new_episode(time.monotonic(), quiet=False)
        if self.protocol.pacing is not None:  # lockstep: the pacers' acknowledgements
            self.create_subscription(TimeReference, PROGRESS_TOPIC, self._on_progress, PROGRESS_READER_QOS)
        self.create_timer(SUPERVISOR_PERIOD_S, self._supervise, clock=self._wall_clock)
        self.diagnostics = DiagnosticsPublisher(self, 'fc_sim', self.health)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._logger.info(f"{self.timing} at {params['control_rate_hz']:g} Hz for {params['duration_s']:g} s "
                          f"({self.steps or 'unlimited'} steps); {self.scheduling.describe()}")

    def _new_episode(self, now: float, quiet: bool = True) -> None:
        self.plant.reset(*self._initial)
        if getattr(self, 'protocol', None) is None:
            self.protocol = StepProtocol(self._params, now, self._log, self._command_publishers_text.describe)
        else:
            self.protocol.reset(now, quiet)
        self._last_status = 0.0
        self._timeout_posture = None
        #: Completed (with the phase) when the run is finished or failed: spin_until_future_complete on it.
        self.done_future = Future()
        if self._keep_series:
            self.series_log = {}

    def _log(self, level: str, text: str) -> None:
        log_at(self._logger, level, text)

    # ---- what the bring-up, tests and the executable read ----------------------------------------------------------
    @property
    def should_exit(self) -> bool:
        return self.done and self._params['exit_when_finished']

    def keep_series(self) -> None:
        """Keep what every published step carries (``series_log``: stamp ns -> q, q', applied torque, force), this
        episode's: an in-process bring-up takes its time series from here instead of decoding every message again."""
        self._keep_series = True
        if self.series_log is None:
            self.series_log = {}

    def latency_stats_us(self) -> dict:
        return self.protocol.latency_stats_us()

    # ---- parameters -----------------------------------------------------------------------------------------------
    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            params = candidate_values(self._params, SIMULATOR_SPECS, parameters)
            if any(parameter.name.startswith('wall.') for parameter in parameters):
                self.plant.check_wall(plane_wall_from_parameters(params))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        params = candidate_values(self._params, SIMULATOR_SPECS, parameters)
        if any(parameter.name.startswith('wall.') for parameter in parameters):
            self.plant.set_wall(plane_wall_from_parameters(params))
        self._params = self.protocol.params = params
        self.plant.max_joint_speed = params['max_joint_speed']

    # ---- stepping -------------------------------------------------------------------------------------------------
    def _publish_step(self) -> None:
        """Wrench, state and clock of step k. The wrench goes first: Hogan's step, which starts with the state, then
        never waits for a wrench this process was stopped before sending (a busy machine). The clock goes last: its
        readers (the trajectory node, the TimeSources) are off the path state -> command, the trajectory node having
        published the reference for t_k on an earlier tick; not deferred in real time either: the controller's age
        check reads clock - stamp."""
        protocol, plant = self.protocol, self.plant
        ns = step_stamp_ns(protocol.k, protocol.rate)
        q, dq, wrench = plant.sample()
        applied = protocol.applied
        if self.series_log is not None:
            self.series_log[ns] = (*q, *dq, *applied, *wrench[:3])
        self._wrench_pub.publish(self._wrenches.write(ns, wrench[:3], wrench[3:]))  # the moment about the tool
        self._state_pub.publish(self._states.write(ns, q, dq, applied))
        if self._clock_pub is not None:
            self._clock_pub.publish(self._clocks.write(ns))
        protocol.published(time.monotonic(), time.perf_counter_ns())

    def _advance(self, tau) -> None:
        """Apply ``tau`` (one torque per joint) over one period, then publish the next step or finish."""
        protocol = self.protocol
        try:
            self.plant.step(tau, self._period)
        except FcImpedanceError as error:  # DivergenceError
            cause = (f'no command since step {protocol.timeout_since_k} (fallback {protocol.fallback_text()}): '
                     if protocol.in_timeout else '')  # name the cause: the controller went silent, not the gains
            self._fail(f'{cause}{error}')
            return
        if protocol.stepped(tau, time.monotonic()):  # else held for the pacers: _on_progress or _supervise
            self._publish_next()

    def _publish_next(self) -> None:
        """Publish the step just advanced to, then finish or start the wall-clock ticks."""
        protocol = self.protocol
        finished, start_ticks = protocol.going_out(time.monotonic())
        self._publish_step()
        if finished:
            self._stop_ticks()
            q, dq, _ = self.plant.sample()
            # The final state to the last digit (repr): a record of where the run ended that needs no subscriber.
            self.get_logger().info(f"final state: q = [{', '.join(map(repr, q))}] rad, "
                                   f"q' = [{', '.join(map(repr, dq))}] rad/s")
            self.publish_status()
            self.done_future.set_result(FINISHED)
        elif start_ticks:
            self._start_ticks()

    def _fail(self, message: str) -> None:
        self.protocol.fail(message)
        self._stop_ticks()
        self._logger.error(message)
        self.publish_status()
        self.done_future.set_result(FAILED)

    def _start_ticks(self) -> None:
        """Real time: the wall-clock timer steps the plant from now on, the last command held."""
        self.protocol.start_ticks(time.monotonic())
        self._tick_timer = self.create_timer(self._period, self._tick, clock=self._wall_clock)

    def _stop_ticks(self) -> None:
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None

    def _tick(self) -> None:
        """Real time: one period with the last command held (the fallback once it is older than the timeout)."""
        protocol = self.protocol
        action = protocol.tick(time.monotonic())
        if not action:
            return
        if action == 'timeout':
            self._timeout_posture = tuple(self.plant.joint_state()[0])
            self.publish_status()
        if action == 'command':
            self._advance(protocol.command)
            return
        q, dq = self.plant.joint_state()
        self._advance(protocol.fallback_torque(q, dq, self.plant.holding_torque(), self._timeout_posture))

    # ---- pacing ---------------------------------------------------------------------------------------------------
    def _on_progress(self, msg) -> None:
        self.protocol.on_progress(*read_progress(msg))
        self._release_held_step()

    def _release_held_step(self) -> None:
        if self.protocol.release_held(time.monotonic())[1]:
            self._publish_next()

    # ---- commands -------------------------------------------------------------------------------------------------
    def _on_command_bytes(self, raw: bytes) -> None:
        try:
            data, tag = self._commands.read(raw)
        except FcImpedanceError as error:
            self.protocol.reject(f'unreadable message on {COMMAND_TOPIC}: {error}', time.monotonic())
            return
        self._on_command(data, tag)

    def _on_command(self, data: tuple, tag) -> None:
        protocol = self.protocol
        now = time.monotonic()
        action = protocol.judge_command(data, tag, now, self._step_zero_acked, self._command_sub.get_publisher_count)
        if protocol.started:
            if protocol.ticks_from_now:
                self._start_ticks()
            self.publish_status()
        if action == 'apply':
            self._advance(data)
        elif action == 'store':
            protocol.store(data, now, time.perf_counter_ns())
        elif action == 'foreign' and protocol.foreign_reported:
            self.publish_status()  # as often as the report (a flood of them is throttled)

    @property
    def last_foreign(self) -> str:
        """The last foreign command and the topic's publishers ('' before any), for the log and the status."""
        return self.protocol.foreign_text(self._command_publishers_text.describe())

    def _step_zero_acked(self) -> bool:
        """Every matched subscriber acknowledged what was published (step 0, during the handshake)."""
        return all(publisher.wait_for_all_acked(Duration(seconds=0)) for publisher in self._publishers)

    # ---- supervisor -----------------------------------------------------------------------------------------------
    def _supervise(self) -> None:
        protocol = self.protocol
        now = time.monotonic()
        action = protocol.supervise(now, self._state_pub.get_subscription_count(),
                                    self._command_sub.get_publisher_count(), self._step_zero_acked)
        if action == 'publish':
            self._publish_step()
            if protocol.phase == RUNNING or protocol.resends == 0:
                self.publish_status()
        elif action == 'pacers':
            self._release_held_step()  # after pacing_timeout_s without a word from a pacer, without it
        elif action == 'start':
            command, protocol.gated_command = protocol.gated_command, None
            self._on_command(*command)  # every subscriber has step 0: start on the command that came in
        elif action == 'fail':
            self._fail(protocol.error)
        if now - self._last_status >= STATUS_PERIOD_S:
            self.publish_status()

    # ---- services -------------------------------------------------------------------------------------------------
    def _on_reset(self, request, response):
        self._stop_ticks()
        self._new_episode(time.monotonic())
        self._logger.info('reset: back to t = 0 and the initial state')
        self.publish_status()
        response.success, response.message = True, 'reset to t = 0; waiting for the controller'
        return response

    def _on_pause(self, request, response):
        pause = bool(request.data)
        if pause == self.paused:
            response.success, response.message = True, 'already paused' if pause else 'already running'
            return response
        held = self.protocol.pause(pause, time.monotonic())
        if held is not None:
            self._advance(held)
        self._logger.info('paused' if pause else 'resumed')
        self.publish_status()
        response.success, response.message = True, 'paused' if pause else 'resumed'
        return response

    def flush(self, timeout_sec: float = 2.0) -> bool:
        """Wait until the subscribers have acknowledged what was published (before the process exits); a signal
        ends the wait."""
        return wait_for_acks([*self._publishers, self._status_pub], timeout_sec)

    # ---- status ---------------------------------------------------------------------------------------------------
    def status_values(self) -> dict:
        return self.protocol.status_values(time.monotonic(), self._command_publishers_text.describe())

    def health(self):
        """(level, message, values) of the simulator (~/status and /diagnostics)."""
        level, message, values = self.protocol.health(time.monotonic(), self._command_publishers_text.describe())
        return LEVELS.get(level, OK), message, values

    def publish_status(self) -> None:
        status = self._status
        status.level, status.message, values = self.health()
        status.values = key_values(values)
        self._status_pub.publish(status)
        self._last_status = time.monotonic()


def _flush_at_exit(node) -> None:
    """The final state and status reach their subscribers before the process ends (the run ended by itself)."""
    if node.should_exit:
        node.flush()


def main(args=None) -> int:
    return run_node(SimulatorNode, 'simulator', 'Simulated arm against a wall (lockstep or real time).', args,
                    keep_going=lambda node: not node.should_exit, at_end=_flush_at_exit,
                    exit_code=lambda node: 1 if node.failed else 0)


if __name__ == '__main__':
    raise SystemExit(main())
