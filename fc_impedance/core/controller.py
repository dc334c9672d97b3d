"""The impedance controller without ROS: one object that turns joint states, references and wrenches into commands.

``ImpedanceController`` plays the part of ros2_controllers' ``update(time, period)`` and pendulum_control's
``PendulumController``: the ROS node (``fc_impedance.nodes.controller_node``) only converts messages, holds
parameters, runs timers and publishes what it is given; the offline runner (``fc_sim.core.runner``) calls the same
methods with the plant's samples, so the graph and the offline run are one piece of code.

It owns the law of every mode and the switch between them, the effort limiter, the sensorless wrench estimator, the
latency judge, every fault / fallback / stale / second-source decision, the counters and the health level. Time is
given, never read: stamps in integer ns (sim time, or wall stamps off sim time), ``clock_ns`` the node clock's reading
and ``wall`` a monotonic wall time in seconds (timeouts, throttled reports), so every decision is testable without a
clock or a graph.

The step (``update``, or ``on_state``/``on_reference``/``on_wrench`` as messages arrive): the controller answers a
stamp t_k exactly once, when it holds a joint state, a reference and (Hogan) a wrench all stamped t_k (off sim time:
the latest reference and wrench): tau = limiter(law.torque(t_k, ...)), then law.advance(t_k - t_k-1) (one period on the
first step and after a stop; at most MAX_ADVANCE_PERIODS). It returns a ``Command`` to publish, or None (nothing yet).
The rules each state meets, the faults and their ends are in ``fc_impedance/core/supervision.py``'s docstring and in
docs/architecture.md.
"""

import math
import time

import numpy as np

from fc_impedance.core.configuration import Configuration, estimator_mode
from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.core.pressing import Pressing
from fc_impedance.core.reference import IDENTITY_ROTATION, PoseSample
from fc_impedance.core.stamps import stamp_time
from fc_impedance.core.supervision import (
    HEALTH_MEMORY_S,
    MAX_ADVANCE_PERIODS,
    REFERENCE_BUFFER,
    Command,
    Supervisor,
    Throttle,
    trim,
)

#: Health levels (the node maps them onto diagnostic_msgs/DiagnosticStatus).
OK, WARN, ERROR = 'ok', 'warn', 'error'
#: The adaptive weights of at most this many steps wait to be compared with the peak |w| (a few MB at most).
PEAK_READ_STEPS = 1000


class ImpedanceController(Supervisor, Pressing):
    """See the module docstring. ``params``: the resolved controller parameters (CONTROLLER_SPECS); ``model``: the
    controller's model of the arm (fc_impedance.core.model); ``sim_time``: stamps are the simulator's steps;
    ``log(level, text)``: where reports go ('info', 'warn', 'error'); ``describe_state_source()``: the state topic and
    its publishers, for the second-source reports; ``name`` the node's (its services are ``name``/reset and
    ``name``/reset_fault); ``check_stability`` False lets an offline study run gains the sampled-stability check
    refuses (to see them diverge)."""

    def __init__(self, params: dict, model, *, sim_time: bool = True, log=None, describe_state_source=None,
                 name: str = '/impedance_controller', check_stability: bool = True):
        self.name = name
        self.model = model
        bound = model.contact_mass_bound()
        # The sampled-stability check's contact mass: the model's lightest over its workspace where it knows one, else
        # the target's own translational inertia (the laws divide by it).
        self._contact_mass = bound if bound is not None else float(min(params['impedance.inertia'][:3]))
        self._check_stability = check_stability
        self._adopt(Configuration(params, model, self._contact_mass, check_stability))
        self.sim_time = bool(sim_time)
        self._log = log or (lambda level, text: None)
        self._describe_source = describe_state_source or (lambda: 'the state topic')
        self._law = self.config.laws[params['mode']]
        self._throttles = {name: Throttle() for name in ('state', 'input', 'second_source', 'behind', 'law')}
        # Latest inputs: stamps in integer ns.
        self._state = None            # (ns, q, dq), not yet answered
        self._state_t = 0.0           # its time (s)
        self._state_wall = 0.0
        self._references = {}         # ns -> PoseSample (sim time: a sample may arrive before its state)
        self._reference = None        # the latest (wall time)
        self._wrenches = {}           # ns -> (frame, 6 values), sim time
        self._wrench = None           # the latest (frame, values), wall time
        self._wrench_stream = params['mode'] == 'hogan'  # the node listens to the wrench topic
        self._held_rotation = (None, None)  # (quaternion, matrix): a held orientation is converted once
        self._last_ns = None          # stamp last answered
        self._last_t = 0.0
        self._last_answer_wall = 0.0
        self._last_tau = (0.0,) * model.dof
        self._answered_state = None   # the state last answered: a different one with its stamp is a second source
        self._restart = False         # the next step integrates the laws over one period (a gap, the safe state)
        self._restart_limiter = False  # ... and the rate limit starts from its command (after a stop)
        #: Set by the node while someone listens to the estimate (computed only then).
        self.estimate_wanted = False
        #: True when something a status reader should see at once happened (a fault, a fallback).
        self.status_changed = False
        self._init_supervision()
        self._init_pressing()
        self.steps = 0
        self.episodes = 1
        self.last_compute_us = 0.0
        self.max_compute_us = 0.0
        self._peak_abs_weight = 0.0
        self._unread_weights = []     # the adaptive weight columns of the steps since the peak was last read
        self.singular_steps = 0
        self.near_singularity = False
        self.skipped_steps = 0
        self.ignored_duplicates = 0
        self.resent_commands = 0
        self.error = ''               # the law failed (the safe command answered): ERROR until a step works again
        self._last_saturation_wall = -float('inf')
        self._saturations_seen = 0
        self._last_singular_wall = -float('inf')

    # ---- configuration --------------------------------------------------------------------------------------------
    @property
    def params(self) -> dict:
        return self.config.params

    @property
    def mode(self) -> str:
        """The mode asked for (parameter ``mode``); ``active_mode`` is the law in use while a switch is pending."""
        return self.params['mode']

    @property
    def active_mode(self) -> str:
        return self._law.mode

    @property
    def laws(self) -> dict:
        return self.config.laws

    @property
    def limiter(self):
        return self.config.limiter

    @property
    def weights(self) -> np.ndarray:
        """The adaptive law's weights, whichever mode is active."""
        return self.laws['adaptive'].weights

    @property
    def wants_wrench(self) -> bool:
        """The mode asked for feeds the measured wrench back: the node keeps a subscription to it."""
        return self.laws[self.mode].needs_wrench

    @property
    def period(self) -> float:
        return self.config.period

    def _adopt(self, config: Configuration) -> None:
        """Use ``config`` from now on (what the step reads every period is kept at hand)."""
        self.config = config
        self._rate, self._period, self._limiter = config.rate, config.period, config.limiter
        self._max_advance = MAX_ADVANCE_PERIODS * config.period
        self._steps_per_ns, self._ns_per_step = config.rate / 1e9, 1e9 / config.rate
        self._grid_ns = None  # the stamp _grid_time last read (the rate may have changed)
        state = getattr(self, '_state', None)
        if state is not None:  # a state waiting for an input: its time on the new grid
            t = self._grid_time(state[0])
            self._state_t = state[0] / 1e9 if t is None else t

    def _grid_time(self, ns: int) -> float | None:
        """The time of step k, k T (the very float the offline runner uses), when ``ns`` is step k's stamp; None for
        a stamp off the control-rate grid (its time is then ns / 1e9). The last answer is kept: the node screens a
        state's stamp (``screen_stamp``) before it reads the whole state."""
        if ns == self._grid_ns:
            return self._grid_t
        k = round(ns * self._steps_per_ns)
        t = k * self._period if round(k * self._ns_per_step) == ns else None
        self._grid_ns, self._grid_t = ns, t
        return t

    def check(self, params: dict) -> None:
        """Raise ConfigurationError (the reason) if ``params`` cannot be applied; change nothing."""
        self._check_pressing_change(Configuration(params, self.model, self._contact_mass, self._check_stability))

    def reconfigure(self, params: dict, wall: float = 0.0):
        """Apply a new parameter set at once, or raise ConfigurationError and change nothing. The adaptive law keeps
        its weights (it takes the new settings); the limiter keeps its last command and counters. A switch to a mode
        that needs the wrench while running waits for the first wrench of the new stream (the law in use goes on).
        Returns the command of a pending step the new set lets through (e.g. one that waited for a wrench)."""
        if params == self.params:
            return None
        fresh = Configuration(params, self.model, self._contact_mass, self._check_stability)
        self._check_pressing_change(fresh)
        adaptive, new = self.laws['adaptive'], fresh.laws['adaptive']
        adaptive.robustness = new.robustness
        adaptive.singularity = new.singularity
        adaptive.set_gamma(new.gamma)
        adaptive.lyapunov_q = new.lyapunov_q  # P is recomputed by set_impedance
        adaptive.set_impedance(new.impedance)
        fresh.laws['adaptive'] = adaptive
        fresh.limiter.previous = self.limiter.previous
        fresh.limiter.saturation_count = self.limiter.saturation_count
        old_mode, active, old_params = self.mode, self.active_mode, self.params
        self._adopt_pressing(fresh, old_params)
        self._adopt(fresh)
        self._law = fresh.laws[params['mode']]
        if self.mode != old_mode:
            self._end_wrench_fallback('mode changed')
            self.pending_mode = ''
            if self._law.needs_wrench and not self._wrench_stream and self._last_ns is not None:
                self._law = fresh.laws[active]
                self.pending_mode = self.mode
                self._pending_since = wall
                self._log('info', f'mode {old_mode} -> {self.mode} from the first step whose wrench arrives '
                                  f'({active} until then)')
            else:
                self._log('info', f'mode {old_mode} -> {self.mode} from the next step')
        elif self.pending_mode:
            self._law = fresh.laws[active]
        return self._try_step(wall) if self._state is not None else None

    def wrench_stream_started(self) -> None:
        """The node subscribed to the wrench (a new stream: nothing of the old one counts)."""
        self._wrench_stream = True
        self._wrench, self._wrenches, self._wrench_seen = None, {}, False

    def wrench_stream_stopped(self) -> None:
        self._wrench_stream = False
        self._wrench, self._wrenches = None, {}

    # ---- episodes -------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """A new episode (the plant was reset): the laws, the limiter and the step count start over."""
        self._log('info', f'~/reset: episode {self.episodes + 1}, laws reset')
        for law in self.laws.values():
            law.reset()
        self.limiter.reset()
        self.config.estimator.reset()
        self._last_ns = None
        self._state = None
        self._answered_state = None
        self.run_is_finished = False
        self.episodes += 1
        self._peak_abs_weight = 0.0
        self._unread_weights = []
        for judge in self.config.latency.judges.values():
            judge.reset()
        self._reset_pressing()

    # ---- the step -------------------------------------------------------------------------------------------------
    def update(self, ns: int, q, dq, reference, wrench=None, wall: float = 0.0):
        """One control step with every input at hand (the offline runner): the reference sample and, when the mode
        needs it, the measured wrench (force, or force and moment, of the arm on the environment in the base frame).
        The same decisions as the messages': returns the Command, or None if an input the step needs is missing.

        While nothing is pending or latched (no fault, stale state, fallback, pending mode or held state) and the
        inputs are on the grid and whole, it steps at once; otherwise it hands the inputs to the message handlers."""
        law = self._law
        last = self._last_ns
        if (last is not None and ns > last and self._state is None and self.sim_time
                and not (self.fault or self.pending_mode or self.wrench_fallback or self.stale or self._shaping)):
            t = self._grid_time(ns)
            if t is not None and (not law.needs_wrench or (wrench is not None and self._wrench_stream
                                                           and len(wrench) == 6 and math.isfinite(sum(wrench)))):
                self._reference = reference  # the latest, as _take_reference keeps it (a force target's frame)
                self._hold_state((ns, q, dq), t, wall)
                return self._step(self._state, law, reference, wrench if law.needs_wrench else None, wall)
        self._take_reference(ns, reference)
        if wrench is not None and self._wrench_stream:
            self.on_wrench(ns, '', wrench, wall)
        return self.on_state(ns, q, dq, 0, wall)

    def _try_step(self, wall: float):
        state = self._state
        ns = state[0]
        if self.fault:
            return self._answer_safe(state, wall)
        if self.pending_mode and self._wrench_seen:
            self._law = self.laws[self.pending_mode]
            self.pending_mode = ''
            self.mode_switch_ns = ns
            self._log('info', f'the wrench is received: {self.mode} from t = {ns / 1e9:.6f} s')
        law = self._law
        reference = self._references.get(ns) if self.sim_time else self._reference
        if reference is None:
            return None
        wrench = None
        if law.needs_wrench:
            if self.wrench_fallback and self._wrench_back and self.params['wrench.recover']:
                self._end_wrench_fallback('the wrench is back')
            if not self.wrench_fallback:
                entry = self._wrenches.get(ns) if self.sim_time else self._wrench
                if entry is None:
                    return None  # wait for it; tick() falls back after wrench.timeout_s
                frame, values = entry
                if not math.isfinite(sum(values)):
                    if not self._start_wrench_fallback(ns, f'non-finite wrench {list(values)} at t = '
                                                           f'{ns / 1e9:.6f} s', wall):
                        self._state = None
                        return None
                else:
                    wrench = self._in_base_frame(values, state[1]) if frame == self.model.tool_frame else values
            if self.wrench_fallback:
                law = self.laws['force_cancel']
        if self._shaping:  # force control, a calibration or a target waiting for its step
            return self._shaped_step(state, law, reference, wrench, wall)
        return self._step(state, law, reference, wrench, wall)

    def _in_base_frame(self, values, q):
        """A wrench measured in the tool frame (an F/T sensor's own) turned into the base frame's axes."""
        rotation = self.model.tool_pose(np.asarray(q, dtype=float))[1]
        values = np.asarray(values, dtype=float)
        return np.concatenate([rotation @ values[:3], rotation @ values[3:]])

    def _step(self, state, law, reference, wrench, wall: float):
        ns, q, dq = state
        t = self._state_t  # the step's time exactly as the runner's (on_state read it from the stamp)
        period = self._period
        if self._last_ns is None:
            dt = period
        elif self._restart:
            dt = self._restart_from(period)
        else:
            dt = t - self._last_t
            if dt > 1.5 * period:
                self._fell_behind(round(dt / period) - 1, t, wall)
            elif abs(dt - period) < 1e-9 * period:
                dt = period  # one step: exactly the runner's period, not t_k - t_k-1 rounded
        started = time.perf_counter_ns()
        try:
            if law.mode == 'adaptive':
                self._track_weights(law)
            tau = self._limiter.limit(law.torque_values(t, q, dq, reference, wrench), dt)
        except FcImpedanceError as error:  # a non-finite torque (or a strict singularity): the safe command instead
            return self._law_failed(ns, error, state, wall)
        law.advance(dt if dt < self._max_advance else self._max_advance)
        elapsed = (time.perf_counter_ns() - started) / 1000.0
        command = self._answer(ns, t, tau, 'control', law.mode, wall)
        if law is not self._law:
            self.wrench_fallback_steps += 1
        if self.estimate_wanted and not law.needs_wrench:
            command.estimate = self._estimate(law.mode, t, q, dq, reference)
        near = law.near_singularity
        self.near_singularity = near
        if near:
            self.singular_steps += 1
            self._last_singular_wall = wall
        self.last_compute_us = elapsed
        if elapsed > self.max_compute_us:
            self.max_compute_us = elapsed
        if self.error:
            self.error = ''
        return command

    def _restart_from(self, period: float) -> float:
        """After a stop (stale states, the safe state): the laws integrate one period, the rate limit and the
        estimate start over."""
        self._restart = False
        if self._restart_limiter:
            self._restart_limiter = False
            self._limiter.reset()
        self.config.estimator.reset()
        return period

    def _answer(self, ns: int, t: float, tau: tuple, kind: str, mode: str, wall: float) -> Command:
        self._last_answer_wall = wall
        self._references.pop(ns, None)
        self._wrenches.pop(ns, None)
        self._answered_state = self._state
        self._state = None
        self._last_ns = ns
        self._last_t = t
        self._last_tau = tau
        self.steps += 1
        return Command(ns, tau, kind, mode)

    def _answer_safe(self, state, wall: float) -> Command:
        """The safe command for ``state``: the model's gravity minus joint damping (hold) or zero, limited."""
        ns, q, dq = state
        if self.params['safe_state'] == 'hold':
            tau = self.model.gravity_torque(np.asarray(q, dtype=float)) \
                - self.params['safe_state_damping'] * np.asarray(dq, dtype=float)
        else:
            tau = (0.0,) * len(q)
        t = stamp_time(ns, self.config.rate)
        dt = self.period if self._last_ns is None else max(t - self._last_t, self.period)
        command = self._answer(ns, t, self.limiter.limit(tau, dt), 'safe', '', wall)
        self.safe_steps += 1
        self._restart = True  # the laws start over when normal control resumes
        return command

    def _law_failed(self, ns: int, error, state, wall: float) -> Command:
        """The law gave no usable torque for ``state``: ERROR, and the safe command answers it."""
        self.error = f'law failed at t = {ns / 1e9:.6f} s: {error}'
        if self._throttles['law'].ready(wall):
            self._log('error', f'{self.error}; sending the safe command')
        return self._answer_safe(state, wall)

    def _estimate(self, mode: str, t: float, q, dq, reference):
        """The task's rows of the sensorless wrench estimate, padded to force and moment (6 values), or None."""
        estimator = self.config.estimator
        if estimator.mode != estimator_mode(mode):
            estimator.set_mode(estimator_mode(mode))
            estimator.reset()
        try:
            rows = estimator.update(t, q, dq, reference).tolist()
        except FcImpedanceError:  # at a singularity the task-space inertia is undefined: start over after it
            estimator.reset()
            return None
        return tuple(rows + [0.0] * (6 - len(rows)))

    def _fell_behind(self, skipped: int, t: float, wall: float) -> None:
        """States went unanswered (real time: the loop was slower than the control period; or states lost)."""
        self.skipped_steps += skipped
        if self._throttles['behind'].ready(wall):
            self._log('warn', f'{skipped} step(s) before t = {t:.6f} s went unanswered ({self.skipped_steps} in '
                              'all): their states were lost, refused or late (in real time the loop needs its '
                              'command within one period)')

    def _track_weights(self, law) -> None:
        """Keep the weights this step uses for ``peak_abs_weight`` (packed: the law's weight_record). Their |w| are
        compared in bulk by numpy, when the peak is read or every PEAK_READ_STEPS steps: 42 comparisons a step in
        Python cost more than the adaptive law's own update."""
        unread = self._unread_weights
        unread.append(law.weight_record)
        if len(unread) >= PEAK_READ_STEPS:
            self._read_peak()

    def _read_peak(self) -> None:
        values = np.frombuffer(b''.join(self._unread_weights))
        self._unread_weights = []
        if values.size:
            peak = float(np.fmax.reduce(np.abs(values)))  # NaN weights (a failed law) are not a peak
            if peak > self._peak_abs_weight:
                self._peak_abs_weight = peak

    @property
    def peak_abs_weight(self) -> float:
        """The largest |w| of the adaptive weights any command of this episode used."""
        if self._unread_weights:
            self._read_peak()
        return self._peak_abs_weight

    # ---- references -----------------------------------------------------------------------------------------------
    def make_reference(self, frame: str, position, quaternion, velocity, acceleration):
        """The PoseSample of one reference message (the same conversion offline): position, velocity, acceleration
        in the base frame, the orientation as the quaternion (x, y, z, w) turned into a matrix (once per
        orientation held). FcImpedanceError for a foreign frame or a value that is not finite."""
        if frame and frame != self.model.base_frame:
            raise FcImpedanceError(f"reference in frame {frame!r}; this controller's base_frame is "
                                   f'{self.model.base_frame!r}')
        held, rotation = self._held_rotation
        # The held quaternion passed the finiteness check (and NaN equals nothing): only a new one is checked.
        if not math.isfinite(sum(position) + sum(velocity) + sum(acceleration)
                             + (0.0 if quaternion == held else sum(quaternion))):
            raise FcImpedanceError(f'a reference value is not finite: position {list(position)}, quaternion '
                                   f'{list(quaternion)}, velocity {list(velocity)}, acceleration {list(acceleration)}')
        if quaternion != held:
            rotation = IDENTITY_ROTATION if tuple(quaternion) == (0.0, 0.0, 0.0, 1.0) else _rotation(quaternion)
            self._held_rotation = (quaternion, rotation)
        return PoseSample(position, velocity, acceleration, rotation)

    def on_reference(self, ns: int, frame: str, position, quaternion, velocity, acceleration, wall: float):
        """A reference message's values; the command of a state that waited for it, if any."""
        try:
            sample = self.make_reference(frame, position, quaternion, velocity, acceleration)
        except FcImpedanceError as error:
            self.reject_input('reference', f'{error} (t = {ns / 1e9:.6f} s)', wall)
            return None
        self._take_reference(ns, sample)
        return self._try_step(wall) if self._state is not None else None

    def _take_reference(self, ns: int, sample) -> None:
        self._references[ns] = sample
        self._reference = sample
        if len(self._references) > REFERENCE_BUFFER:  # nobody consumed them (no states): keep the newest half
            trim(self._references)

    # ---- status ---------------------------------------------------------------------------------------------------
    def status_values(self) -> dict:
        values = {
            'mode': self.mode, 'active_mode': self.active_mode, 'pending_mode': self.pending_mode,
            'steps': self.steps, 'last_compute_us': round(self.last_compute_us, 1),
            'max_compute_us': round(self.max_compute_us, 1), 'ignored_duplicates': self.ignored_duplicates,
            'resent_commands': self.resent_commands, 'rejected_states': self.rejected_states,
            **{f'rejected_{kind}': count for kind, count in self.rejections.items()},
            'last_rejection': self.last_rejection, 'rejected_inputs': self.rejected_inputs,
            'foreign_states': self.foreign_states, 'second_source_states': self.second_source_states,
            'skipped_steps': self.skipped_steps, 'episodes': self.episodes,
            'saturations': self.limiter.saturation_count, 'saturated': self.limiter.saturated,
            'effort_limits': list(self.limiter.limits), 'near_singularity': self.near_singularity,
            'singular_steps': self.singular_steps, 'stale': self.stale, 'stale_episodes': self.stale_episodes,
            'state_age_ms': round(self.last_age_ns / 1e6, 3), 'max_state_age_ms': round(self.max_age_ns / 1e6, 3),
            'tolerated_delay_steps': self.tolerated_delay_steps, 'late_states': self.late_states,
            'mean_state_age_ms': round(self._judge().mean_age_ns / 1e6, 3),
            'latency_fault': self._fault_kind == 'latency', 'fault': self.fault,
            'latency_faults': self.latency_faults, 'safe_steps': self.safe_steps,
            'wrench_subscription': self._wrench_stream, 'wrench_fallback': self.wrench_fallback,
            'wrench_fallbacks': self.wrench_fallbacks, 'wrench_fallback_steps': self.wrench_fallback_steps,
        }
        if self.wrench_fallback:
            values['wrench_fallback_since_s'] = self.wrench_fallback_since_ns / 1e9
        columns = self.laws['adaptive'].weight_columns  # kept while another mode is active
        values['weights_norm'] = round(float(np.sqrt(sum(w * w for column in columns for w in column))), 6)
        values['max_abs_weight'] = max(max(map(abs, column)) for column in columns)
        values['peak_abs_weight'] = self.peak_abs_weight
        values.update(self.pressing_status())
        return values

    def health(self, wall: float):
        """(level, message, values): the worst current condition first."""
        count = self.limiter.saturation_count
        if count != self._saturations_seen:
            self._saturations_seen = count
            self._last_saturation_wall = wall
        if self.fault:
            level, message = ERROR, self.fault
        elif self.error:
            level, message = ERROR, self.error
        elif self.stale:
            level, message = WARN, (f'stale: no valid joint state for more than {self.params["state_timeout_s"]:g} '
                                    's; not commanding')
        elif self.pending_mode and wall - self._pending_since > self.wrench_first_timeout_s:
            level, message = WARN, (f'{self.pending_mode} asked for, but no wrench yet: {self.active_mode} goes on')
        elif self.wrench_fallback:
            level, message = WARN, (f'hogan without its force sensor ({self.wrench_fallback_reason}): force_cancel '
                                    f'since t = {self.wrench_fallback_since_ns / 1e9:.6f} s')
        elif self.pressing_health() is not None:
            level, message = WARN, self.pressing_health()
        elif wall - self._last_reject_wall < HEALTH_MEMORY_S:
            level, message = WARN, (f'{self.rejected_states} joint state(s) and {self.rejected_inputs} other '
                                    f'input(s) rejected; last: {self.last_rejection or "an input"}')
        elif wall - self._last_saturation_wall < HEALTH_MEMORY_S:
            level, message = WARN, f'effort saturated ({count} commands clipped to the limits)'
        elif wall - self._last_singular_wall < HEALTH_MEMORY_S:
            level, message = WARN, f'near a singularity ({self.singular_steps} steps with the damped inverse)'
        elif self._last_ns is None and self.steps == 0:
            level, message = OK, f'{self.mode}: waiting for joint states'
        else:
            level, message = OK, f'{self.mode}: {self.steps} steps'
        return level, message, self.status_values()


def _rotation(quaternion) -> np.ndarray:
    """The rotation matrix of a quaternion (x, y, z, w), normalised (identity for a zero one), read-only."""
    import pinocchio as pin  # only for a non-trivial orientation: the paper's arm needs none
    x, y, z, w = quaternion
    norm = float(np.sqrt(x * x + y * y + z * z + w * w))
    rotation = np.eye(3) if norm < 1e-9 else pin.Quaternion(w / norm, x / norm, y / norm, z / norm).matrix()
    rotation.flags.writeable = False
    return rotation
