"""``impedance_controller``: one command per control step from the core's control laws.

Subscribes /joint_states (read by joint name), /reference and, in hogan mode only, /wall/wrench; publishes
/effort_controller/commands and a DiagnosticStatus on ~/status (5 Hz wall, latched): mode, steps, compute time of
the last and the slowest step (us), ignored duplicates, re-sent answers, rejected and skipped states, effort
saturations, and the adaptive weights (Frobenius norm, largest |w| now and over the episode).

Step rule (lockstep and real time on sim time): the controller answers a stamp t_k exactly once, when it holds a
joint state, a reference and (hogan) a wrench all stamped t_k: tau = limiter(law.torque_scalars(t_k, ...)), then
law.advance(t_k - t_{k-1}) (one period on the first step), then it publishes. A repeated state with a stamp already
answered is ignored, so the simulator never gets two commands for one step, with one exception for the start-up
handshake: if the same stamp comes back RESEND_AFTER_S (wall) after the answer, that answer was evidently lost
(discovery had matched only one direction) and is sent again. A stamp older than the last one answered starts a new
episode (the simulator was reset): the laws and the effort limiter start over. Off sim time (wall stamps, which
never agree between nodes) it answers every new state with the latest reference and wrench. States that went
unanswered (in real time: the loop fell behind the control period) are counted, logged and in the status.

Parameters: CONTROLLER_SPECS (fc_impedance.core.parameters). ``mode``, the gains and the adaptive settings can be
changed while running; each set is validated like the core does (the laws are built with the core builders, the
sampled-stability check is required) and a rejected set returns the reason and changes nothing. Switching mode takes
effect at the next step and creates or destroys the /wall/wrench subscription; there is one law per mode, so the
adaptive weights survive a switch away and back.
"""

import gc
import math
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.laws import MODES, AdaptiveLaw
from fc_impedance.core.parameters import (
    CONTROLLER_SPECS,
    arm_from_parameters,
    effort_limiter_from_parameters,
    impedance_from_parameters,
    law_from_parameters,
)
from fc_impedance.core.sampling import require_sampled_stability
from fc_impedance.nodes import (
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    REFERENCE_TOPIC,
    WRENCH_TOPIC,
    make_executor,
    parse_node_options,
    spin_while,
)
from fc_impedance.nodes.messages import CommandWriter, JointStateReader, read_reference, read_wrench, stamp_time
from fc_impedance.nodes.qos import COMMAND_QOS, JOINT_STATE_QOS, REFERENCE_QOS, STATUS_QOS, WRENCH_QOS
from fc_impedance.nodes.ros_parameters import candidate_values, declare_specs, read_specs

#: A repeated stamp this long (wall s) after its answer means the answer was lost: send it again.
RESEND_AFTER_S = 0.5
STATUS_PERIOD_S = 0.2
#: References kept for states still to come (sim time).
REFERENCE_BUFFER = 64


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
        self._arm = arm_from_parameters(self._params, 'model')  # read-only: shared by the three laws
        self._apparent_mass = contact_apparent_mass_bound(self._arm)
        self._laws, self._limiter = self._build(self._params)  # raises ConfigurationError, with the reason
        self._law = self._laws[self._params['mode']]
        self._rate = self._params['control_rate_hz']
        self._period = 1.0 / self._rate
        self._on_sim_time = bool(self.get_parameter('use_sim_time').value)

        self._joint_reader = JointStateReader(self._params['joint_names'])
        self._command = CommandWriter()
        # Latest inputs: stamps in integer ns.
        self._state = None          # (ns, q1, q2, dq1, dq2), not yet answered
        self._references = {}       # ns -> 6-tuple, sim time: samples may arrive ahead of their state
        self._reference = None      # latest 6-tuple (wall time)
        self._wrench = None         # (ns, fx, fy)
        self._last_ns = None        # stamp last answered
        self._last_t = 0.0          # its time (s)
        self._last_answer_wall = 0.0
        self._last_tau = (0.0, 0.0)
        # Loop statistics (status).
        self.steps = 0
        self.ignored_duplicates = 0
        self.resent_commands = 0
        self.rejected_states = 0
        self.skipped_steps = 0
        self.episodes = 1
        self.last_compute_us = 0.0
        self.max_compute_us = 0.0
        self.peak_abs_weight = 0.0
        self._error = ''

        self._command_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_joint_state, JOINT_STATE_QOS)
        self.create_subscription(MultiDOFJointTrajectory, REFERENCE_TOPIC, self._on_reference, REFERENCE_QOS)
        self._wrench_sub = None
        self._update_wrench_subscription()
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        self._status = DiagnosticStatus(name=self.get_fully_qualified_name(), hardware_id='fc_impedance')
        self.create_timer(STATUS_PERIOD_S, self.publish_status, clock=Clock(clock_type=ClockType.STEADY_TIME))

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(f"mode {self.mode} at {self._params['control_rate_hz']:g} Hz, "
                               f"{'sim time' if self._on_sim_time else 'wall time'}")

    # ---- parameters -----------------------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self._law.mode

    @property
    def has_wrench_subscription(self) -> bool:
        return self._wrench_sub is not None

    @property
    def weights(self):
        """The adaptive law's weights (beta x 2), whichever mode is active."""
        return self._laws['adaptive'].weights

    def _build(self, params):
        """Laws of all modes and the effort limiter from ``params``; the sampled-stability check of its mode.

        Raises ConfigurationError (the core's messages) when anything is invalid."""
        try:
            laws = {mode: law_from_parameters(params, mode=mode, arm=self._arm) for mode in MODES}
            limiter = effort_limiter_from_parameters(params)
            require_sampled_stability(
                impedance_from_parameters(params), 1.0 / params['control_rate_hz'],
                min_decay_rate=params['stability.min_decay_rate'],
                wall_stiffness=params['stability.contact_stiffness'], apparent_mass=self._apparent_mass,
                force_feedback=params['mode'] == 'hogan')
        except ConfigurationError:
            raise
        except ValueError as error:  # the core's other domain errors (ImpedanceError, NonFiniteError, ...)
            raise ConfigurationError(str(error)) from None
        return laws, limiter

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
        fresh, limiter = self._build(params)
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
        old_mode = self.mode
        self._laws, self._limiter, self._params = fresh, limiter, params
        self._law = self._laws[params['mode']]
        self._update_wrench_subscription()
        if self.mode != old_mode:
            self.get_logger().info(f'mode {old_mode} -> {self.mode} from the next step')
        if self._state is not None:
            self._try_step()  # a pending step may have been waiting for a wrench the new mode does not need

    def _update_wrench_subscription(self) -> None:
        if self._law.needs_wrench and self._wrench_sub is None:
            self._wrench = None
            self._wrench_sub = self.create_subscription(WrenchStamped, WRENCH_TOPIC, self._on_wrench, WRENCH_QOS)
        elif not self._law.needs_wrench and self._wrench_sub is not None:
            self.destroy_subscription(self._wrench_sub)
            self._wrench_sub = None
            self._wrench = None

    # ---- the loop -------------------------------------------------------------------------------------------------
    def _on_joint_state(self, msg) -> None:
        try:
            state = self._joint_reader.read(msg)
        except FcImpedanceError as error:
            self.rejected_states += 1
            self.get_logger().warning(f'ignoring joint state: {error}', throttle_duration_sec=5.0)
            return
        ns = state[0]
        last = self._last_ns
        if last is not None:
            if ns == last:
                self._on_duplicate()
                return
            if ns < last:
                self._new_episode(ns)
        self._state = state
        self._try_step()

    def _on_reference(self, msg) -> None:
        try:
            ns, sample = read_reference(msg)
        except FcImpedanceError as error:
            self.get_logger().warning(f'ignoring reference: {error}', throttle_duration_sec=5.0)
            return
        references = self._references
        references[ns] = sample
        self._reference = sample
        if len(references) > REFERENCE_BUFFER:  # nobody consumed them (no states): keep the newest half
            for old in sorted(references)[:-REFERENCE_BUFFER // 2]:
                del references[old]
        if self._state is not None:
            self._try_step()

    def _on_wrench(self, msg) -> None:
        self._wrench = read_wrench(msg)
        if self._state is not None:
            self._try_step()

    def _on_duplicate(self) -> None:
        if time.monotonic() - self._last_answer_wall >= RESEND_AFTER_S:
            self._command_pub.publish(self._command.fill(*self._last_tau))
            self._last_answer_wall = time.monotonic()
            self.resent_commands += 1
        else:
            self.ignored_duplicates += 1

    def _new_episode(self, ns) -> None:
        self.get_logger().info(f'time went back to {ns / 1e9:.6f} s: new episode, laws reset')
        for law in self._laws.values():
            if isinstance(law, AdaptiveLaw):
                law.reset()
        self._limiter.reset()
        self._last_ns = None
        self._references = {key: value for key, value in self._references.items() if key >= ns}
        self.episodes += 1
        self.peak_abs_weight = 0.0

    def _try_step(self) -> None:
        state, wrench = self._state, self._wrench
        law = self._law
        ns = state[0]
        if self._on_sim_time:
            reference = self._references.get(ns)
            if reference is None:
                return
            if law.needs_wrench and (wrench is None or wrench[0] != ns):
                return
        else:
            reference = self._reference
            if reference is None or (law.needs_wrench and wrench is None):
                return
        last = self._last_ns
        if last is None and self._command_pub.get_subscription_count() < 1:
            return  # start-up: nobody would hear the answer yet; the simulator re-sends the state
        _, q1, q2, dq1, dq2 = state
        fx, fy = (wrench[1], wrench[2]) if law.needs_wrench else (0.0, 0.0)
        t = stamp_time(ns, self._rate)
        period = self._period
        dt = period if last is None else t - self._last_t
        if dt > 1.5 * period:
            self._fell_behind(round(dt / period) - 1, t)
        elif abs(dt - period) < 1e-9 * period:
            dt = period  # one step: exactly the runner's period, not t_k - t_k-1 rounded
        started = time.perf_counter_ns()
        try:
            if isinstance(law, AdaptiveLaw):
                self._track_weights(law)
            tau1, tau2 = self._limiter.limit(*law.torque_scalars(t, q1, q2, dq1, dq2, reference, fx, fy), dt)
        except FcImpedanceError as error:  # non-finite torque, strict singularity: no command is sent
            self._state = None
            self._error = str(error)
            self.get_logger().error(f'no command for t = {ns / 1e9:.6f} s: {error}', throttle_duration_sec=1.0)
            return
        law.advance(dt)
        elapsed = (time.perf_counter_ns() - started) / 1000.0
        self._command_pub.publish(self._command.fill(tau1, tau2))
        self._last_answer_wall = time.monotonic()
        self._references.pop(ns, None)
        self._state = None
        self._last_ns = ns
        self._last_t = t
        self._last_tau = (tau1, tau2)
        self.steps += 1
        self.last_compute_us = elapsed
        if elapsed > self.max_compute_us:
            self.max_compute_us = elapsed
        if self._error:
            self._error = ''

    def _fell_behind(self, skipped: int, t: float) -> None:
        """States went unanswered (real time: the loop was slower than the control period)."""
        self.skipped_steps += skipped
        self.get_logger().warning(f'fell behind: {skipped} step(s) before t = {t:.6f} s went unanswered '
                                  f'({self.skipped_steps} in all); the loop needs its command within one period',
                                  throttle_duration_sec=1.0)

    def _track_weights(self, law) -> None:
        wx, wy = law.weight_columns
        peak = max(max(map(abs, wx)), max(map(abs, wy)))
        if peak > self.peak_abs_weight:
            self.peak_abs_weight = peak

    # ---- status ---------------------------------------------------------------------------------------------------
    def status_values(self) -> dict:
        values = {
            'mode': self.mode,
            'steps': self.steps,
            'last_compute_us': round(self.last_compute_us, 1),
            'max_compute_us': round(self.max_compute_us, 1),
            'ignored_duplicates': self.ignored_duplicates,
            'resent_commands': self.resent_commands,
            'rejected_states': self.rejected_states,
            'skipped_steps': self.skipped_steps,
            'episodes': self.episodes,
            'saturations': self._limiter.saturation_count,
            'wrench_subscription': self.has_wrench_subscription,
        }
        wx, wy = self._laws['adaptive'].weight_columns  # kept while another mode is active
        values['weights_norm'] = round(math.sqrt(sum(w * w for w in wx) + sum(w * w for w in wy)), 6)
        values['max_abs_weight'] = max(max(map(abs, wx)), max(map(abs, wy)))
        values['peak_abs_weight'] = self.peak_abs_weight
        return values

    def publish_status(self) -> None:
        status = self._status
        if self._error:
            status.level, status.message = DiagnosticStatus.ERROR, self._error
        elif self.rejected_states:
            status.level, status.message = DiagnosticStatus.WARN, f'{self.rejected_states} joint states rejected'
        else:
            status.level, status.message = DiagnosticStatus.OK, f'{self.mode}: {self.steps} steps'
        status.values = [KeyValue(key=key, value=str(value)) for key, value in self.status_values().items()]
        self._status_pub.publish(status)


def main(args=None) -> int:
    options = parse_node_options(args, 'impedance_controller',
                                 'Impedance controller node (modes hogan, force_cancel, adaptive).')
    rclpy.init(args=args)
    try:
        node = ImpedanceControllerNode()
    except (ConfigurationError, ParameterException) as error:
        print(f'impedance_controller: {error}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = make_executor(options.executor, node.context)
    executor.add_node(node)
    gc.freeze()  # what start-up made is never scanned again: shorter collections inside the loop
    try:
        spin_while(executor, node.context.ok)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
