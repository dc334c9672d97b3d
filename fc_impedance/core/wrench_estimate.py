"""Sensorless estimate of the contact force from the closed loop's target impedance, eqs. (13) and (9).

Under the force-cancel law (12) the arm obeys eq. (13),
    M (x'' - x_d'') + B (x' - x_d') + K (x - x_d) = -M D_x^-1 F_ext,
so
    F_ext = -D_x M^-1 [M (x'' - x_d'') + B e' + K e] = D_x (a - x''),   a = x_d'' - M^-1 (B e' + K e):
a is the acceleration the target impedance asks for (the law commands it), x'' the one the arm has; the force is
the arm's Cartesian inertia D_x times the acceleration deficit. Under Hogan's law (10) the arm obeys eq. (9),
M (x'' - x_d'') + B e' + K e = -F_ext, so F_ext = M (a - x''). ``mode`` picks the form: 'force_cancel' and
'adaptive' use eq. (13) with the D_x of the controller's model, 'hogan' uses eq. (9).
In adaptive mode eq. (13) holds only as far as the Fourier estimate h^ has converged to h (eq. 15 -> 13), and the
estimate carries the approximation error h^ - h as a force: in the paper's Case 2 that is up to 180 N in free space
and a median error of about 45 % in contact (test_wrench_estimate.py). ``closed_loop_known`` is False there: do not
present that estimate as a force measurement.

Acceleration. x' = J q' is measured (from q, q'); x'' is its finite difference over one control period,
(x'_k - x'_k-1) / T, low-passed by a first-order filter with cutoff f_c (tau = 1 / (2 pi f_c)), discretized
exactly for a held input:  F^_k = F^_k-1 + alpha (F_raw,k - F^_k-1),  alpha = 1 - exp(-T / tau).
The filter acts on the whole force estimate, F^ = LPF[W (a - x'')], not on x'' alone: for a slowly varying W that
is the formula with x'' and a filtered alike, so the filter only delays the force. Filtering x'' alone would let
the large free-space accelerations (about 1000 m/s^2 in the paper's start-up transient) through its lag as
spurious forces (358 N at 50 Hz in Case 1's start-up; 0.06 N this way).

Sampling. The controller holds its command over [t_k-1, t_k), computed from the sample at t_k-1, so the
difference quotient is the mean acceleration under the command of t_k-1: the raw estimate pairs it with a_k-1 and
D_x(q_k-1) of that sample, F_raw,k = W_k-1 (a_k-1 - (x'_k - x'_k-1) / T), the mean force over the period. In free
space this is zero to within the model's drift over one period (0.1 N in the paper's start-up, where pairing with
a_k instead gives 670 N). This assumes no delay between sample and command (the offline runner and
the lockstep graph); a period of delay misaligns a and x'' during fast transients, not in steady contact. It also
assumes the command is applied as computed: while an effort limiter clips it, the missing acceleration reads as a
(phantom) force.

Lag: the raw estimate is the mean over the last period (T/2 old); the filter adds T / (exp(T / tau) - 1) ~ tau - T/2
for slowly varying forces, so the estimate lags the force by ``lag_s`` = T/2 + T / (exp(T / tau) - 1) ~ tau
(3.2 ms at the default 50 Hz). The error it causes is about lag_s * dF/dt.

Use: call ``update`` once per control step, with the same
state and reference sample the law used for that step's command. A sample with the same t as the previous one
changes nothing and returns the current estimate. The first sample after construction or ``reset``, a time that
goes back, or a gap of more than MAX_GAP_PERIODS periods (re)starts the difference quotient: that sample returns
the last estimate ((0, 0) after a reset) and ``ready`` is False until the next one.
"""

import math

import numpy as np

from fc_impedance.core.errors import ConfigurationError, SingularConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import check_mode
from fc_impedance.core.scipy_linalg import lapack
from fc_impedance.core.task_space import COUPLINGS, block_diagonal_inertia_times
from fc_impedance.core.validation import positive_float

#: Default cutoff (Hz) of the first-order filter on the estimate: 3.2 ms of lag; noise on x' is amplified by
#: about D_x / T before it, so a real sensor stack may want less.
DEFAULT_CUTOFF_HZ = 50.0
#: A sample more than this many control periods after the previous one restarts the difference quotient.
MAX_GAP_PERIODS = 5.0
#: Modes whose closed loop is eq. (13) (weight D_x); the others ('hogan') use eq. (9) (weight M).
EQ13_MODES = ('force_cancel', 'adaptive')


class _FilteredEstimate:
    """What both estimators share: the period, the first-order filter, the mode's closed loop."""

    def __init__(self, period: float, cutoff_hz: float | None, mode: str):
        self.period = positive_float(period, 'estimator period')
        if cutoff_hz is not None:
            cutoff_hz = positive_float(cutoff_hz, 'estimator cutoff_hz')
            if cutoff_hz >= 0.5 / self.period:
                raise ConfigurationError(f'estimator cutoff_hz {cutoff_hz:g} must be below the Nyquist frequency '
                                         f'{0.5 / self.period:g} Hz of the control rate; lower it or pass None')
        self.cutoff_hz = cutoff_hz
        self._tau = 1.0 / (2.0 * math.pi * cutoff_hz) if cutoff_hz is not None else 0.0
        self._alpha_nominal = self._alpha(self.period)
        self.set_mode(mode)

    def set_mode(self, mode: str) -> None:
        """Switch between eq. (13) ('force_cancel', 'adaptive') and eq. (9) ('hogan') from the next sample on."""
        self.mode = check_mode(mode)
        self._eq13 = self.mode in EQ13_MODES

    @property
    def ready(self) -> bool:
        """True once the estimate rests on a difference quotient (from the second sample on)."""
        return self._filtered

    @property
    def closed_loop_known(self) -> bool:
        """True when the mode's closed loop is exactly eq. (13) or (9) (given an exact model): not in adaptive mode."""
        return self.mode != 'adaptive'

    @property
    def lag_s(self) -> float:
        """Delay (s) of the estimate behind a slowly varying force at the nominal period: T/2 + filter delay."""
        alpha = self._alpha_nominal
        return self.period * (0.5 + (1.0 - alpha) / alpha)

    def _alpha(self, dt: float) -> float:
        return 1.0 if self._tau == 0.0 else -math.expm1(-dt / self._tau)


class WrenchEstimator(_FilteredEstimate):
    """The estimate for any model and task space (docs/task_space.md): eq. (13) with the task-space inertia
    Λ = (J D^-1 J^T)^-1 of the controller's model (the paper's D_x for its arm; for a redundant arm the dynamically
    consistent null-space projection leaves the task loop as eq. 13 says), eq. (9) with M for 'hogan'. The result is
    the task's rows of the wrench the arm exerts, base frame: [Fx, Fy] (planar_xy), [Fx, Fy, Fz] (position),
    [Fx, Fy, Fz, Tx, Ty, Tz] (pose; the moment about the tool origin). Sampling, pairing and filter: the module
    docstring; x'' is the difference quotient of the task velocity J q' (the angular velocity for the orientation
    rows, whose error rate the laws take it to be). ``robot``: any model of fc_impedance.core.model. ``coupling``: the
    force-cancel law's (TaskForceCancelLaw); with 'decoupled' its loop is Λ (x'' - x_d'') = Λ_bd (a - x_d'') - F, so
    F = Λ (x_d'' - x'') + Λ_bd (a - x_d'')."""

    def __init__(self, robot, task, impedance: TargetImpedance, period: float,
                 cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, mode: str = 'force_cancel', coupling: str = 'full'):
        if impedance.dimension != task.dimension:
            raise ConfigurationError(f'the estimator needs a target impedance of {task.dimension} coordinates for '
                                     f'task {task.name!r}, got {impedance.dimension}')
        if coupling not in COUPLINGS or (coupling == 'decoupled' and not task.has_orientation):
            raise ConfigurationError(f'the estimator\'s coupling must be one of {", ".join(COUPLINGS)} (decoupled for '
                                     f'task pose only), got {coupling!r} for task {task.name!r}')
        self.coupling = coupling
        self.robot, self.task = robot, task
        #: The calibrated model error (fc_impedance.core.estimate_calibration.JointResidual) or None: its torque
        #: tau_u(q', q'') is removed from the acceleration deficit as J D^-1 tau_u before the weighting.
        self.residual = None
        super().__init__(period, cutoff_hz, mode)
        self.set_impedance(impedance)
        self.reset()

    def set_impedance(self, impedance: TargetImpedance) -> None:
        self.impedance = impedance

    def reset(self) -> None:
        # (t, task velocity, commanded acceleration, weight, is it Λ^-1's factor, correction, (J D^-1, q') or None)
        self._previous = None
        self._estimate = np.zeros(self.task.dimension)
        self._filtered = False

    @property
    def estimate(self) -> np.ndarray:
        return self._estimate.copy()

    def update(self, t: float, q, dq, reference) -> np.ndarray:
        """The task's wrench rows (N, N m) at sample time t from q, q' and the reference (a PoseSample); raises
        SingularConfigurationError where Λ does not exist (the caller resets and starts over after it)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        position, rotation, jacobian, _, mass_inverse, _ = self.robot.control_terms(q, dq)
        jacobian = jacobian[self.task.rows]
        velocity = jacobian @ dq
        error, rate, acceleration_desired = self.task.targets(position, rotation, velocity, reference)
        impedance = self.impedance
        commanded = acceleration_desired - impedance.inertia_inv_damping @ rate \
            - impedance.inertia_inv_stiffness @ error
        correction = None
        if self._eq13:  # the weight is Λ, kept as the Cholesky factor of Λ^-1 = J D^-1 J^T (applied by a solve)
            inverse_inertia = jacobian @ mass_inverse @ jacobian.T
            weight, info = lapack.dpotrf(inverse_inertia)
            if info != 0:
                raise SingularConfigurationError(f'the task-space inertia is singular at q = {q.tolist()}')
            if self.coupling == 'decoupled' and self.mode == 'force_cancel':  # (Λ_bd - Λ) (a - x_d'')
                feedback = commanded - acceleration_desired
                correction = block_diagonal_inertia_times(inverse_inertia, feedback) \
                    - lapack.dpotrs(weight, feedback)[0]
        else:
            weight = impedance.inertia
        previous = self._previous
        if previous is not None and t == previous[0]:
            return self.estimate  # the same sample again: nothing new
        mobility = None if self.residual is None else (jacobian @ mass_inverse, dq)
        self._previous = (t, velocity, commanded, weight, self._eq13, correction, mobility)
        if previous is None:
            return self.estimate
        t0, velocity0, commanded0, weight0, factored, correction0, mobility0 = previous
        dt = t - t0
        if not 0.0 < dt <= MAX_GAP_PERIODS * self.period:
            self._filtered = False
            return self.estimate
        deficit = commanded0 - (velocity - velocity0) / dt  # mean force over [t0, t], as the 2-link one
        if mobility0 is not None and self.residual is not None:  # the calibrated model error, paired the same way
            joint_mobility, dq0 = mobility0
            deficit = deficit - joint_mobility @ self.residual.torque(0.5 * (dq0 + dq), (dq - dq0) / dt)
        raw = lapack.dpotrs(weight0, deficit)[0] if factored else weight0 @ deficit
        if correction0 is not None:
            raw = raw + correction0
        if not self._filtered:
            self._estimate = raw
            self._filtered = True
        else:
            alpha = self._alpha_nominal if abs(dt - self.period) <= 1e-9 * self.period else self._alpha(dt)
            self._estimate = self._estimate + alpha * (raw - self._estimate)
        return self.estimate
