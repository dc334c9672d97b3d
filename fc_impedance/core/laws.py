"""The three impedance control laws of the paper, behind one interface.

- ``HoganLaw``        eq. (10): model-based, needs the measured contact force; closed loop = eq. (9).
- ``ForceCancelLaw``  eq. (12): the same law without the force term; closed loop = eq. (13). No sensor, no estimator.
- ``AdaptiveLaw``     eq. (14) with update law (19): no dynamic model, h(t) approximated by a Fourier series.

Eqs. (10) and (12) are evaluated in their computed-torque form, which is algebraically identical and needs one
Jacobian solve instead of forming D_x and C_x (J^T D_x = D J^-1, J^T C_x x' = C q' - D J^-1 J' q', J^T g_x = g):

    tau = D J^-1 (a - J' q') + C q' + g  [+ J^T F - D J^-1 M^-1 F  for Hogan],   a = x_d'' - M^-1 (B e' + K e).

test/test_laws.py checks this form against the literal eqs. (10)/(12) built from ``TwoLinkArm.cartesian_dynamics``.

These are the paper's arm's own implementation of the task-space laws of ``fc_impedance.core.task_laws`` (task
``planar_xy``, where J is square and the task-space inertia is the paper's D_x): the same interface, so the
controller and every loop take either, and ``build_law`` picks this one for a ``TwoLinkArm``. They compute on plain
floats, which for a 2×2 model is about 20× cheaper than numpy and keeps the paper's numbers exactly.

Interface (as the task-space laws): ``torque(t, q, dq, reference, wrench)`` evaluates the law at one sample (q, q' and
the reference's vectors as sequences of floats; the first two components of the reference and of the wrench are the
plane's); ``advance(dt)`` integrates the law's own state (the adaptive weights) over one control period from the
sample last evaluated; ``reset()`` starts an episode over. ``torque_scalars(...)`` is the same on plain floats.
"""

import math
import struct
from dataclasses import dataclass
from itertools import repeat
from operator import add, mul

import numpy as np

from fc_impedance.core.adaptation import ContactGate, GateSettings
from fc_impedance.core.arm import TwoLinkArm, check_not_singular
from fc_impedance.core.errors import ConfigurationError, ShapeError, UnknownModeError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.scipy_linalg import solve_continuous_lyapunov
from fc_impedance.core.validation import as_matrix, positive_float

MODES = ('hogan', 'force_cancel', 'adaptive')


@dataclass(frozen=True)
class SingularityDamping:
    """Near a singularity, replace J^-1 by the damped least-squares inverse J^T (J J^T + lambda^2 I)^-1.

    Manipulability w = |det J| (m^2). Below ``threshold`` the damping grows as lambda^2 = max_damping^2 (1 - (w /
    threshold)^2) (Nakamura's variable damping), so the torque stays finite at w = 0 and continuous at the
    threshold. The paper's path keeps w >= 0.35 m^2, far above the default 0.02 m^2 (q2 about 2 degrees).
    """

    threshold: float = 0.02
    max_damping: float = 0.05

    def __post_init__(self):
        positive_float(self.threshold, 'singularity threshold')
        positive_float(self.max_damping, 'singularity max_damping')


class ControlLaw:
    """Common interface. Subclasses set ``mode`` and ``needs_wrench`` and implement ``torque_scalars``."""

    mode = ''
    needs_wrench = False
    uses_dynamics = True
    #: J is square: no null space, no posture.
    redundant = False

    def __init__(self, arm: TwoLinkArm, impedance: TargetImpedance,
                 singularity: SingularityDamping | None = SingularityDamping(), task=None):
        from fc_impedance.core.task_space import TaskSpace
        task = TaskSpace('planar_xy') if task is None else task
        if task.name != 'planar_xy':
            raise ConfigurationError(f"the paper's two-link arm moves in its plane: task planar_xy, got {task.name!r}")
        if impedance.dimension != 2:
            raise ConfigurationError(f'the target impedance of the planar task has 2 coordinates, got '
                                     f'{impedance.dimension}: give M, B and K 2 values')
        self.arm = self.robot = arm
        self.task = task
        self.impedance = impedance
        self.singularity = singularity
        #: True when the last evaluation used the damped inverse (reported in the controller's status).
        self.near_singularity = False
        self._set_impedance_scalars(impedance)

    def require_regular(self, q, what: str) -> None:
        """Refuse a configuration ``what`` (a scenario's start) at or near a singularity of the arm: |det J| below
        the singularity threshold (SingularConfigurationError with the numbers)."""
        from fc_impedance.core.errors import SingularConfigurationError
        q1, q2 = (float(v) for v in q)
        _, _, j11, j12, j21, j22, _, _ = self.arm.kinematics_scalars(q1, q2, 0.0, 0.0)
        det = abs(j11 * j22 - j12 * j21)
        threshold = (self.singularity or SingularityDamping()).threshold
        if det >= threshold:
            return
        kind = 'singular' if det < 1e-12 else 'near-singular'
        raise SingularConfigurationError(f'task planar_xy is {kind} at {what}, q = {[round(q1, 4), round(q2, 4)]}: '
                                         f'|det J| = {det:.3g}, below singularity.threshold {threshold:g}: choose a '
                                         'configuration away from it')

    def reset(self) -> None:
        """A new episode (stateless laws: nothing to forget)."""

    def _solve_jacobian(self, j11, j12, j21, j22, det, rx, ry, q):
        """J^-1 [rx, ry], or the damped least-squares solution near a singularity (strict: raise there)."""
        policy = self.singularity
        if policy is None:
            check_not_singular(det, q)
        elif abs(det) < policy.threshold:
            self.near_singularity = True
            ratio = abs(det) / policy.threshold
            damping = policy.max_damping * policy.max_damping * (1.0 - ratio * ratio)
            a11 = j11 * j11 + j12 * j12 + damping  # J J^T + lambda^2 I
            a12 = j11 * j21 + j12 * j22
            a22 = j21 * j21 + j22 * j22 + damping
            det_a = a11 * a22 - a12 * a12
            y1, y2 = (a22 * rx - a12 * ry) / det_a, (a11 * ry - a12 * rx) / det_a
            return j11 * y1 + j21 * y2, j12 * y1 + j22 * y2
        self.near_singularity = False
        return (j22 * rx - j12 * ry) / det, (j11 * ry - j21 * rx) / det

    def _set_impedance_scalars(self, impedance: TargetImpedance) -> None:
        (self._mib11, self._mib12), (self._mib21, self._mib22) = impedance.inertia_inv_damping.tolist()
        (self._mik11, self._mik12), (self._mik21, self._mik22) = impedance.inertia_inv_stiffness.tolist()
        (self._mi11, self._mi12), (self._mi21, self._mi22) = impedance.inertia_inv.tolist()

    def set_impedance(self, impedance: TargetImpedance) -> None:
        """Swap the target impedance (validated by TargetImpedance); takes effect at the next sample."""
        self.impedance = impedance
        self._set_impedance_scalars(impedance)

    def torque(self, t: float, q, dq, reference, wrench=None) -> np.ndarray:
        """Joint torques (N m) at time t for state (q, q'), a reference sample (``PoseSample`` or anything with
        ``position``, ``velocity``, ``acceleration`` of at least the plane's two components) and the measured wrench
        (force of the arm on the environment, base frame; its first two components are the plane's)."""
        return np.array(self.torque_values(t, q, dq, reference, wrench))

    def torque_values(self, t: float, q, dq, reference, wrench=None) -> tuple:
        """``torque`` as a tuple of floats: the controller's per-step call (no array to make and read back)."""
        try:
            q1, q2 = q
            dq1, dq2 = dq
        except (TypeError, ValueError):
            raise ShapeError(f'q and dq need 2 values each, got {q!r} and {dq!r}') from None
        try:  # a PoseSample's floats as given, else any sample's arrays
            position, velocity, acceleration = reference.vectors
        except AttributeError:
            position, velocity, acceleration = reference.position, reference.velocity, reference.acceleration
        ref = (position[0], position[1], velocity[0], velocity[1], acceleration[0], acceleration[1])
        if wrench is None:
            if self.needs_wrench:
                raise ShapeError(f'the {self.mode} law needs the measured contact wrench [Fx, Fy]; got None')
            fx = fy = 0.0
        else:
            if len(wrench) < 2:
                raise ShapeError(f'the wrench needs at least the plane\'s [Fx, Fy], got {list(wrench)}')
            fx, fy = wrench[0], wrench[1]
        return self.torque_scalars(t, q1, q2, dq1, dq2, ref, fx, fy)

    def torque_scalars(self, t, q1, q2, dq1, dq2, ref, fx, fy):
        """(tau1, tau2) from floats; ``ref`` is the 6-tuple of ``Reference.sample_scalars``."""
        raise NotImplementedError

    def advance(self, dt: float) -> None:
        """Integrate internal state over dt (no-op for stateless laws)."""


class ForceCancelLaw(ControlLaw):
    """Eq. (12): Hogan's law without the force-feedback term. Needs the model (D_x, C_x, g_x), not the force."""

    mode = 'force_cancel'
    needs_wrench = False

    def _computed_torque(self, q1, q2, dq1, dq2, ref):
        """Torque of eq. (12) and the pieces Hogan's force term reuses: (tau1, tau2, the arm's control_scalars,
        det J)."""
        xd, yd, vxd, vyd, axd, ayd = ref
        terms = self.arm.control_scalars(q1, q2, dq1, dq2)
        x, y, j11, j12, j21, j22, jdq_x, jdq_y, d11, d12, d22, cdq1, cdq2, g1, g2 = terms
        det = j11 * j22 - j12 * j21
        ex, ey = x - xd, y - yd
        evx, evy = j11 * dq1 + j12 * dq2 - vxd, j21 * dq1 + j22 * dq2 - vyd
        # Desired Cartesian acceleration from the target impedance (eq. 3 in matrix form, without force).
        ax = axd - (self._mib11 * evx + self._mib12 * evy) - (self._mik11 * ex + self._mik12 * ey) - jdq_x
        ay = ayd - (self._mib21 * evx + self._mib22 * evy) - (self._mik21 * ex + self._mik22 * ey) - jdq_y
        qdd1, qdd2 = self._solve_jacobian(j11, j12, j21, j22, det, ax, ay, (q1, q2))
        return d11 * qdd1 + d12 * qdd2 + cdq1 + g1, d12 * qdd1 + d22 * qdd2 + cdq2 + g2, terms, det

    def torque_scalars(self, t, q1, q2, dq1, dq2, ref, fx, fy):
        tau1, tau2, _, _ = self._computed_torque(q1, q2, dq1, dq2, ref)
        return tau1, tau2


class HoganLaw(ForceCancelLaw):
    """Eq. (10): adds the force-feedback term J^T (I - D_x M^-1) F_ext, so it needs the measured wrench."""

    mode = 'hogan'
    needs_wrench = True

    def torque_scalars(self, t, q1, q2, dq1, dq2, ref, fx, fy):
        tau1, tau2, terms, det = self._computed_torque(q1, q2, dq1, dq2, ref)
        _, _, j11, j12, j21, j22, _, _, d11, d12, d22, _, _, _, _ = terms
        # J^T D_x M^-1 F = D J^-1 (M^-1 F)
        mfx = self._mi11 * fx + self._mi12 * fy
        mfy = self._mi21 * fx + self._mi22 * fy
        u1, u2 = self._solve_jacobian(j11, j12, j21, j22, det, mfx, mfy, (q1, q2))
        tau1 += j11 * fx + j21 * fy - (d11 * u1 + d12 * u2)
        tau2 += j12 * fx + j22 * fy - (d12 * u1 + d22 * u2)
        return tau1, tau2


class FourierBasis:
    """z(t) = [c, cos(w t), sin(w t), cos(2 w t), sin(2 w t), …], ``terms`` entries, w = 2 pi / period.

    The paper gives neither the period nor the scale of the constant term. Its ĥ(0) = [-3, 5] with
    ŵ(0) = [-30, 0, …], [50, 0, …] holds only if the constant term is 0.1, so that is the default ``constant``;
    the default period is the reference's (10 s). Both are parameters.
    """

    def __init__(self, terms: int = 21, period: float = 10.0, constant: float = 0.1):
        if isinstance(terms, bool) or not isinstance(terms, (int, np.integer)) or terms < 1 or terms % 2 == 0:
            raise ConfigurationError(f'Fourier basis terms must be an odd integer >= 1 (1 + 2 × harmonics), '
                                     f'got {terms!r}')
        self.terms = int(terms)
        self.harmonics = (self.terms - 1) // 2
        self.period = positive_float(period, 'Fourier basis period')
        self.constant = positive_float(constant, 'Fourier basis constant term')
        self.omega = 2.0 * math.pi / self.period

    def evaluate_list(self, t: float) -> list:
        """z(t) as a list of floats. Harmonics by angle addition: one sin/cos pair per call."""
        c1, s1 = math.cos(self.omega * t), math.sin(self.omega * t)
        values = [self.constant]
        c, s = 1.0, 0.0
        for _ in range(self.harmonics):
            c, s = c * c1 - s * s1, s * c1 + c * s1
            values.append(c)
            values.append(s)
        return values

    def evaluate(self, t: float) -> np.ndarray:
        return np.array(self.evaluate_list(float(t)))


ROBUSTNESS_KINDS = ('none', 'sigma', 'projection')
#: What the adaptive law adds from the controller's model before ĥ: nothing (the paper) or the gravity torque g(q),
#: so that ĥ learns only the rest (for an arm whose masses are known, e.g. from its URDF).
FEEDFORWARDS = ('none', 'gravity')


def check_feedforward(feedforward) -> str:
    if feedforward not in FEEDFORWARDS:
        raise ConfigurationError(f"adaptive feedforward must be one of {', '.join(FEEDFORWARDS)}, got {feedforward!r}")
    return feedforward


@dataclass(frozen=True)
class AdaptiveRobustness:
    """A remedy for the approximation error the paper neglects (eps in h = W^T z + eps): without one, noise and long
    contact can make the weights drift without bound (parameter drift, Ioannou & Sun § 8.4).

    - ``sigma``: switching sigma-modification (Ioannou & Sun § 8.5.2), per column w_i of W:
      w_i' = (update law 19) - sigma_s w_i, with sigma_s = 0 while |w_i| <= bound, growing linearly to ``sigma``
      at |w_i| = 2 bound and ``sigma`` beyond. Inside the bound the law is exactly the paper's.
    - ``projection``: after each update, a column outside the ball |w_i| <= bound is scaled back onto it.
    Choose ``bound`` above the norm of the weights the law needs (the paper starts at |w| = 30 and 50).
    """

    kind: str = 'none'
    bound: float = 200.0
    sigma: float = 1.0

    def __post_init__(self):
        if self.kind not in ROBUSTNESS_KINDS:
            raise ConfigurationError(f"adaptive robustness must be one of {', '.join(ROBUSTNESS_KINDS)}, "
                                     f'got {self.kind!r}')
        try:
            positive_float(self.bound, 'adaptive weight bound')
            positive_float(self.sigma, 'adaptive sigma')
        except ValueError as error:
            raise ConfigurationError(str(error)) from None


class AdaptiveLaw(ControlLaw):
    """Eq. (14): tau = J^T [ĥ + M x_d'' - B e' - K e], ĥ = Ŵ^T z(t); update law (19): Ŵ' = -Γ^-1 z x_e^T P B_e.

    Only the arm's kinematics (x, J) are used: no D, C or g. Ŵ is β×2 (one column per Cartesian axis, the paper's
    ŵ1, ŵ2), Γ = gamma·I (β×β), P solves A_e^T P + P A_e = -Q. The sign: eq. (15) gives x_e' = A_e x_e + B_e W̃^T z
    (eq. 17 as printed has -), and (19) is the law that makes V' = -x_e^T Q x_e / 2 with that + sign.
    The continuous update law is integrated with forward Euler over each control period. ``gate`` freezes it in
    contact (fc_impedance.core.adaptation); ``feedforward`` 'gravity' adds g(q) of ``arm`` to the torque.
    """

    mode = 'adaptive'
    needs_wrench = False
    uses_dynamics = False

    def __init__(self, arm: TwoLinkArm, impedance: TargetImpedance, basis: FourierBasis, gamma: float,
                 lyapunov_q, initial_weights, robustness: AdaptiveRobustness = AdaptiveRobustness(),
                 singularity: SingularityDamping | None = SingularityDamping(), task=None,
                 gate: GateSettings = GateSettings(), feedforward: str = 'none'):
        self.basis = basis
        self.robustness = robustness
        self.gate = None if gate.is_paper_law else ContactGate(gate)
        self.feedforward = check_feedforward(feedforward)
        self.gamma = positive_float(gamma, 'adaptive gamma')
        q_matrix = as_matrix(lyapunov_q, 4, 4, 'adaptive Q')
        if not np.allclose(q_matrix, q_matrix.T) or np.linalg.eigvalsh(q_matrix).min() <= 0.0:
            raise ConfigurationError(f'adaptive Q must be symmetric positive definite, got {q_matrix.tolist()}')
        self.lyapunov_q = q_matrix
        self.initial_weights = as_matrix(initial_weights, basis.terms, 2, 'adaptive initial weights')
        self._initial_x, self._initial_y = self.initial_weights[:, 0].tolist(), self.initial_weights[:, 1].tolist()
        self._pack = struct.Struct(f'{2 * basis.terms}d').pack
        self._record, self._record_of = b'', (None, None)
        super().__init__(arm, impedance, singularity, task)
        self._threshold = (singularity or SingularityDamping()).threshold
        self.reset()

    def _set_impedance_scalars(self, impedance):
        super()._set_impedance_scalars(impedance)
        a_e = impedance.error_dynamics_matrix()
        self.lyapunov_p = solve_continuous_lyapunov(a_e.T, -self.lyapunov_q)
        b_e = np.vstack([np.zeros((2, 2)), impedance.inertia_inv])
        self._pb = (self.lyapunov_p @ b_e).tolist()  # 4×2: x_e^T P B_e = row vector of 2
        (self._m11, self._m12), (self._m21, self._m22) = impedance.inertia.tolist()
        (self._b11, self._b12), (self._b21, self._b22) = impedance.damping.tolist()
        (self._k11, self._k12), (self._k21, self._k22) = impedance.stiffness.tolist()

    def set_gamma(self, gamma: float) -> None:
        self.gamma = positive_float(gamma, 'adaptive gamma')

    def reset(self) -> None:
        """Back to the initial weights."""
        self._wx = self.initial_weights[:, 0].tolist()
        self._wy = self.initial_weights[:, 1].tolist()
        self._pending = None
        if self.gate is not None:
            self.gate.reset()

    @property
    def weights(self) -> np.ndarray:
        """Ŵ (β×2), a copy."""
        return np.column_stack([self._wx, self._wy])

    @property
    def weight_columns(self):
        """(w1, w2) as the law's own lists of floats, without a copy: read, don't modify. Every update makes new
        lists (none is changed in place), so a loop may keep these as the record of this step's weights."""
        return self._wx, self._wy

    @property
    def weight_record(self) -> bytes:
        """Ŵ's columns (w1, then w2) as packed doubles, made once per update: what a loop keeping every step's
        weights, or comparing them in bulk, appends (``np.frombuffer`` reads them back; packing 42 floats costs a
        quarter of putting them into a numpy array one by one)."""
        columns = self._wx, self._wy
        if self._record_of[0] is not columns[0] or self._record_of[1] is not columns[1]:  # new lists: new weights
            self._record = self._pack(*columns[0], *columns[1])
            self._record_of = columns
        return self._record

    def estimate(self, t: float) -> np.ndarray:
        """ĥ(t) = Ŵ^T z(t) with the current weights."""
        return self.weights.T @ self.basis.evaluate(t)

    def torque_scalars(self, t, q1, q2, dq1, dq2, ref, fx, fy):
        xd, yd, vxd, vyd, axd, ayd = ref
        x, y, j11, j12, j21, j22, _, _ = self.arm.kinematics_scalars(q1, q2, dq1, dq2)
        self.near_singularity = abs(j11 * j22 - j12 * j21) < self._threshold  # J^T only: reported, no spike
        ex, ey = x - xd, y - yd
        evx, evy = j11 * dq1 + j12 * dq2 - vxd, j21 * dq1 + j22 * dq2 - vyd
        z = self.basis.evaluate_list(t)
        hx = sum(map(mul, self._wx, z))  # the products summed in order, as a generator would: the same float
        hy = sum(map(mul, self._wy, z))
        fcx = hx + self._m11 * axd + self._m12 * ayd - (self._b11 * evx + self._b12 * evy) \
            - (self._k11 * ex + self._k12 * ey)
        fcy = hy + self._m21 * axd + self._m22 * ayd - (self._b21 * evx + self._b22 * evy) \
            - (self._k21 * ex + self._k22 * ey)
        pb = self._pb
        sx = ex * pb[0][0] + ey * pb[1][0] + evx * pb[2][0] + evy * pb[3][0]
        sy = ex * pb[0][1] + ey * pb[1][1] + evx * pb[2][1] + evy * pb[3][1]
        tau1, tau2 = j11 * fcx + j21 * fcy, j12 * fcx + j22 * fcy
        if self.feedforward == 'gravity':
            _, _, _, _, _, g1, g2 = self.arm.dynamics_scalars(q1, q2, dq1, dq2)
            tau1, tau2 = tau1 + g1, tau2 + g2
        if self.gate is None:
            self._pending = (z, sx, sy)
        else:  # |K e + B e'|: the impedance force of the error, about the contact force in contact
            rx = self._k11 * ex + self._k12 * ey + self._b11 * evx + self._b12 * evy
            ry = self._k21 * ex + self._k22 * ey + self._b21 * evx + self._b22 * evy
            self._pending = (z, sx, sy, t, math.hypot(rx, ry))
        return tau1, tau2

    def advance(self, dt: float) -> None:
        if self._pending is None:
            return
        if self.gate is not None and not self._gate_allows(dt):
            self._pending = None
            return
        z, sx, sy = self._pending[:3]
        gx, gy = -dt * sx / self.gamma, -dt * sy / self.gamma
        kind = self.robustness.kind
        if kind == 'sigma':
            keep_x, keep_y = 1.0 - dt * self._leakage(self._wx), 1.0 - dt * self._leakage(self._wy)
            self._wx = [keep_x * w + gx * zj for w, zj in zip(self._wx, z, strict=True)]
            self._wy = [keep_y * w + gy * zj for w, zj in zip(self._wy, z, strict=True)]
        else:
            self._wx = list(map(add, self._wx, map(mul, repeat(gx), z)))  # w + gx z_j, element by element
            self._wy = list(map(add, self._wy, map(mul, repeat(gy), z)))
            if kind == 'projection':
                self._wx, self._wy = self._project(self._wx), self._project(self._wy)
        self._pending = None

    def _gate_allows(self, dt: float) -> bool:
        """Run the contact gate for the pending sample: roll back on entering contact, leak while adapting."""
        t, impedance_force = self._pending[3:]
        adapt, restored = self.gate.decide(t, impedance_force, lambda: (list(self._wx), list(self._wy)))
        if restored is not None:
            self._wx, self._wy = list(restored[0]), list(restored[1])
        keep = self.gate.keep_factor(dt)
        if adapt and keep != 1.0:
            toward = 1.0 - keep
            self._wx = [keep * w + toward * w0 for w, w0 in zip(self._wx, self._initial_x, strict=True)]
            self._wy = [keep * w + toward * w0 for w, w0 in zip(self._wy, self._initial_y, strict=True)]
        return adapt

    def _leakage(self, column) -> float:
        """sigma_s of the switching sigma-modification for one weight column."""
        bound, norm = self.robustness.bound, math.sqrt(sum(w * w for w in column))
        if norm <= bound:
            return 0.0
        return self.robustness.sigma * min(norm / bound - 1.0, 1.0)

    def _project(self, column):
        norm = math.sqrt(sum(w * w for w in column))
        bound = self.robustness.bound
        return column if norm <= bound else [w * bound / norm for w in column]


def check_mode(mode) -> str:
    """Return ``mode`` if it names a law, else raise UnknownModeError listing the choices."""
    if mode not in MODES:
        raise UnknownModeError(f"unknown control mode {mode!r}; choose one of {', '.join(MODES)}")
    return mode
