"""``impedance_controller``: one command per control step from the core's control laws.

Subscribes /joint_states (read by joint name), /reference and, in hogan mode only, /wall/wrench; publishes
/effort_controller/commands, in the sensorless modes the wrench estimate on ~/wrench_estimate (WrenchStamped, frame
world for the paper's arm, base_frame for a URDF arm; fc_impedance.core.wrench_estimate, computed only while someone
subscribes), a DiagnosticStatus on ~/status
(5 Hz wall, latched) and its health on /diagnostics (1 Hz wall). Service ~/reset_fault (std_srvs/Trigger) leaves
the latency safe state and the wrench fallback.

Step rule (lockstep and real time on sim time): the controller answers a stamp t_k exactly once, when it holds a
joint state, a reference and (hogan) a wrench all stamped t_k: tau = limiter(law.torque_scalars(t_k, ...)), then
law.advance(t_k - t_{k-1}) (one period on the first step and after a stop; at most MAX_ADVANCE_PERIODS), then it
publishes. A repeated state with a stamp already answered is ignored, so the simulator never gets two commands for
one step, with one exception for the start-up handshake: if the same stamp comes back RESEND_AFTER_S (wall) after
the answer, that answer was evidently lost (discovery had matched only one direction) and is sent again. A stamp
that goes back (t = 0 included: several tools publish zero stamps) is refused; an episode begins only through the
~/reset service (std_srvs/Trigger: the laws, the effort limiter and the step count start over), never from a stamp.
Off sim time (wall stamps, which never agree between nodes) it answers every new state with the latest reference
and wrench. States that went unanswered (in real time: the loop fell behind the control period) are counted, logged
and in the status.

Fault tolerance (issue 5):
- Joint states are refused, counted by kind in the status and logged (throttled) when their names are missing,
  repeated or unknown (``joint_states.allow_extra_joints``), their sequences do not have one entry per name, a
  value of the two joints is not finite, the stamp goes back (other than to t = 0) or leads the clock by more than
  ``joint_states.max_lead_s`` (a jump). A non-finite reference is refused too; a non-finite wrench is a failed
  sensor (below).
- Stale states: no valid state for ``state_timeout_s`` (wall; a supervisor timer checks) and the controller stops
  commanding and reports it; when valid states return it starts over from them (one period of law integration, the
  rate limit from the first new command), so the adaptive weights never take a step over the gap.
- Shared /joint_states: a message naming all of joint_names is used whatever else it names; one with none of them
  is another broadcaster's (ignored, counted: ``foreign_states``); one with only some is rejected ('partial').
- States from one source (issue 12; rclpy Jazzy's MessageInfo carries no publisher id, so the stamps tell): on sim
  time a state of our joints stamped off the control-rate grid, or a second, different state for a stamp already
  answered, is another publisher's: never used, counted (``second_source_states``), named with the topic's
  publishers; ``joint_states.second_source`` fault (the default, a real arm: safe state, ERROR, until
  ~/reset_fault) or ignore (WARN; the lockstep reproductions).
- Latency: the age of each state is clock - stamp (sim time: /clock is the simulator's t_k, published right after
  state k, so an undelayed state reads 0 and one delayed by d periods reads d periods). Beyond what the gains
  tolerate, ``tolerated_delay_steps`` (the sampled-stability check with the delay, for the current law, rate and
  contact stiffness, computed when the parameters are set) plus half a period, judged over a window
  (fc_impedance.core.latency.LatencyJudge: the mean age of the last ``latency.window_steps`` states, or one state
  older than ``latency.max_age_s``), the controller goes to the safe
  state: ``safe_state`` hold commands the gravity of its model minus joint damping (``safe_state_damping``), zero
  commands nothing; ERROR with the reason in the status and on /diagnostics. The safe state is latched until
  ~/reset_fault, or until ``latency.recover_steps`` consecutive states are young enough again; the laws do not run
  in it (the adaptive weights are kept) and restart from the next normal step. ``latency.check`` false only
  reports. In lockstep the safe command is the answer to each state, so the loop goes on.
- Hogan without its sensor: a step that waits longer than ``wrench.timeout_s`` (wall) for the wrench with its stamp,
  or a non-finite wrench, switches to ``wrench.fallback`` (force_cancel: the same law without the force term, the
  paper's sensorless law; none: no command) at that very step, WARN in the status and a log line; with
  ``wrench.recover`` the next step after a valid wrench arrives is hogan again, else ~/reset_fault (or a mode change)
  ends the fallback.
- Every command is clipped by the effort limiter (``effort_limits``, ``max_effort_rate``): never non-finite, never
  beyond the limits; saturations and steps near a singularity (the laws' damped inverse) are counted and reported.

Parameters: CONTROLLER_SPECS (fc_impedance.core.parameters). ``mode``, the gains, the adaptive settings and the
fault settings can be changed while running; each set is validated like the core does (the laws are built with the
core builders, the sampled-stability check is required) and a rejected set returns the reason and changes nothing.
Switching mode takes effect at the next step and creates or destroys the /wall/wrench subscription (volatile, as
ros2_control's force_torque_sensor_broadcaster publishes: a switch to hogan while running takes effect at the first
step after the new subscription has received a wrench; the law in use goes on until then); there is one law
per mode, so the adaptive weights survive a switch away and back.
"""

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.latency import LatencyJudge
from fc_impedance.core.laws import MODES, AdaptiveLaw
from fc_impedance.core.parameters import (
    CONTROLLER_SPECS,
    arm_from_parameters,
    effort_limiter_from_parameters,
    impedance_from_parameters,
    law_from_parameters,
    robot_from_parameters,
    task_impedance_from_parameters,
    task_law_from_parameters,
    uses_urdf,
)
from fc_impedance.core.realtime import apply_realtime_scheduling
from fc_impedance.core.sampling import require_sampled_stability, tolerated_delay_steps
from fc_impedance.core.wrench_estimate import ContactWrenchEstimator
from fc_impedance.nodes import (
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    REFERENCE_TOPIC,
    WRENCH_TOPIC,
    LineThrottle,
    PublisherNames,
    clock_now_ns,
    run_node,
)
from fc_impedance.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, key_values
from fc_impedance.nodes.messages import (
    CommandWriter,
    InvalidMessageError,
    JointStateReader,
    JointStateScreen,
    ReferenceScreen,
    WrenchVectorWriter,
    WrenchWriter,
    read_pose_reference,
    read_wrench,
    read_wrench_vector,
    stamp_time,
    step_stamp_ns,
)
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
from fc_impedance.stop import STOP

#: Where robot_state_publisher (and the description node) publish the URDF, latched.
ROBOT_DESCRIPTION_TOPIC = '/robot_description'
#: A repeated stamp this long (wall s) after its answer means the answer was lost: send it again.
RESEND_AFTER_S = 0.5
STATUS_PERIOD_S = 0.2
#: Period of the supervisor timer: stale states, wrench timeouts, estimate subscribers (wall s).
SUPERVISOR_PERIOD_S = 0.01
#: References and wrenches kept for states still to come (sim time).
REFERENCE_BUFFER = 64
#: The laws integrate at most this many periods at once (a longer gap in the states is not time they have seen).
MAX_ADVANCE_PERIODS = 5.0
#: Before the first wrench of a subscription arrives, a step waits at least this long for it (wall s): discovery
#: may still be matching the sensor's publisher (a mode switch to hogan, another process).
WRENCH_FIRST_TIMEOUT_S = 2.0
#: Margin of the latency check beyond the tolerated delay (periods).
LATENCY_MARGIN_PERIODS = 0.5
#: Rejections, saturations and singular steps keep the health at WARN this long after the last one (wall s).
HEALTH_MEMORY_S = 2.0
#: ~/wrench_estimate: a per-step stream like the commands (reliable, volatile: a late subscriber gets the next one).
ESTIMATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: Joint-state rejection kinds (the counters in the status).
REJECTION_KINDS = ('names', 'partial', 'length', 'non_finite', 'stamp_back', 'stamp_jump', 'second_source')


def contact_apparent_mass_bound(arm, samples: int = 36) -> float:
    """Smallest apparent mass along x over the arm's workspace (q2 away from the singularities).

    The controller knows neither the wall's position nor the reference, so its sampled-stability check assumes the
    stiffest contact the arm can meet: the lightest apparent mass (for the scenarios the offline check uses the one
    where the reference enters the wall, fc_sim.core.scenario.contact_apparent_mass).
    """
    masses = [arm.apparent_mass([q1, q2]) for q1 in np.linspace(-math.pi, math.pi, samples, endpoint=False)
              for q2 in np.linspace(0.05, math.pi - 0.05, samples)]
    return float(min(masses))


class ImpedanceControllerNode(Node):
    """The impedance controller: a thin layer over fc_impedance.core.laws."""

    def __init__(self, node_name: str = 'impedance_controller', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_specs(self, CONTROLLER_SPECS)
        self._params = read_specs(self, CONTROLLER_SPECS)
        #: Any arm from its URDF (issue 9): the task-space laws over arrays; else the paper's closed-form arm on its
        #: plain-float fast path.
        self._generic = uses_urdf(self._params)
        if self._generic:
            self._robot = robot_from_parameters(self._params, None, self._params['model.gravity'])
            self._arm = None
            # The sampled-stability check's contact mass: the target's own translational inertia (the laws divide by
            # it); the true apparent mass depends on the posture, which the node sees only once states arrive.
            self._apparent_mass = float(min(self._params['impedance.inertia'][:3]))
        else:
            self._robot = None
            self._arm = arm_from_parameters(self._params, 'model')  # read-only: shared by the three laws
            self._apparent_mass = contact_apparent_mass_bound(self._arm)
        self._laws, self._limiter, self._estimator = self._build(self._params)  # ConfigurationError, with the reason
        self._law = self._laws[self._params['mode']]
        self._rate = self._params['control_rate_hz']
        self._period = 1.0 / self._rate
        self._on_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._clock = self.get_clock()
        self._l1l2 = 0.0 if self._generic else self._arm.l1 * self._arm.l2  # |det J| = l1 l2 |sin q2|

        self._joint_reader = JointStateReader(self._params['joint_names'],
                                              self._params['joint_states.allow_extra_joints'])
        self._command = CommandWriter(len(self._params['joint_names']))  # tagged with the stamp it answers
        # The sensorless estimate: [Fx, Fy] in 'world' (the paper's arm), force and moment in base_frame (a URDF arm).
        self._estimate_writer = WrenchVectorWriter(self._robot.base_frame) if self._generic else WrenchWriter()
        # Latest inputs: stamps in integer ns.
        self._state = None          # (ns, q1, q2, dq1, dq2), not yet answered
        self._state_wall = 0.0      # monotonic time it arrived
        self._references = {}       # ns -> 6-tuple, sim time: samples may arrive ahead of their state
        self._reference = None      # latest 6-tuple (wall time)
        self._wrenches = {}         # ns -> (fx, fy), sim time
        self._wrench = None         # latest (ns, fx, fy) (wall time)
        self._last_ns = None        # stamp last answered
        self._last_t = 0.0          # its time (s)
        self._last_answer_wall = 0.0
        self._last_tau = (0.0,) * len(self._params['joint_names'])
        self._restart = False       # the next step integrates the laws over one period (after a gap or the safe state)
        self._restart_limiter = False  # ... and the rate limit starts from its command (after a stop)
        # Loop statistics (status).
        self.steps = 0
        self.ignored_duplicates = 0
        self.resent_commands = 0
        self.rejected_states = 0
        self.rejections = dict.fromkeys(REJECTION_KINDS, 0)
        self.last_rejection = ''
        self.rejected_inputs = 0    # references and wrenches
        self.foreign_states = 0     # /joint_states messages with none of our joints (a shared topic): ignored
        self.second_source_states = 0  # states of our joints from another publisher than the state source
        self._answered_state = None    # (ns, q1, q2, ...) the state last answered: a different one with its stamp
        self._fault_kind = ''          # 'latency' (recovers with young states) or 'second_source' (~/reset_fault)
        self._second_source_log = LineThrottle()  # one text, graph query and line a second
        self._fault_detail = ''
        self._state_log, self._input_log = LineThrottle(), LineThrottle()  # refusals: one line a second
        self.skipped_steps = 0
        self.episodes = 1
        self.last_compute_us = 0.0
        self.max_compute_us = 0.0
        self.peak_abs_weight = 0.0
        self.singular_steps = 0
        self.near_singularity = False
        self._error = ''
        # Stale states.
        self._last_valid_wall = None
        self._run_finished = False  # run_finished()
        self.stale = False
        self.stale_episodes = 0
        # Latency.
        self.last_age_ns = 0
        self.max_age_ns = 0
        self.fault = ''             # reason of the latched safe state ('' when none)
        self.fault_since_ns = None
        self.latency_faults = 0
        self.safe_steps = 0
        self._young_streak = 0
        self.late_states = 0
        # A switch to hogan waits for the first wrench of its new subscription (the law in use goes on until then).
        self.pending_mode = ''
        self._pending_since = 0.0
        self.mode_switch_ns = None  # stamp of the first step of the last switch to a wrench mode
        # Hogan's sensor.
        self.wrench_fallback = False
        self.wrench_fallbacks = 0
        self.wrench_fallback_since_ns = None
        self.wrench_fallback_reason = ''
        self.wrench_fallback_steps = 0
        self._wrench_back = False
        self._wrench_seen = False   # a wrench arrived on the current subscription
        # Health memory (wall time of the last event).
        self._last_reject_wall = -math.inf
        self._last_saturation_wall = -math.inf
        self._saturations_seen = 0
        self._last_singular_wall = -math.inf
        self._apply_safety_settings(self._params)

        self._command_pub = create_publisher(self, Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
        # Serialized: a flood of states that are not ours, or old, or off the grid, is refused from the bytes,
        # without rclpy's conversion to a message (JointStateScreen).
        self._screen = JointStateScreen(self._params['joint_names'], self._params['joint_states.allow_extra_joints'])
        self._state_sub = create_subscription(self, JointState, JOINT_STATES_TOPIC, self._on_serialized_state,
                                              JOINT_STATE_QOS, raw=True)
        self._state_topic = self._state_sub.topic_name  # after remapping
        self._state_publishers = PublisherNames(self, self._state_topic)
        # Serialized too: rclpy's conversion of a reference costs more than a 7-joint law step (ReferenceScreen).
        self._reference_screen = ReferenceScreen()
        create_subscription(self, MultiDOFJointTrajectory, REFERENCE_TOPIC, self._on_serialized_reference,
                            REFERENCE_QOS, raw=True)
        self._held_rotation = (None, np.eye(3))  # (quaternion, its matrix): the orientation is held, so mostly one
        self._pose_sample_class = None  # fc_impedance.core.task_space.PoseSample, imported (with Pinocchio) when used
        self._wrench_sub = None
        self._update_wrench_subscription()
        self._estimate_pub = create_publisher(self, WrenchStamped, '~/wrench_estimate', ESTIMATE_QOS)
        self._estimate_wanted = False
        self.create_service(Trigger, '~/reset_fault', self._on_reset_fault)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        self._status = DiagnosticStatus(name=self.get_fully_qualified_name(), hardware_id='fc_impedance')
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(STATUS_PERIOD_S, self.publish_status, clock=steady)
        self.create_timer(SUPERVISOR_PERIOD_S, self._supervise, clock=steady)
        self.diagnostics = DiagnosticsPublisher(self, 'fc_impedance', self.health)

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        # Last: every thread of the process (the middleware's receive threads too) exists by now.
        self.scheduling = apply_realtime_scheduling(self._params['realtime.sched_priority'],
                                                    self._params['realtime.cpu'])
        for warning in self.scheduling.warnings:
            self.get_logger().warning(warning)
        self.get_logger().info(f"mode {self.mode} at {self._params['control_rate_hz']:g} Hz, "
                               f"{'sim time' if self._on_sim_time else 'wall time'}; tolerates "
                               f'{self.tolerated_delay_steps} period(s) of state delay sustained over '
                               f"{self._params['latency.window_steps']} states; {self.scheduling.describe()}")

    # ---- parameters -----------------------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        """The mode asked for (parameter ``mode``); ``active_mode`` is the law in use while a switch is pending."""
        return self._params['mode']

    @property
    def active_mode(self) -> str:
        return self._law.mode

    @property
    def has_wrench_subscription(self) -> bool:
        return self._wrench_sub is not None

    @property
    def weights(self):
        """The adaptive law's weights (beta x 2), whichever mode is active."""
        return self._laws['adaptive'].weights

    @property
    def tolerated_delay_steps(self) -> int:
        """Whole periods of state delay the gains of the law in use tolerate (the hogan fallback's when in it)."""
        return self._tolerated['force_cancel' if self.wrench_fallback else self.active_mode]

    def _stability_kwargs(self, params, mode):
        return dict(min_decay_rate=params['stability.min_decay_rate'],
                    wall_stiffness=params['stability.contact_stiffness'], apparent_mass=self._apparent_mass,
                    force_feedback=mode == 'hogan')

    def _build(self, params):
        """Laws of all modes, the effort limiter and the wrench estimator from ``params``; the sampled-stability
        check of its mode. Raises ConfigurationError (the core's messages) when anything is invalid."""
        try:
            if self._generic:
                return self._build_generic(params)
            laws = {mode: law_from_parameters(params, mode=mode, arm=self._arm) for mode in MODES}
            limiter = effort_limiter_from_parameters(params)
            impedance = impedance_from_parameters(params)
            period = 1.0 / params['control_rate_hz']
            require_sampled_stability(impedance, period, **self._stability_kwargs(params, params['mode']))
            estimator = ContactWrenchEstimator(impedance, self._arm, period, params['wrench_estimate.cutoff_hz'],
                                               mode='force_cancel' if params['mode'] == 'hogan' else params['mode'])
        except ConfigurationError:
            raise
        except ValueError as error:  # the core's other domain errors (ImpedanceError, NonFiniteError, ...)
            raise ConfigurationError(str(error)) from None
        return laws, limiter, estimator

    def _build_generic(self, params):
        """The task-space laws of every mode for the URDF model, the limiter and the task-space wrench estimator."""
        from fc_impedance.core.safety import JointEffortLimiter
        from fc_impedance.core.wrench_estimate import TaskWrenchEstimator
        laws = {mode: task_law_from_parameters(params, self._robot, mode) for mode in MODES}
        limits = params['effort_limits']
        joints = self._robot.dof
        if len(limits) not in (1, joints):
            raise ConfigurationError(f'parameter effort_limits needs one limit per joint ({joints} values) or one for '
                                     f'all, got {limits!r}')
        limiter = JointEffortLimiter(np.broadcast_to(np.asarray(limits, dtype=float), (joints,)).copy(),
                                     params['max_effort_rate'])
        period = 1.0 / params['control_rate_hz']
        require_sampled_stability(laws['force_cancel'].impedance, period,
                                  **self._stability_kwargs(params, params['mode']))
        model_law = laws['force_cancel']
        estimator = TaskWrenchEstimator(self._robot, model_law.task, model_law.impedance, period,
                                        params['wrench_estimate.cutoff_hz'],
                                        mode='force_cancel' if params['mode'] == 'hogan' else params['mode'])
        return laws, limiter, estimator

    def _impedance(self, params):
        if self._generic:
            from fc_impedance.core.task_space import TASK_ROWS
            return task_impedance_from_parameters(params, len(TASK_ROWS[params['task']]))
        return impedance_from_parameters(params)

    def _apply_safety_settings(self, params) -> None:
        """Cache what the per-step path reads, and the delay the gains tolerate (sampled check with delay)."""
        impedance = self._impedance(params)
        period = 1.0 / params['control_rate_hz']
        # hogan feeds the force back; force_cancel and adaptive do not (same check; the hogan fallback uses the latter).
        without = tolerated_delay_steps(impedance, period, **self._stability_kwargs(params, 'force_cancel'))
        with_force = tolerated_delay_steps(impedance, period, **self._stability_kwargs(params, 'hogan'))
        self._tolerated = {'hogan': with_force, 'force_cancel': without, 'adaptive': without}
        margin = LATENCY_MARGIN_PERIODS * period
        self._age_bounds = {mode: round((steps * period + margin) * 1e9) for mode, steps in self._tolerated.items()}
        max_age = params['latency.max_age_s']
        self._judges = {mode: LatencyJudge(bound, params['latency.window_steps'],
                                           max(round(max_age * 1e9), bound + 1) if max_age > 0.0 else None)
                        for mode, bound in self._age_bounds.items()}
        self._max_lead_ns = round(max(params['joint_states.max_lead_s'], 2.0 * period) * 1e9)
        self._latency_check = params['latency.check']
        self._recover_steps = params['latency.recover_steps']
        self._wrench_timeout = params['wrench.timeout_s']
        self._state_timeout = params['state_timeout_s']
        self._singular_threshold = params['singularity.threshold']

    def _judge(self) -> LatencyJudge:
        return self._judges['force_cancel' if self.wrench_fallback else self.active_mode]

    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            self._build(candidate_values(self._params, CONTROLLER_SPECS, parameters))
        except ConfigurationError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        params = candidate_values(self._params, CONTROLLER_SPECS, parameters)
        if params == self._params:
            return
        fresh, limiter, estimator = self._build(params)
        # Stateless laws are replaced; the adaptive law keeps its weights and takes the new settings.
        adaptive = self._laws['adaptive']
        new = fresh['adaptive']
        adaptive.robustness = new.robustness
        adaptive.singularity = new.singularity
        adaptive.set_gamma(new.gamma)
        adaptive.lyapunov_q = new.lyapunov_q  # P is recomputed by set_impedance
        adaptive.set_impedance(new.impedance)
        fresh['adaptive'] = adaptive
        limiter.previous = self._limiter.previous
        limiter.saturation_count = self._limiter.saturation_count
        old_mode = self.mode
        active = self.active_mode
        self._laws, self._limiter, self._params = fresh, limiter, params
        self._estimator = estimator  # it restarts its difference quotient from the next sample
        self._law = self._laws[params['mode']]
        self._apply_safety_settings(params)
        self._joint_reader.allow_extra_joints = params['joint_states.allow_extra_joints']
        if self.mode != old_mode:
            self._end_wrench_fallback('mode changed')
            self.pending_mode = ''
            if self._law.needs_wrench and self._wrench_sub is None and self._last_ns is not None:
                # Running: the law in use goes on until the new subscription has the wrench of a step.
                self._law = self._laws[active]
                self.pending_mode = self.mode
                self._pending_since = time.monotonic()
                self.get_logger().info(f'mode {old_mode} -> {self.mode} from the first step whose wrench arrives '
                                       f'on {WRENCH_TOPIC} ({active} until then)')
            else:
                self.get_logger().info(f'mode {old_mode} -> {self.mode} from the next step')
        elif self.pending_mode:
            self._law = self._laws[active]
        self._update_wrench_subscription()
        if self._state is not None:
            self._try_step()  # a pending step may have been waiting for a wrench the new mode does not need

    def _update_wrench_subscription(self) -> None:
        needs_wrench = self._laws[self.mode].needs_wrench
        if needs_wrench and self._wrench_sub is None:
            self._wrench = None
            self._wrenches = {}
            self._wrench_seen = False
            self._wrench_sub = create_subscription(self, WrenchStamped, WRENCH_TOPIC, self._on_wrench, WRENCH_QOS)
        elif not needs_wrench and self._wrench_sub is not None:
            self.destroy_subscription(self._wrench_sub)
            self._wrench_sub = None
            self._wrench = None
            self._wrenches = {}

    # ---- inputs ---------------------------------------------------------------------------------------------------
    def _on_serialized_state(self, raw: bytes) -> None:
        """What the bytes already tell (stamp, whether our joints are named) first; the message only if needed."""
        screen = self._screen
        names = screen.names_present(raw)
        if names == 0:
            self.foreign_states += 1  # another broadcaster's joints on the shared topic: not ours, not an error
            return
        if names == screen.all_names:  # (partial: the full reading says what is wrong)
            ns = screen.stamp_ns(raw)
            last = self._last_ns
            if last is not None and ns < last:
                self._reject_stamp_back(ns, last)
                return
            if self._on_sim_time and ns != step_stamp_ns(round(ns * self._rate / 1e9), self._rate):
                self._second_source(f'stamp {ns / 1e9:.9f} s is off the {self._rate:g} Hz grid of the state source')
                return
            state = screen.read(raw)  # the state source's layout: its doubles straight from the bytes (~2 us)
            if state is not None:
                self._use_state(state if self._generic else (state[0], *state[1], *state[2]))
                return
        self._on_joint_state(deserialize_message(raw, JointState))

    def _reject_stamp_back(self, ns: int, last: int) -> None:
        # a stamp 0 too: episodes begin only through ~/reset, never from a foreign stamp
        self._reject('stamp_back', f'JointState stamp {ns / 1e9:.6f} s is older than the last one answered '
                                   f'({last / 1e9:.6f} s); a new episode needs {self.get_fully_qualified_name()}/reset')

    def _on_joint_state(self, msg) -> None:
        try:
            state = (self._joint_reader.read_checked_vectors(msg) if self._generic
                     else self._joint_reader.read_checked(msg))
        except InvalidMessageError as error:
            if error.kind == 'foreign':  # another broadcaster's joints on the shared topic: not ours, not an error
                self.foreign_states += 1
                return
            self._reject(error.kind, str(error))
            return
        self._use_state(state)

    def _use_state(self, state) -> None:
        """A well-formed state of our joints: the stamp rules, the latency check, then the step."""
        ns = state[0]
        last = self._last_ns
        if last is not None:
            if ns == last:
                if state != self._answered_state and self._answered_state is not None:
                    self._second_source(f'a second, different state for t = {ns / 1e9:.6f} s, already answered')
                    return
                self._on_duplicate()
                return
            if ns < last:
                self._reject_stamp_back(ns, last)
                return
        if self._on_sim_time and ns != step_stamp_ns(round(ns * self._rate / 1e9), self._rate):
            self._second_source(f'stamp {ns / 1e9:.9f} s is off the {self._rate:g} Hz grid of the state source')
            return
        now = clock_now_ns(self._clock)
        if now > 0 and ns - now > self._max_lead_ns:  # now == 0: no /clock yet, nothing to compare with
            self._reject('stamp_jump', f'JointState stamp {ns / 1e9:.6f} s is {(ns - now) / 1e9:.6g} s ahead of the '
                                       f'clock ({now / 1e9:.6f} s; at most {self._max_lead_ns / 1e9:g} s)')
            return
        wall = time.monotonic()
        self._last_valid_wall = wall
        if self.stale:
            self._end_stale(ns)
        self._state = state
        self._state_wall = wall
        if now > 0 and (self._last_ns is not None or self.episodes == 1):  # after a reset the clock may still be
            self._check_age(now - ns, ns)                                   # the old episode's for the first state
        self._try_step()

    def _reject(self, kind: str, reason: str) -> None:
        self.rejected_states += 1
        self.rejections[kind] += 1
        self.last_rejection = reason
        self._last_reject_wall = time.monotonic()
        if self._state_log.ready():
            self.get_logger().warning(f'rejected joint state ({kind}, {self.rejected_states} in all): {reason}')

    def _second_source(self, reason: str) -> None:
        """Our joints from another publisher than the state source: never used; a fault unless told to ignore.
        A flood of them is counted; the text, the graph query and the line come once a second."""
        self.second_source_states += 1
        self.rejections['second_source'] += 1
        self.rejected_states += 1
        self._last_reject_wall = time.monotonic()
        if not self._second_source_log.ready():
            return
        self.last_rejection = self._second_source_text(reason)
        if self._fault_kind == 'second_source':  # the latched reason, with the names as discovery gives them
            self.fault = self._second_source_text(self._fault_detail, fault=True)
        if self._params['joint_states.second_source'] == 'ignore':
            self.get_logger().warning(f'ignored joint state ({self.second_source_states} in all): '
                                      f'{self.last_rejection}')
            return
        if not self.fault:
            self._fault_detail = reason
            self.fault = self._second_source_text(reason, fault=True)
            self._fault_kind = 'second_source'
            self.fault_since_ns = self._last_ns
            self.get_logger().error(self.fault)
            self.publish_status()

    def _second_source_text(self, reason: str, fault: bool = False) -> str:
        text = (f'second source of {", ".join(self._params["joint_names"])} on {self._state_topic} '
                f'({self._state_publishers.describe()}): {reason}')
        return f'{text}: safe state ({self._params["safe_state"]}) until ~/reset_fault' if fault else text

    def _reject_input(self, what: str, reason: str) -> None:
        self.rejected_inputs += 1
        self._last_reject_wall = time.monotonic()
        if self._input_log.ready():
            self.get_logger().warning(f'rejected {what} ({self.rejected_inputs} inputs in all): {reason}')

    def _on_serialized_reference(self, raw: bytes) -> None:
        """The trajectory node's references from their bytes; any other layout through rclpy's conversion."""
        values = self._reference_screen.read(raw)
        if values is not None:
            self._take_reference(self._reference_screen.frame_id, *values)
            return
        try:
            msg = deserialize_message(raw, MultiDOFJointTrajectory)
        except Exception as error:  # noqa: BLE001 - rclpy raises several types for bytes it cannot read
            self._reject_input('reference', f'cannot read the message: {error}')
            return
        try:
            self._reference_screen.learn(msg, raw)
        except FcImpedanceError:
            pass  # not a one-point reference: refused below with the reason
        self._on_reference(msg)

    def _on_reference(self, msg) -> None:
        try:
            values = read_pose_reference(msg)
        except FcImpedanceError as error:
            self._reject_input('reference', str(error))
            return
        self._take_reference(msg.header.frame_id, *values)

    def _take_reference(self, frame: str, ns: int, position, quaternion, velocity, acceleration) -> None:
        try:
            if self._generic:
                sample = self._pose_sample(frame, position, quaternion, velocity, acceleration)
            else:  # the paper's plane: x-y of the position, velocity and acceleration
                sample = (position[0], position[1], velocity[0], velocity[1], acceleration[0], acceleration[1])
        except FcImpedanceError as error:
            self._reject_input('reference', str(error))
            return
        if sample is None or (not self._generic and not math.isfinite(sum(sample))):
            self._reject_input('reference', f'non-finite sample at t = {ns / 1e9:.6f} s')
            return
        references = self._references
        references[ns] = sample
        self._reference = sample
        if len(references) > REFERENCE_BUFFER:  # nobody consumed them (no states): keep the newest half
            for old in sorted(references)[:-REFERENCE_BUFFER // 2]:
                del references[old]
        if self._state is not None:
            self._try_step()

    def _pose_sample(self, frame, position, quaternion, velocity, acceleration):
        """A 3-D reference in the base frame as a PoseSample; None if it is not finite."""
        if frame not in ('', self._robot.base_frame):
            raise FcImpedanceError(f"reference in frame {frame!r}; this controller's base_frame is "
                                   f'{self._robot.base_frame!r}')
        if not math.isfinite(sum(position) + sum(quaternion) + sum(velocity) + sum(acceleration)):
            return None
        sample_class = self._pose_sample_class
        if sample_class is None:
            from fc_impedance.core.task_space import PoseSample
            sample_class = self._pose_sample_class = PoseSample
        held, rotation = self._held_rotation
        if quaternion != held:
            import pinocchio as pin
            x, y, z, w = quaternion
            norm = math.sqrt(x * x + y * y + z * z + w * w)
            rotation = np.eye(3) if norm < 1e-9 else pin.Quaternion(w / norm, x / norm, y / norm, z / norm).matrix()
            rotation.flags.writeable = False  # shared by the samples of one orientation
            self._held_rotation = (quaternion, rotation)
        return sample_class(np.array(position), np.array(velocity), np.array(acceleration), rotation)

    def _on_wrench(self, msg) -> None:
        if self._generic:
            ns, frame, values = read_wrench_vector(msg)
            if frame not in ('', self._robot.base_frame, self._robot.tool_frame):
                self._reject_input('wrench', f"frame {frame!r} is neither the base frame {self._robot.base_frame!r} "
                                             f'nor the tool frame {self._robot.tool_frame!r}')
                return
            self._wrench_seen = True
            self._wrenches[ns] = (frame, values)
            self._wrench = (ns, frame, values)
            if self.wrench_fallback and not self._wrench_back and ns > self.wrench_fallback_since_ns \
                    and math.isfinite(sum(values)):
                self._wrench_back = True
            if len(self._wrenches) > REFERENCE_BUFFER:
                for old in sorted(self._wrenches)[:-REFERENCE_BUFFER // 2]:
                    del self._wrenches[old]
            if self._state is not None:
                self._try_step()
            return
        ns, fx, fy = read_wrench(msg)
        self._wrench_seen = True
        wrenches = self._wrenches
        wrenches[ns] = (fx, fy)  # a non-finite one is kept: the step it belongs to falls back at once
        self._wrench = (ns, fx, fy)
        if len(wrenches) > REFERENCE_BUFFER:
            for old in sorted(wrenches)[:-REFERENCE_BUFFER // 2]:
                del wrenches[old]
        if self.wrench_fallback and not self._wrench_back and ns > self.wrench_fallback_since_ns \
                and math.isfinite(fx) and math.isfinite(fy):
            self._wrench_back = True
            if self._params['wrench.recover']:
                self.get_logger().info(f'{WRENCH_TOPIC} is back (t = {ns / 1e9:.6f} s): hogan from the next step')
        if self._state is not None:
            self._try_step()

    def _on_duplicate(self) -> None:
        if time.monotonic() - self._last_answer_wall >= RESEND_AFTER_S:
            self._command_pub.publish(self._command.fill(self._last_ns, self._last_tau))
            self._last_answer_wall = time.monotonic()
            self.resent_commands += 1
        else:
            self.ignored_duplicates += 1

    def _on_reset(self, request, response):
        """A new episode (the plant was reset): the laws, the limiter and the step count start over."""
        self._new_episode()
        response.success = True
        response.message = f'new episode {self.episodes}: laws reset; waiting for the first joint state'
        return response

    def _new_episode(self) -> None:
        self.get_logger().info(f'~/reset: episode {self.episodes + 1}, laws reset')
        for law in self._laws.values():
            if isinstance(law, AdaptiveLaw) or self._generic:
                law.reset()
        self._limiter.reset()
        if self._estimator is not None:
            self._estimator.reset()
        self._last_ns = None
        self._state = None
        self._answered_state = None
        self._run_finished = False
        self.episodes += 1
        self.peak_abs_weight = 0.0
        for judge in self._judges.values():
            judge.reset()

    # ---- faults ---------------------------------------------------------------------------------------------------
    def _check_age(self, age_ns: int, ns: int) -> None:
        """The latency check: the ages of the last states against the delay the gains tolerate (core.latency:
        a sustained or growing delay goes to the safe state, one late state does not)."""
        if age_ns < 0:
            age_ns = 0  # lockstep: /clock t_k follows state k
        self.last_age_ns = age_ns
        if age_ns > self.max_age_ns:
            self.max_age_ns = age_ns
        judge = self._judge()
        verdict = judge.judge(age_ns)
        if verdict.late:
            self.late_states += 1
        if not verdict.late:
            if self.fault and self._recover_steps > 0 and self._fault_kind == 'latency':
                self._young_streak += 1
                if self._young_streak >= self._recover_steps:
                    self._clear_fault(f'{self._young_streak} states in a row younger than '
                                      f'{judge.bound_ns / 1e6:.3g} ms')
            if not verdict.fault:
                return
        else:
            self._young_streak = 0
        if not verdict.fault:
            return
        tolerated = self.tolerated_delay_steps
        reason = (f'joint state delay at t = {ns / 1e9:.4f} s: {verdict.fault}; the gains tolerate {tolerated} '
                  f'period(s) ({tolerated * self._period * 1e3:.3g} ms) at {self._rate:g} Hz')
        if not self._latency_check:
            self.get_logger().warning(f'{reason} (latency.check is off: not acting)', throttle_duration_sec=1.0)
            return
        if not self.fault:
            until = (f'{self._recover_steps} young states in a row' if self._recover_steps > 0
                     else '~/reset_fault')
            self.fault = f"{reason}: safe state ({self._params['safe_state']}) until {until}"
            self._fault_kind = 'latency'
            self.fault_since_ns = ns
            self.latency_faults += 1
            self.get_logger().error(self.fault)
            self.publish_status()

    def _clear_fault(self, why: str) -> None:
        self.get_logger().info(f'leaving the safe state ({why}): control resumes from the next state')
        self.fault = ''
        self._fault_kind = ''
        self._second_source_log.reset()  # a second source still there faults again, at once
        self.fault_since_ns = None
        self._young_streak = 0
        self._restart = True
        for judge in self._judges.values():
            judge.reset()

    def _on_reset_fault(self, request, response):
        cleared = []
        if self.fault:
            self._clear_fault('~/reset_fault')
            cleared.append('latency safe state')
        if self.wrench_fallback:
            self._end_wrench_fallback('~/reset_fault')
            cleared.append('wrench fallback')
        self._error = ''
        response.success = True
        response.message = f"cleared: {', '.join(cleared)}" if cleared else 'no fault to clear'
        return response

    def _start_wrench_fallback(self, ns: int, reason: str) -> bool:
        """The force sensor failed for step ``ns``: fall back (True) or, with wrench.fallback none, do not (False)."""
        if self._params['wrench.fallback'] == 'none':
            if self._error != reason:
                self.get_logger().error(f'{reason}; wrench.fallback is none: no command')
            self._error = reason
            return False
        self.wrench_fallback = True
        self.wrench_fallbacks += 1
        self.wrench_fallback_since_ns = ns
        self.wrench_fallback_reason = reason
        self._wrench_back = False
        self._restart_estimator()
        self.get_logger().warning(f'{reason}: hogan falls back to force_cancel from t = {ns / 1e9:.6f} s'
                                  f"{' until the wrench is back' if self._params['wrench.recover'] else ''}")
        self.publish_status()
        return True

    def _end_wrench_fallback(self, why: str) -> None:
        if self.wrench_fallback:
            self.get_logger().info(f'wrench fallback ends ({why})')
        self.wrench_fallback = False
        self._wrench_back = False
        self.wrench_fallback_since_ns = None
        self.wrench_fallback_reason = ''

    def _restart_estimator(self) -> None:
        if self._estimator is not None:
            self._estimator.reset()

    def run_finished(self) -> None:
        """The plant finished its scenario (an in-process bring-up knows): no states are expected (the final one may
        still be in flight), so their absence is not staleness; the stale check resumes with the next episode."""
        self._run_finished = True

    def _go_stale(self, idle_s: float) -> None:
        self.stale = True
        self.stale_episodes += 1
        self._state = None
        last = '' if self._last_ns is None else f' (last answered t = {self._last_ns / 1e9:.6f} s)'
        self.get_logger().warning(f'no valid joint state on {JOINT_STATES_TOPIC} for {idle_s:.3g} s{last}: not '
                                  'commanding until they return')
        self.publish_status()

    def _end_stale(self, ns: int) -> None:
        self.stale = False
        self._restart = self._restart_limiter = True
        self.get_logger().info(f'joint states are back (t = {ns / 1e9:.6f} s): control starts over from them')

    def _supervise(self) -> None:
        """Wall-clock checks (lockstep time stands still while a step waits): wrench timeout, stale states."""
        now = time.monotonic()
        state = self._state
        timeout = self._wrench_timeout if self._wrench_seen else max(self._wrench_timeout, WRENCH_FIRST_TIMEOUT_S)
        if (state is not None and self._law.needs_wrench and not self.wrench_fallback and not self.fault
                and now - self._state_wall > timeout):
            ns = state[0]
            has_reference = (ns in self._references) if self._on_sim_time else self._reference is not None
            if has_reference:  # it is the wrench the step waits for
                if self._start_wrench_fallback(ns, f'no wrench on {WRENCH_TOPIC} for t = {ns / 1e9:.6f} s within '
                                                   f'{timeout:g} s'):
                    self._try_step()
        if (self._state_timeout > 0.0 and not self.stale and not self._run_finished
                and self._last_valid_wall is not None and now - self._last_valid_wall > self._state_timeout):
            self._go_stale(now - self._last_valid_wall)
        wanted = self._estimate_pub.get_subscription_count() > 0
        if wanted and not self._estimate_wanted:
            self._restart_estimator()
        self._estimate_wanted = wanted

    # ---- the loop -------------------------------------------------------------------------------------------------
    def _try_step(self) -> None:
        state = self._state
        ns = state[0]
        if self.fault:
            self._answer_safe(state)
            return
        if self.pending_mode and self._wrench_seen:
            self._law = self._laws[self.pending_mode]
            self.pending_mode = ''
            self.mode_switch_ns = ns
            self.get_logger().info(f'{WRENCH_TOPIC} is received: {self.mode} from t = {ns / 1e9:.6f} s')
        law = self._law
        if self._on_sim_time:
            reference = self._references.get(ns)
            if reference is None:
                return
        else:
            reference = self._reference
            if reference is None:
                return
        fx = fy = 0.0
        if law.needs_wrench and not self._generic:
            if self.wrench_fallback and self._wrench_back and self._params['wrench.recover']:
                self._end_wrench_fallback(f'{WRENCH_TOPIC} is back')
            if not self.wrench_fallback:
                if self._on_sim_time:
                    wrench = self._wrenches.get(ns)
                else:
                    wrench = None if self._wrench is None else self._wrench[1:]
                if wrench is None:
                    return  # wait for it; the supervisor falls back after wrench.timeout_s
                fx, fy = wrench
                if not (math.isfinite(fx) and math.isfinite(fy)) and not self._start_wrench_fallback(
                        ns, f'non-finite wrench [{fx}, {fy}] on {WRENCH_TOPIC} at t = {ns / 1e9:.6f} s'):
                    self._state = None
                    return
            if self.wrench_fallback:
                law = self._laws['force_cancel']
                fx = fy = 0.0
        last = self._last_ns
        if last is None and self._command_pub.get_subscription_count() < 1:
            return  # start-up: nobody would hear the answer yet; the simulator re-sends the state
        if self._generic:
            self._step_generic(state, law, reference)
            return
        _, q1, q2, dq1, dq2 = state
        t = stamp_time(ns, self._rate)
        dt = self._step_dt(t)
        started = time.perf_counter_ns()
        try:
            if isinstance(law, AdaptiveLaw):
                self._track_weights(law)
            tau1, tau2 = self._limiter.limit(*law.torque_scalars(t, q1, q2, dq1, dq2, reference, fx, fy), dt)
        except FcImpedanceError as error:  # a non-finite torque (or a strict singularity): the safe command instead
            self._law_failed(ns, error, state)
            return
        law.advance(min(dt, MAX_ADVANCE_PERIODS * self._period))
        elapsed = (time.perf_counter_ns() - started) / 1000.0
        self._publish_answer(ns, t, tau1, tau2)
        if law is not self._law:
            self.wrench_fallback_steps += 1
        if isinstance(law, AdaptiveLaw):
            near = abs(self._l1l2 * math.sin(q2)) < self._singular_threshold  # the law uses J^T only: no spike
        else:
            near = law.near_singularity
        if self._estimate_wanted and not law.needs_wrench:
            self._publish_estimate(law.mode, ns, t, q1, q2, dq1, dq2, reference)
        self._note_step(near, elapsed)

    def _law_failed(self, ns: int, error, state) -> None:
        """The law gave no usable torque for ``state`` (both paths): ERROR, and the safe command answers it."""
        self._error = f'law failed at t = {ns / 1e9:.6f} s: {error}'
        self.get_logger().error(f'{self._error}; sending the safe command', throttle_duration_sec=1.0)
        self._answer_safe(state)

    def _note_step(self, near_singularity: bool, elapsed_us: float) -> None:
        """Statistics of an answered step (both paths): singular steps, compute time; a past law error is over."""
        self.near_singularity = near_singularity
        if near_singularity:
            self.singular_steps += 1
            self._last_singular_wall = time.monotonic()
        self.last_compute_us = elapsed_us
        if elapsed_us > self.max_compute_us:
            self.max_compute_us = elapsed_us
        if self._error:
            self._error = ''

    def _step_generic(self, state, law, reference) -> None:
        """One step of the task-space law (any arm): the wrench (hogan) in the base frame, the limiter, the answer."""
        ns, q, dq = state
        wrench = None
        if law.needs_wrench:
            if self.wrench_fallback and self._wrench_back and self._params['wrench.recover']:
                self._end_wrench_fallback(f'{WRENCH_TOPIC} is back')
            if self.wrench_fallback:
                law = self._laws['force_cancel']
        if law.needs_wrench:
            entry = self._wrenches.get(ns) if self._on_sim_time else (None if self._wrench is None
                                                                       else self._wrench[1:])
            if entry is None:
                return  # wait for it; the supervisor falls back after wrench.timeout_s
            frame, values = entry
            wrench = np.array(values)
            if not np.all(np.isfinite(wrench)):
                if not self._start_wrench_fallback(ns, f'non-finite wrench {values} on {WRENCH_TOPIC} at '
                                                       f't = {ns / 1e9:.6f} s'):
                    self._state = None
                    return
                law, wrench = self._laws['force_cancel'], None
            elif frame == self._robot.tool_frame:  # the F/T sensor's own frame: into the base frame
                rotation = self._robot.tool_pose(np.array(q))[1]
                wrench = np.concatenate([rotation @ wrench[:3], rotation @ wrench[3:]])
        t = stamp_time(ns, self._rate)
        dt = self._step_dt(t)
        started = time.perf_counter_ns()
        try:
            if law.mode == 'adaptive':
                self._track_weights(law)
            tau = self._limiter.limit_array(law.torque(t, np.array(q), np.array(dq), reference, wrench), dt)
        except FcImpedanceError as error:
            self._law_failed(ns, error, state)
            return
        law.advance(min(dt, MAX_ADVANCE_PERIODS * self._period))
        elapsed = (time.perf_counter_ns() - started) / 1000.0
        self._publish_answer(ns, t, *tau.tolist())
        if law is not self._law:
            self.wrench_fallback_steps += 1
        if self._estimate_wanted and not law.needs_wrench:
            self._publish_task_estimate(law.mode, ns, t, q, dq, reference)
        self._note_step(law.near_singularity, elapsed)

    def _step_dt(self, t: float) -> float:
        """Time since the last answer: one period at the start and after a stop (stale states, safe state)."""
        period = self._period
        if self._last_ns is None:
            return period
        if self._restart:
            self._restart = False
            if self._restart_limiter:
                self._restart_limiter = False
                self._limiter.reset()
            self._restart_estimator()
            return period
        dt = t - self._last_t
        if dt > 1.5 * period:
            self._fell_behind(round(dt / period) - 1, t)
        elif abs(dt - period) < 1e-9 * period:
            dt = period  # one step: exactly the runner's period, not t_k - t_k-1 rounded
        return dt

    def _publish_answer(self, ns: int, t: float, *tau) -> None:
        self._command_pub.publish(self._command.fill(ns, tau))
        self._last_answer_wall = time.monotonic()
        self._references.pop(ns, None)
        self._wrenches.pop(ns, None)
        self._answered_state = self._state
        self._state = None
        self._last_ns = ns
        self._last_t = t
        self._last_tau = tau
        self.steps += 1

    def _answer_safe(self, state) -> None:
        """The safe command for ``state``: the model's gravity minus joint damping (hold) or zero, limited."""
        if self._generic:
            ns, q, dq = state
            q, dq = np.array(q), np.array(dq)
            hold = self._params['safe_state'] == 'hold'
            tau = self._robot.gravity_torque(q) - self._params['safe_state_damping'] * dq if hold else 0.0 * q
            t = stamp_time(ns, self._rate)
            dt = self._period if self._last_ns is None else max(t - self._last_t, self._period)
            self._publish_answer(ns, t, *self._limiter.limit_array(tau, dt).tolist())
            self.safe_steps += 1
            self._restart = True
            return
        ns, q1, q2, dq1, dq2 = state
        if self._params['safe_state'] == 'hold':
            g1, g2 = self._arm.dynamics_scalars(q1, q2, 0.0, 0.0)[5:7]
            damping = self._params['safe_state_damping']
            tau1, tau2 = g1 - damping * dq1, g2 - damping * dq2
        else:
            tau1 = tau2 = 0.0
        t = stamp_time(ns, self._rate)
        dt = self._period if self._last_ns is None else max(t - self._last_t, self._period)
        tau1, tau2 = self._limiter.limit(tau1, tau2, dt)
        self._publish_answer(ns, t, tau1, tau2)
        self.safe_steps += 1
        self._restart = True  # the laws start over when normal control resumes

    def _publish_estimate(self, mode, ns, t, q1, q2, dq1, dq2, reference) -> None:
        estimator = self._estimator
        if estimator.mode != mode:
            estimator.set_mode(mode)
            estimator.reset()
        try:
            fx, fy = estimator.update_scalars(t, q1, q2, dq1, dq2, reference)
        except FcImpedanceError:  # at a singularity the Cartesian inertia is undefined: start over after it
            estimator.reset()
            return
        self._estimate_pub.publish(self._estimate_writer.fill(ns, fx, fy))

    def _publish_task_estimate(self, mode, ns, t, q, dq, reference) -> None:
        """The task's rows of the estimated wrench (URDF arms) as a WrenchStamped in base_frame."""
        estimator = self._estimator
        if estimator.mode != mode:
            estimator.set_mode(mode)
            estimator.reset()
        try:
            rows = estimator.update(t, q, dq, reference).tolist()
        except FcImpedanceError:  # at a singularity the task-space inertia is undefined: start over after it
            estimator.reset()
            return
        wrench = rows + [0.0] * (6 - len(rows))  # planar_xy: Fx, Fy; position: the force; pose: force and moment
        self._estimate_pub.publish(self._estimate_writer.fill(ns, wrench[:3], wrench[3:]))

    def _fell_behind(self, skipped: int, t: float) -> None:
        """States went unanswered (real time: the loop was slower than the control period; or states lost)."""
        self.skipped_steps += skipped
        self.get_logger().warning(f'{skipped} step(s) before t = {t:.6f} s went unanswered ({self.skipped_steps} in '
                                  'all): their states were lost, refused or late (in real time the loop needs its '
                                  'command within one period)', throttle_duration_sec=1.0)

    def _track_weights(self, law) -> None:
        peak = max(max(map(abs, column)) for column in law.weight_columns)
        if peak > self.peak_abs_weight:
            self.peak_abs_weight = peak

    # ---- status ---------------------------------------------------------------------------------------------------
    def status_values(self) -> dict:
        values = {
            'mode': self.mode,
            'active_mode': self.active_mode,
            'pending_mode': self.pending_mode,
            'steps': self.steps,
            'last_compute_us': round(self.last_compute_us, 1),
            'max_compute_us': round(self.max_compute_us, 1),
            'ignored_duplicates': self.ignored_duplicates,
            'resent_commands': self.resent_commands,
            'rejected_states': self.rejected_states,
            **{f'rejected_{kind}': count for kind, count in self.rejections.items()},
            'last_rejection': self.last_rejection,
            'rejected_inputs': self.rejected_inputs,
            'foreign_states': self.foreign_states,
            'second_source_states': self.second_source_states,
            'skipped_steps': self.skipped_steps,
            'episodes': self.episodes,
            'saturations': self._limiter.saturation_count,
            'saturated': self._limiter.saturated,
            'effort_limits': (self._limiter.limits.tolist() if self._generic
                              else [self._limiter.limit1, self._limiter.limit2]),
            'near_singularity': self.near_singularity,
            'singular_steps': self.singular_steps,
            'stale': self.stale,
            'stale_episodes': self.stale_episodes,
            'state_age_ms': round(self.last_age_ns / 1e6, 3),
            'max_state_age_ms': round(self.max_age_ns / 1e6, 3),
            'tolerated_delay_steps': self.tolerated_delay_steps,
            'late_states': self.late_states,
            'mean_state_age_ms': round(self._judge().mean_age_ns / 1e6, 3),
            'latency_fault': self._fault_kind == 'latency',
            'fault': self.fault,
            'latency_faults': self.latency_faults,
            'safe_steps': self.safe_steps,
            'wrench_subscription': self.has_wrench_subscription,
            'wrench_fallback': self.wrench_fallback,
            'wrench_fallbacks': self.wrench_fallbacks,
            'wrench_fallback_steps': self.wrench_fallback_steps,
        }
        if self.wrench_fallback:
            values['wrench_fallback_since_s'] = self.wrench_fallback_since_ns / 1e9
        columns = self._laws['adaptive'].weight_columns  # kept while another mode is active
        values['weights_norm'] = round(math.sqrt(sum(w * w for column in columns for w in column)), 6)
        values['max_abs_weight'] = max(max(map(abs, column)) for column in columns)
        values['peak_abs_weight'] = self.peak_abs_weight
        return values

    def health(self):
        """(level, message, values): the worst current condition first."""
        now = time.monotonic()
        count = self._limiter.saturation_count
        if count != self._saturations_seen:
            self._saturations_seen = count
            self._last_saturation_wall = now
        if self.fault:
            level, message = ERROR, self.fault
        elif self._error:
            level, message = ERROR, self._error
        elif self.stale:
            level, message = WARN, (f'stale: no valid joint state on {JOINT_STATES_TOPIC} for more than '
                                    f'{self._state_timeout:g} s; not commanding')
        elif self.pending_mode and time.monotonic() - self._pending_since > WRENCH_FIRST_TIMEOUT_S:
            level, message = WARN, (f'{self.pending_mode} asked for, but no wrench on {WRENCH_TOPIC} yet: '
                                    f'{self.active_mode} goes on')
        elif self.wrench_fallback:
            level, message = WARN, (f'hogan without its force sensor ({self.wrench_fallback_reason}): force_cancel '
                                    f'since t = {self.wrench_fallback_since_ns / 1e9:.6f} s')
        elif now - self._last_reject_wall < HEALTH_MEMORY_S:
            level, message = WARN, (f'{self.rejected_states} joint state(s) and {self.rejected_inputs} other '
                                    f'input(s) rejected; last: {self.last_rejection or "an input"}')
        elif now - self._last_saturation_wall < HEALTH_MEMORY_S:
            level, message = WARN, f'effort saturated ({count} commands clipped to the limits)'
        elif now - self._last_singular_wall < HEALTH_MEMORY_S:
            level, message = WARN, f'near a singularity ({self.singular_steps} steps with the damped inverse)'
        elif self._last_ns is None and self.steps == 0:
            level, message = OK, f'{self.mode}: waiting for joint states'
        else:
            level, message = OK, f'{self.mode}: {self.steps} steps'
        return level, message, self.status_values()

    def publish_status(self) -> None:
        status = self._status
        status.level, status.message, values = self.health()
        status.values = key_values(values)
        self._status_pub.publish(status)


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
