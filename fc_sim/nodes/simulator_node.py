"""``simulator``: the simulated arm and wall (fc_sim.core) behind the ROS contract of design.md § 3.

Publishes /clock (t_k = k T, when ``publish_clock``), /joint_states (stamp t_k; position, velocity, effort = the
torque being applied) and /wall/wrench (stamp t_k, frame world); takes /effort_controller/commands; services
~/reset (std_srvs/Trigger: back to t = 0 and the initial state, handshake again) and ~/pause (std_srvs/SetBool);
a latched DiagnosticStatus on ~/status (waiting, running, paused, finished, failed) and its health on /diagnostics
(1 Hz wall: OK, WARN on a command timeout or rejected commands, ERROR when the run failed).

Malformed commands (not 2 values, or a value that is NaN or infinite) are rejected: counted (``rejected_commands``),
logged (throttled), never applied; in lockstep the simulator goes on waiting for a valid command for the step. The
plant never integrates a non-finite state: a runaway (a joint faster than ``max_joint_speed``) stops the run with a
DivergenceError naming the time and the state ('failed').

Timing (parameter ``timing``):
- lockstep: after publishing step k the simulator waits for the command; on its arrival it applies it with
  zero-order hold (ArmPlant.step over one period, ``physics_substeps`` RK4 steps) and publishes step k+1 from the
  subscription callback. This is the sequence of fc_sim.core.runner.run_scenario, so the numbers are the offline
  runner's. No command within ``lockstep_timeout_s`` (wall) fails the run with an error naming topic and step.
- realtime: a wall-clock timer at control_rate_hz steps the plant with the last command held; a command older than
  ``command_timeout_s`` is replaced by zero torque (reported once per timeout episode). Latency state -> command and
  cycles without a fresh command are measured. /clock t_k goes out right after state k, as in lockstep: the
  controller judges a state's age as clock - stamp, and a clock deferred until the command is in read every delay
  one period short (a sustained 2 ms delay read 1 ms and was never judged; bench_realtime_processes).
  The first ``realtime_warmup_s`` of sim time step on their commands, as in lockstep: the first messages between
  processes take milliseconds, and one command held that long in the initial transient makes the plant diverge.
Real-time scheduling: ``realtime.sched_priority`` / ``realtime.cpu`` (fc_impedance.core.realtime), applied to every
thread of the process once the node exists; a refusal by the OS is one WARN line.
Commands from one controller: the controller tags each command with the stamp of the state it answers
(fc_impedance.nodes.messages, Command). In lockstep (and warm-up) a step applies one answer newer than the last one
applied (the pending step's own; an older state's under an injected delay) or the fault injector's hold for the
pending step; an answer applied already (re-sent) is ``stale_commands``; an untagged command once
paired, or one tagged for a step not yet published, is another publisher's: ``foreign_commands``, never applied,
WARN naming the topic's publishers (a fault, ERROR, in real time). A controller that does not tag its commands
(any third-party one) is applied as it comes, as before: nothing tells two such publishers apart.
Start-up, both modes: wait until /joint_states has ``wait_for_subscribers`` matched subscriptions and the command
topic a matched publisher, publish step 0 and re-send it every RESEND_PERIOD_S until the first command arrives
(discovery may have matched only one direction). When duration_s is reached the simulator publishes the final state
(t = duration), stops stepping and reports 'finished' (``finished``; the executable then waits for the subscribers'
acknowledgements and exits when ``exit_when_finished``).
"""

import math
import time
from collections import deque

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
from fc_impedance.core.parameters import arm_from_parameters, uses_urdf
from fc_impedance.core.realtime import apply_realtime_scheduling
from fc_impedance.nodes import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    PROGRESS_TOPIC,
    WRENCH_TOPIC,
    LineThrottle,
    PublisherNames,
    run_node,
    wait_for_acks,
)
from fc_impedance.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, key_values
from fc_impedance.nodes.messages import (
    ClockWriter,
    JointStateVectorWriter,
    JointStateWriter,
    WrenchVectorWriter,
    WrenchWriter,
    read_serialized_command,
    step_stamp_ns,
)
from fc_impedance.nodes.progress import read_progress
from fc_impedance.nodes.qos import (
    CLOCK_PUBLISHER_QOS,
    COMMAND_QOS,
    JOINT_STATE_QOS,
    PROGRESS_QOS,
    STATUS_QOS,
    WRENCH_QOS,
    create_publisher,
    create_subscription,
)
from fc_impedance.nodes.ros_parameters import candidate_values, declare_specs, read_specs
from fc_sim.core.contact import Wall
from fc_sim.core.pacing import LockstepPacing, step_of_stamp
from fc_sim.core.plant import ArmPlant
from fc_sim.core.scenario import SIMULATOR_SPECS, plant_from_parameters

#: Re-send period of step 0 during the start-up handshake (wall s).
RESEND_PERIOD_S = 0.1
#: Lockstep, running: a step unanswered this long (wall s) is re-sent, as often, until lockstep_timeout_s.
PENDING_RESEND_S = 0.25
#: The run starts once every subscriber acknowledged step 0, or this long (wall s) after it was first published.
START_ACK_TIMEOUT_S = 5.0
#: Period of the supervisor timer: matching, re-sends, timeouts, status (wall s).
SUPERVISOR_PERIOD_S = 0.02
STATUS_PERIOD_S = 0.5
#: After a reset, commands arriving within this time are from the old episode and are dropped (wall s).
RESET_QUIET_S = 0.1
#: Latency samples kept (the most recent; real time).
LATENCY_SAMPLES = 100_000

WAITING, HANDSHAKE, RUNNING, FINISHED, FAILED = 'waiting', 'handshake', 'running', 'finished', 'failed'


class SimulatorNode(Node):
    """Integrates the plant; publishes state, wrench and clock; steps in lockstep or on a wall timer."""

    def __init__(self, node_name: str = 'simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_specs(self, SIMULATOR_SPECS)
        self._params = read_specs(self, SIMULATOR_SPECS)
        params = self._params
        self.timing = params['timing']
        self._lockstep = self.timing == 'lockstep'
        if self.timing == 'lockstep' and not params['publish_clock']:
            raise ConfigurationError('timing lockstep needs publish_clock true: the nodes on sim time follow /clock')
        self._rate = params['control_rate_hz']
        self._steps = int(round(params['duration_s'] * self._rate))
        self._period = 1.0 / self._rate
        self._warmup_steps = 0 if self._lockstep else int(round(params['realtime_warmup_s'] * self._rate))
        self._substeps = params['physics_substeps']
        self._joints = len(params['joint_names'])
        #: Any arm from its URDF, or the mujoco engine (issue 9/10): the Plant interface over arrays; else the paper's
        #: closed-form arm on its plain-float fast path.
        self._generic = uses_urdf(params) or params['engine'] != 'builtin'
        self._arm = None if self._generic else arm_from_parameters(params, 'arm')
        self._wall = None if self._generic else self._build_wall(params)
        self._q0, self._dq0 = self._initial_state(params)
        self._plant_template = plant_from_parameters(params) if self._generic else None  # bad input fails here
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        if params['publish_clock'] and self.get_parameter('use_sim_time').value:
            # The simulator is the clock: following its own /clock back would cost a message per step and serve
            # nothing (its stamps come from the step count, its timers run on the steady clock).
            self.set_parameters([Parameter('use_sim_time', value=False)])

        self._clock_pub = (create_publisher(self, ClockMsg, CLOCK_TOPIC, CLOCK_PUBLISHER_QOS)
                           if params['publish_clock'] else None)
        self._state_pub = create_publisher(self, JointState, JOINT_STATES_TOPIC, JOINT_STATE_QOS)
        self._wrench_pub = create_publisher(self, WrenchStamped, WRENCH_TOPIC, WRENCH_QOS)
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        # Serialized: the efforts and the step tag read from the bytes (rclpy's conversion costs ~8 us a command).
        self._command_sub = create_subscription(self, Float64MultiArray, COMMAND_TOPIC, self._on_serialized_command,
                                                COMMAND_QOS, raw=True)
        self.scheduling = apply_realtime_scheduling(params['realtime.sched_priority'], params['realtime.cpu'])
        for warning in self.scheduling.warnings:
            self.get_logger().warning(warning)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/pause', self._on_pause)
        self._clock_writer = ClockWriter()
        if self._generic:
            self._state_writer = JointStateVectorWriter(params['joint_names'])
            self._wrench_writer = WrenchVectorWriter(params['base_frame'])
        else:
            self._state_writer = JointStateWriter(params['joint_names'])
            self._wrench_writer = WrenchWriter()
        self._status = DiagnosticStatus(name=self.get_fully_qualified_name(), hardware_id='fc_sim')
        self._tick_timer = None
        self._keep_series = False
        # Lockstep: no step more than pacing_window ahead of a pacer (fc_sim.core.pacing); real time waits for none.
        self._pacing = (LockstepPacing(params['pacing_window'], params['pacing_timeout_s']) if self._lockstep
                        else None)
        if self._pacing is not None:
            self.create_subscription(TimeReference, PROGRESS_TOPIC, self._on_progress, PROGRESS_QOS)
        self._reset_state()
        self.create_timer(SUPERVISOR_PERIOD_S, self._supervise, clock=self._wall_clock)
        self.diagnostics = DiagnosticsPublisher(self, 'fc_sim', self.health)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(f"{self.timing} at {self._rate:g} Hz for {params['duration_s']:g} s "
                               f"({self.steps or 'unlimited'} steps); {self.scheduling.describe()}")

    # ---- configuration --------------------------------------------------------------------------------------------
    @staticmethod
    def _build_wall(params) -> Wall:
        return Wall(params['wall.point'][0], params['wall.stiffness'], params['wall.damping'])

    @staticmethod
    def _initial_state(params):
        q0, dq0 = params['initial_positions'], params['initial_velocities']
        joints = len(params['joint_names'])
        for name, value in (('initial_positions', q0), ('initial_velocities', dq0)):
            if len(value) != joints:
                raise ConfigurationError(f'simulator parameter {name} needs {joints} values (one per joint of '
                                         f'joint_names), got {value!r}')
        return q0, dq0

    @property
    def steps(self) -> int:
        """Steps of the scenario (0: unlimited)."""
        return self._steps

    def _validate_parameters(self, parameters) -> SetParametersResult:
        if self._generic and any(parameter.name.startswith('wall.') for parameter in parameters):
            return SetParametersResult(successful=False, reason='the wall of a URDF/mujoco plant is built at start: '
                                                                'set wall.* in the parameter file and restart')
        try:
            if not self._generic:
                self._build_wall(candidate_values(self._params, SIMULATOR_SPECS, parameters))
            else:
                candidate_values(self._params, SIMULATOR_SPECS, parameters)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        params = candidate_values(self._params, SIMULATOR_SPECS, parameters)
        self._params = params
        self._steps = int(round(params['duration_s'] * self._rate))
        if not self._generic:
            self._wall = self._build_wall(params)
            self.plant.wall = self._wall
        self.plant.max_joint_speed = params['max_joint_speed']

    # ---- state ----------------------------------------------------------------------------------------------------
    def _reset_state(self) -> None:
        params = self._params
        if self._generic:
            self.plant = self._plant_template
            self.plant.reset(self._q0, self._dq0)
        else:
            self.plant = ArmPlant(self._arm, self._wall, self._q0, self._dq0, params['max_joint_speed'])
        self.k = 0
        self.phase = WAITING
        self.paused = False
        self._held_for_pacers = False   # step k is advanced to but not published: a pacer is behind
        if self._pacing is not None:
            self._pacing.restart()
        self.error = ''
        self._applied = (0.0,) * self._joints
        self._held = None               # lockstep: command received while paused
        self._created = time.monotonic()
        self._not_before = 0.0          # no step 0 before this (after a reset)
        self._first_sent = 0.0
        self._last_sent = 0.0
        self._last_publish = 0.0        # monotonic time of the last state published
        self._step_since = 0.0          # monotonic time step k was first published (lockstep timeout)
        self.pending_resends = 0        # re-sends of the current step (a controller restarted mid-run)
        self.waiting_episodes = 0
        self._command_publishers = 0    # matched on the command topic at the last supervisor check
        self._controller_left = False   # they dropped since the last answered step
        self._last_publish_ns = 0       # perf_counter_ns of the same (latency)
        self._last_status = 0.0
        # Real time.
        self._command = (0.0,) * self._joints
        self._command_time = 0.0
        self._fresh = False
        self._answered = True
        self._in_timeout = False
        # Statistics.
        self.commands = 0
        self.ignored_commands = 0
        self.rejected_commands = 0
        self.last_rejection = ''
        self._last_reject_wall = -math.inf
        self._reject_log = LineThrottle()  # one line a second (rclpy's throttle is too dear for a flood)
        # Pairing (module docstring: Commands from one controller).
        self._paired = False             # a command tagged with the step it answers was applied
        self._gated_command = None       # the first command, held until every subscriber has step 0
        self._gate_warned = False
        self.start_gate_waits = 0
        self._last_answer_ns = -1        # stamp the last applied answer was tagged with
        self.foreign_commands = 0        # untagged commands once paired, or tagged for a step not yet published
        self.stale_commands = 0          # tagged for a step already applied (a re-sent answer): ignored
        self._last_foreign = None          # (tag, pending stamp) of the last foreign command
        self._foreign_log = LineThrottle()    # one line a second about them
        self._command_publishers_text = PublisherNames(self, COMMAND_TOPIC)
        self._last_foreign_seen = -math.inf
        self.resends = 0
        self.missed_cycles = 0
        self.ticks = 0
        self.command_timeouts = 0
        self.latencies_ns = deque(maxlen=LATENCY_SAMPLES)
        self.started_wall = None         # monotonic time of the first command (stepping starts)
        self.finished_wall = None
        #: Completed (with the phase) when the run is finished or failed: spin_until_future_complete on it.
        self.done_future = Future()
        #: With keep_series(): stamp ns -> (q1, q2, dq1, dq2, applied tau1, tau2, Fx, Fy) of every step published.
        self.series_log = {} if self._keep_series else None

    def keep_series(self) -> None:
        """Keep what every published step carries (``series_log``, this episode's): an in-process bring-up takes its
        time series from here instead of decoding every message again in a Python subscriber."""
        self._keep_series = True
        if self.series_log is None:
            self.series_log = {}

    @property
    def finished(self) -> bool:
        return self.phase == FINISHED

    @property
    def failed(self) -> bool:
        return self.phase == FAILED

    @property
    def done(self) -> bool:
        return self.phase in (FINISHED, FAILED)

    @property
    def should_exit(self) -> bool:
        return self.done and self._params['exit_when_finished']

    def _fail(self, message: str) -> None:
        self.error = message
        self.phase = FAILED
        self._stop_ticks()
        self.get_logger().error(message)
        self.publish_status()
        self.done_future.set_result(FAILED)

    def _finish(self) -> None:
        self.phase = FINISHED
        self.finished_wall = time.monotonic()
        self._stop_ticks()
        paced = (f'; {self._pacing.waits} step(s) waited for pacers ({", ".join(self._pacing.pacers) or "none left"}'
                 f', {self._pacing.dropped_total} dropped)' if self._pacing is not None and self._pacing.waits else '')
        self.get_logger().info(f'finished at t = {self.k * self._period:.6g} s after {self.k} steps{paced}')
        self.publish_status()
        self.done_future.set_result(FINISHED)

    def _stop_ticks(self) -> None:
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None

    # ---- publishing -----------------------------------------------------------------------------------------------
    def _publish_step(self) -> None:
        """State, wrench and clock of step k.

        The clock goes last: its readers (the trajectory node, the TimeSources) are not on the path state -> command,
        since the trajectory node published the reference for t_k on an earlier tick, and in one process the executor
        handles events in order. Not deferred in real time either: the controller's age check reads clock - stamp."""
        ns = step_stamp_ns(self.k, self._rate)
        plant = self.plant
        log = self.series_log
        if self._generic:
            # As floats once: the log and the three writers then take no numpy scalars.
            q, dq, force = plant.position.tolist(), plant.velocity.tolist(), plant.contact_force().tolist()
            if log is not None:
                log[ns] = (*q, *dq, *self._applied, *force)
            self._state_pub.publish(self._state_writer.fill(ns, q, dq, self._applied))
            self._wrench_pub.publish(self._wrench_writer.fill(ns, force))
        else:
            fx, fy = plant.contact_wrench_scalars()
            if log is not None:
                log[ns] = (plant.q1, plant.q2, plant.dq1, plant.dq2, *self._applied, fx, fy)
            self._state_pub.publish(self._state_writer.fill(ns, plant.q1, plant.q2, plant.dq1, plant.dq2,
                                                            *self._applied))
            self._wrench_pub.publish(self._wrench_writer.fill(ns, fx, fy))
        if self._clock_pub is not None:
            self._clock_pub.publish(self._clock_writer.fill(ns))
        self._last_publish = time.monotonic()
        self._last_publish_ns = time.perf_counter_ns()
        self._answered = False

    def _advance(self, *tau) -> None:
        """Apply the torques (one per joint) over one period, then publish the next step or finish."""
        try:
            if self._generic:
                self.plant.step(np.array(tau), self._period)
            else:
                self.plant.step(tau[0], tau[1], self._period, self._substeps)
        except FcImpedanceError as error:  # DivergenceError
            if self._in_timeout:  # name the cause: the controller went silent, not the gains
                self._fail(f'no command since step {self._timeout_since_k} (fallback {self._fallback_text()}): '
                           f'{error}')
            else:
                self._fail(str(error))
            return
        self._applied = tau
        self.k += 1
        self._step_since = time.monotonic()  # a new step: its wait (lockstep timeout, re-sends) starts now
        if self.pending_resends:
            self.get_logger().info(f'step {self.k - 1} answered after {self.pending_resends} re-send(s): running')
        self._controller_left = False  # publisher changes count from here on
        self.pending_resends = 0
        if self._pacing is not None and not self._pacing.may_publish(self.k, self._step_since):
            self._held_for_pacers = True  # published by _release_held_step once they have caught up
            return
        self._publish_next()

    def _publish_next(self) -> None:
        """Publish the step just advanced to, then finish or start the wall-clock ticks."""
        finished = self._steps and self.k >= self._steps
        warming_up = self.k <= self._warmup_steps
        self._publish_step()
        if finished:
            self._finish()
        elif warming_up and self.k == self._warmup_steps:
            self._start_ticks()

    # ---- pacing ---------------------------------------------------------------------------------------------------
    def _on_progress(self, msg) -> None:
        name, stamp, released = read_progress(msg)
        if released:
            self._pacing.release(name)
        elif self._pacing.acknowledge(name, step_of_stamp(stamp, self._rate)):
            self.get_logger().info(f'pacer {name} has caught up: the run waits for it again')
        self._release_held_step()

    def _release_held_step(self) -> None:
        now = time.monotonic()
        for name in self._pacing.overdue(now):
            self.get_logger().warning(f'pacer {name} took no step for {self._pacing.timeout_s:g} s while step '
                                      f'{self.k} waited for it: going on without it (it may lose messages)')
        if self._held_for_pacers and self._pacing.may_publish(self.k, now):
            self._held_for_pacers = False
            self._step_since = now  # the wait for the controller starts now
            self._publish_next()

    # ---- commands -------------------------------------------------------------------------------------------------
    def _reject_command(self, reason: str) -> None:
        self.rejected_commands += 1
        self.last_rejection = reason
        self._last_reject_wall = time.monotonic()
        then = f'still waiting for the command of step {self.k}' if self._lockstep else 'holding the last one'
        if self._reject_log.ready():
            self.get_logger().warning(f'rejected command ({self.rejected_commands} in all): {reason}; {then}')

    def _on_serialized_command(self, raw: bytes) -> None:
        try:
            data, tag = read_serialized_command(raw)
        except FcImpedanceError as error:
            self._reject_command(f'unreadable message on {COMMAND_TOPIC}: {error}')
            return
        self._on_command_values(data, tag)

    def _on_command_values(self, data: tuple, tag) -> None:
        if len(data) != self._joints:
            self._reject_command(f'{len(data)} values on {COMMAND_TOPIC} (need {self._joints}, joint order of '
                                 'joint_names)')
            return
        if not math.isfinite(sum(data)):
            self._reject_command(f'non-finite effort {list(data)} on {COMMAND_TOPIC}')
            return
        if self.phase == HANDSHAKE and not self._step_zero_delivered():
            self._gated_command = (data, tag)  # a reader that has not matched us yet would lose the first steps
            return
        if tag is not None or self._paired:
            expected = step_stamp_ns(self.k, self._rate)
            if tag is None or tag[1] > expected:
                self._foreign_command(tag, expected)
                return
            kind, stamp = tag
            if self._lockstep or self.k < self._warmup_steps:
                # An answer newer than the last one applied (older than the pending step under a delay d), or a
                # hold for the pending step itself; anything else was applied already (a re-sent answer).
                if (stamp <= self._last_answer_ns) if kind == 'answer' else (stamp != expected):
                    self.stale_commands += 1
                    return
            if kind == 'answer':
                self._last_answer_ns = stamp
            self._paired = True
        phase = self.phase
        if phase == RUNNING:
            pass
        elif phase == HANDSHAKE:
            self._start_running()
        else:
            self.ignored_commands += 1
            return
        self.commands += 1
        if self._lockstep or self.k < self._warmup_steps:
            if self.paused:
                self._held = data
            else:
                self._advance(*data)
            return
        now = time.perf_counter_ns()
        if not self._answered:
            self.latencies_ns.append(now - self._last_publish_ns)
            self._answered = True
        self._command = data
        self._command_time = time.monotonic()
        self._fresh = True
        if self._in_timeout:
            self._in_timeout = False
            self.get_logger().info('commands are back')

    def _foreign_command(self, tag, expected: int) -> None:
        """A command from another publisher than the paired controller: counted, reported, never applied."""
        self.foreign_commands += 1
        self._last_foreign = (tag, expected)
        self._last_foreign_seen = time.monotonic()
        if self._foreign_log.ready():
            if self._lockstep:
                self.get_logger().warning(f'ignored {self.foreign_commands} foreign command(s): {self.last_foreign}')
            else:
                self.get_logger().error(f'fault: a second publisher commands the arm ({self.foreign_commands} '
                                        f'foreign command(s) ignored): {self.last_foreign}')
            self.publish_status()

    @property
    def last_foreign(self) -> str:
        """The last foreign command and the topic's publishers ('' before any), for the log and the status."""
        if self._last_foreign is None:
            return ''
        tag, expected = self._last_foreign
        what = ('a command without the step tag while paired with a controller that tags them' if tag is None
                else f'a command for t = {tag[1] / 1e9:.6g} s, a step not yet published (now {expected / 1e9:.6g} s)')
        return f'{what}; {COMMAND_TOPIC} has {self._command_publishers_text.describe()}'

    def _step_zero_delivered(self) -> bool:
        """Every matched subscriber acknowledged step 0 (or the start gate timed out, with a WARN).

        The simulator sees a subscriber as soon as its own side of discovery matched it; the subscriber may match
        the simulator later, and a reliable reader drops what comes before: once it matches, only what is still in
        the publisher's history (100 messages) can be repaired. So the run starts when step 0 is acknowledged, at
        most START_ACK_TIMEOUT_S after it was first published (a reader that never acknowledges, such as one of a
        process killed moments ago, must not stop the run)."""
        publishers = [self._state_pub, self._wrench_pub] + ([self._clock_pub] if self._clock_pub else [])
        if all(publisher.wait_for_all_acked(Duration(seconds=0)) for publisher in publishers):
            return True
        if time.monotonic() - self._first_sent < START_ACK_TIMEOUT_S:
            self.start_gate_waits += 1
            return False
        if not self._gate_warned:
            self._gate_warned = True
            self.get_logger().warning(f'step 0 not acknowledged by every subscriber of {JOINT_STATES_TOPIC} within '
                                      f'{START_ACK_TIMEOUT_S:g} s: starting; a late subscriber may miss the first '
                                      'steps')
        return True

    def _start_running(self) -> None:
        self.phase = RUNNING
        self.started_wall = time.monotonic()
        self._command_publishers = self._command_sub.get_publisher_count()  # changes count from here on
        warmup = (f' (the first {self._warmup_steps} steps on their commands, then on the wall clock)'
                  if self._warmup_steps else '')
        self.get_logger().info(f'first command after {self.resends} re-send(s) of step 0: running{warmup}')
        if self.timing == 'realtime' and not self._warmup_steps:
            self._start_ticks()
        self.publish_status()

    def _start_ticks(self) -> None:
        """Real time: the wall-clock timer steps the plant from now on, the last command held."""
        self._command = self._applied  # held until the command for the state just published arrives
        self._command_time = time.monotonic()
        self._fresh = True
        self._tick_timer = self.create_timer(self._period, self._tick, clock=self._wall_clock)

    def _tick(self) -> None:
        """Real time: one period with the last command held (zero torque once it is older than the timeout)."""
        if self.paused or self.phase != RUNNING:
            return
        self.ticks += 1
        if not self._fresh:
            self.missed_cycles += 1
        self._fresh = False
        tau = self._command
        if time.monotonic() - self._command_time > self._params['command_timeout_s']:
            if not self._in_timeout:
                self._in_timeout = True
                self.command_timeouts += 1
                self._timeout_since_k = self.k
                self._timeout_posture = tuple(self._positions())
                self.get_logger().error(
                    f"no command on {COMMAND_TOPIC} since step {self.k} (t = {self.k * self._period:.6g} s; "
                    f"timeout {self._params['command_timeout_s']:g} s): fallback {self._fallback_text()} active until "
                    'commands return')
                self.publish_status()
            tau = self._fallback_torque()
        self._advance(*tau)

    def _fallback_text(self) -> str:
        kind = self._params['command_fallback']
        if kind == 'zero':
            return 'zero (no torque, on request)'
        damping = self._params['command_fallback_damping']
        text = f"{kind} (the plant's gravity minus {damping:g} N m s/rad of joint damping"
        if kind == 'position':
            text += f", a {self._params['command_fallback_stiffness']:g} N m/rad spring to the posture at the timeout"
        return text + ')'

    def _positions(self):
        plant = self.plant
        return plant.position if self._generic else (plant.q1, plant.q2)

    def _fallback_torque(self) -> tuple:
        """What a real arm's controller does when its commands stop: hold it against its own gravity, damped."""
        params = self._params
        kind = params['command_fallback']
        if kind == 'zero':
            return (0.0,) * self._joints
        plant = self.plant
        if self._generic:
            q, dq = plant.position, plant.velocity
            gravity = (plant.robot.gravity_torque(q) if hasattr(plant, 'robot')
                       else plant.bias_torque() + 0.0 * dq)  # MuJoCo: its own bias forces
        else:
            q, dq = np.array([plant.q1, plant.q2]), np.array([plant.dq1, plant.dq2])
            gravity = np.array(self._arm.dynamics_scalars(plant.q1, plant.q2, 0.0, 0.0)[5:7])
        tau = gravity - params['command_fallback_damping'] * dq
        if kind == 'position':
            tau = tau - params['command_fallback_stiffness'] * (q - np.asarray(self._timeout_posture))
        return tuple(float(v) for v in tau)

    # ---- supervisor: start-up, re-sends, timeouts, status ---------------------------------------------------------
    def _supervise(self) -> None:
        now = time.monotonic()
        phase = self.phase
        if phase == WAITING:
            if now < self._not_before:
                pass
            elif (self._state_pub.get_subscription_count() >= self._params['wait_for_subscribers']
                  and self._command_sub.get_publisher_count() >= 1):
                self.phase = HANDSHAKE
                self._publish_step()
                self._first_sent = self._last_sent = now
                self.publish_status()
            else:
                limit = self._params['startup_timeout_s']
                if limit > 0.0 and now - self._created > limit:
                    self._fail(f"no controller matched within {limit:g} s: {JOINT_STATES_TOPIC} has "
                               f"{self._state_pub.get_subscription_count()} of the "
                               f"{self._params['wait_for_subscribers']} subscriber(s) it waits for, {COMMAND_TOPIC} "
                               f"{self._command_sub.get_publisher_count()} publisher(s)")
        elif phase == HANDSHAKE:
            limit = self._params['lockstep_timeout_s']
            if self._gated_command is not None and self._step_zero_delivered():
                command, self._gated_command = self._gated_command, None
                self._on_command_values(*command)  # every subscriber has step 0: start on the command that came in
            elif now - self._first_sent > limit:
                self._fail(f'no command on {COMMAND_TOPIC} for step 0 (t = 0 s) within {limit:g} s of publishing '
                           f'it ({self.resends} re-sends): is the controller running and getting {JOINT_STATES_TOPIC}'
                           ' and /reference?')
            elif now - self._last_sent >= RESEND_PERIOD_S:
                self._publish_step()
                self._last_sent = now
                self.resends += 1
        elif phase == RUNNING and self._held_for_pacers:
            self._release_held_step()  # after pacing_timeout_s without a word from a pacer, without it
        elif phase == RUNNING and (self._lockstep or self.k < self._warmup_steps) and not self.paused:
            limit = self._params['lockstep_timeout_s']
            waited = now - self._step_since
            if waited > limit:
                self._fail(f'no command on {COMMAND_TOPIC} for step {self.k} (t = {self.k * self._period:.6g} s) '
                           f'within {limit:g} s ({self.pending_resends} re-sends): the controller stopped answering')
            elif ((self._rejoined(now) or self._paired) and waited >= PENDING_RESEND_S
                  and now - self._last_publish >= PENDING_RESEND_S):
                # A controller restarted mid-run, or a state lost (a flood on a shared topic), gets the pending step
                # again: state, wrench and /clock, so the trajectory node re-publishes its reference too. Safe when
                # paired: a second answer to the step carries the step's stamp and is never applied twice. Unpaired
                # (a controller without the tag), only after its publisher left and came back: a slow controller
                # must not see the step twice, it would answer twice.
                if not self.pending_resends:
                    self.get_logger().warning(f'no command for step {self.k} (t = {self.k * self._period:.6g} s) '
                                              f'for {waited:.2f} s: re-sending it until a controller answers (at '
                                              f'most {limit:g} s)')
                    self.waiting_episodes += 1
                self._publish_step()
                self.pending_resends += 1
                self.resends += 1
                self.publish_status()
        if now - self._last_status >= STATUS_PERIOD_S:
            self.publish_status()

    def _rejoined(self, now: float) -> bool:
        """True once a command publisher joined since the last answered step, or they dropped and came back (a
        controller restarted: after kill -9 the old one stays matched until its DDS lease ends, so a join is the
        sign that counts)."""
        count = self._command_sub.get_publisher_count()
        if count != self._command_publishers:
            self._controller_left = True
        self._command_publishers = count
        return self._controller_left and count > 0

    # ---- services -------------------------------------------------------------------------------------------------
    def _on_reset(self, request, response):
        self._stop_ticks()
        self._reset_state()
        self._not_before = time.monotonic() + RESET_QUIET_S
        self.get_logger().info('reset: back to t = 0 and the initial state')
        self.publish_status()
        response.success, response.message = True, 'reset to t = 0; waiting for the controller'
        return response

    def _on_pause(self, request, response):
        pause = bool(request.data)
        if pause == self.paused:
            response.success, response.message = True, 'already paused' if pause else 'already running'
            return response
        self.paused = pause
        if not pause:
            self._last_publish = self._step_since = time.monotonic()   # the lockstep timeout restarts
            self._command_time = time.monotonic()    # real time: the held command is not stale
            if self._held is not None:
                held, self._held = self._held, None
                self._advance(*held)
        self.get_logger().info('paused' if pause else 'resumed')
        self.publish_status()
        response.success, response.message = True, 'paused' if pause else 'resumed'
        return response

    def flush(self, timeout_sec: float = 2.0) -> bool:
        """Wait until the subscribers have acknowledged what was published (before the process exits)."""
        publishers = [self._state_pub, self._wrench_pub, self._status_pub]
        if self._clock_pub is not None:
            publishers.append(self._clock_pub)
        return wait_for_acks(publishers, timeout_sec)  # a signal ends the wait

    # ---- status ---------------------------------------------------------------------------------------------------
    def latency_stats_us(self) -> dict:
        """p50, p99 and max of the state -> command latency (real time), microseconds."""
        values = sorted(self.latencies_ns)
        if not values:
            return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'samples': 0}

        def pick(fraction):
            return values[min(len(values) - 1, int(round(fraction * (len(values) - 1))))] / 1000.0
        return {'p50': pick(0.5), 'p99': pick(0.99), 'max': values[-1] / 1000.0, 'samples': len(values)}

    def status_values(self) -> dict:
        values = {
            'state': 'paused' if self.paused and not self.done else self.phase,
            'timing': self.timing,
            'step': self.k,
            'sim_time_s': self.k * self._period,
            'steps': self.steps,
            'commands': self.commands,
            'ignored_commands': self.ignored_commands,
            'rejected_commands': self.rejected_commands,
            'last_rejection': self.last_rejection,
            'resends': self.resends,
            'start_gate_waits': self.start_gate_waits,
            'pending_resends': self.pending_resends,
            'waiting_episodes': self.waiting_episodes,
            'paired': self._paired,
            'foreign_commands': self.foreign_commands,
            'stale_commands': self.stale_commands,
            'last_foreign_command': self.last_foreign,
        }
        if self._pacing is not None:
            values.update(pacers=len(self._pacing.pacers), pacing_waits=self._pacing.waits,
                          pacers_dropped=self._pacing.dropped_total)
        if self.timing == 'realtime':
            values.update(ticks=self.ticks, missed_cycles=self.missed_cycles, command_timeouts=self.command_timeouts,
                          in_command_timeout=self._in_timeout)
            if self.done:  # percentiles sort every sample: only once, at the end
                latency = self.latency_stats_us()
                values.update(latency_p50_us=round(latency['p50'], 1), latency_p99_us=round(latency['p99'], 1),
                              latency_max_us=round(latency['max'], 1))
        if self.started_wall is not None:
            end = self.finished_wall if self.finished_wall is not None else time.monotonic()
            values['steps_per_s'] = round(self.k / max(end - self.started_wall, 1e-9), 1)
        return values

    def health(self):
        """(level, message, values) of the simulator (~/status and /diagnostics)."""
        if self.failed:
            level, message = ERROR, f'failed: {self.error}'
        elif self._in_timeout:
            level, message = WARN, (f'no command since step {self._timeout_since_k}: fallback '
                                    f'{self._fallback_text()} active')
        elif self._held_for_pacers and self._pacing.waited(time.monotonic()) > 1.0:
            level, message = WARN, (f'step {self.k} waits for pacer(s) {", ".join(self._pacing.holding(self.k))} '
                                    f'({self._pacing.waited(time.monotonic()):.1f} s)')
        elif self.pending_resends and self.phase == RUNNING:
            level, message = WARN, (f'waiting for the command of step {self.k} (t = {self.k * self._period:.6g} s): '
                                    f're-sent {self.pending_resends} time(s)')
        elif time.monotonic() - self._last_foreign_seen < 2.0:
            level = WARN if self._lockstep else ERROR  # real time: another node is trying to command the arm
            message = f'{self.foreign_commands} foreign command(s) ignored; last: {self.last_foreign}'
        elif time.monotonic() - self._last_reject_wall < 2.0:
            level, message = WARN, f'{self.rejected_commands} command(s) rejected; last: {self.last_rejection}'
        else:
            level, message = OK, 'paused' if self.paused and not self.done else self.phase
        return level, message, self.status_values()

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
    return run_node(SimulatorNode, 'simulator', 'Simulated two-link arm against a wall (lockstep or real time).', args,
                    keep_going=lambda node: not node.should_exit, at_end=_flush_at_exit,
                    exit_code=lambda node: 1 if node.failed else 0)


if __name__ == '__main__':
    raise SystemExit(main())
