"""The paper's three laws for any serial arm, in any task space, over arrays (docs/task_space.md derives them).

With J the task rows of the tool Jacobian (k × n), D the mass matrix, n_e = C q' + g the nonlinear effects and
Λ = (J D^-1 J^T)^-1 the task-space inertia (operational-space form; for a square J it is the paper's D_x), the
target acceleration a = x_d'' - M^-1 (B e' + K e) and a posture torque tau_0 = -K_n (q - q_n) - B_n q':

- force-cancel (eq. 12):  tau = J^T Λ (a - J' q') + n_e + N^T tau_0,   N^T = I - J^T Λ J D^-1
- Hogan (eq. 10):         tau = (force-cancel) + J^T (I - Λ M^-1) F
- adaptive (eq. 14):      tau = J^T [ĥ + M x_d'' - B e' - K e] + N_k^T tau_0,   ĥ = Ŵ^T z(t), update law (19)

N^T is the dynamically consistent null-space projector (it leaves the task acceleration alone: J D^-1 N^T = 0). The
adaptive law has no model, so its posture torque goes through the kinematic projector N_k^T = I - J^T (J J^T)^-1 J;
what that leaks into the task is part of the h(t) the law learns. For n = k (the paper's arm in ``planar_xy``) both
projectors vanish and the laws are the paper's exactly: test/test_robot.py checks them against the closed-form
2-link laws of fc_impedance.core.laws.

Closed loops: Hogan  M e'' + B e' + K e = -F  (eq. 9); force-cancel  M e'' + B e' + K e = -M Λ^-1 F  (eq. 13).

For the pose task Λ^-1 couples translation and rotation, so under eq. (13) a pure force at the tool also turns it
(the Panda: 10° at 36 N). ``coupling='decoupled'`` sends the feedback through the block-diagonal Λ_bd (each block
of Λ^-1 inverted alone): tau = J^T [Λ (x_d'' - J' q') - Λ_bd M^-1 (B e' + K e)] + n_e + N^T tau_0, closed loop
Λ e'' + Λ_bd M^-1 (B e' + K e) = -F. At rest K e = -M Λ_bd^-1 F: no rotation from a pure force, the translation's
statics those of eq. (13); the price is coupled free-space error modes (docs/task_space.md derives both).

Near a singularity (manipulability w = sqrt(det J J^T) below the threshold) Λ is replaced by the damped
(J D^-1 J^T + λ² I)^-1 with Nakamura's variable λ (as the 2-link law's damped inverse), so the torque stays finite.
"""

import math
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.adaptation import ContactGate, GateSettings
from fc_impedance.core.errors import ConfigurationError, ShapeError, SingularConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import AdaptiveRobustness, FourierBasis, SingularityDamping, check_feedforward
from fc_impedance.core.robot import RobotModel
from fc_impedance.core.scipy_linalg import lapack, solve_continuous_lyapunov
from fc_impedance.core.task_space import COUPLINGS, PoseSample, TaskSpace, block_diagonal_inertia_times
from fc_impedance.core.validation import as_matrix, positive_float


@dataclass(frozen=True)
class PostureImpedance:
    """Null-space stiffness (N m/rad) and damping (N m s/rad) towards ``posture`` (rad; None: the first q seen).

    Only acts when the arm has more joints than task coordinates, and only in the null space of the task."""

    stiffness: float = 10.0
    damping: float = 2.0
    posture: tuple | None = None

    def __post_init__(self):
        for name in ('stiffness', 'damping'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0.0:
                raise ConfigurationError(f'null-space {name} must be a finite number >= 0, got {value!r}')


class TaskSpaceLaw:
    """Common part: the model, the task, the target impedance, the posture and the singularity policy."""

    mode = ''
    needs_wrench = False
    uses_dynamics = True

    def __init__(self, robot: RobotModel, task: TaskSpace, impedance: TargetImpedance,
                 singularity: SingularityDamping | None = SingularityDamping(),
                 posture: PostureImpedance = PostureImpedance()):
        if impedance.dimension != task.dimension:
            raise ConfigurationError(f'the target impedance has {impedance.dimension} coordinates but task '
                                     f'{task.name!r} has {task.dimension}: give M, B and K {task.dimension} values')
        if task.dimension > robot.dof:
            raise ConfigurationError(f'task {task.name!r} has {task.dimension} coordinates but the arm commands '
                                     f'only {robot.dof} joints ({", ".join(robot.joint_names)})')
        self.robot, self.task = robot, task
        self.singularity = singularity
        self.posture = posture
        self.redundant = robot.dof > task.dimension
        self._posture_q = None if posture.posture is None else self._posture_vector(posture.posture)
        self.near_singularity = False
        self._all_rows = task.dimension == 6
        self._identity = np.eye(task.dimension)
        self.set_impedance(impedance)
        if self.redundant and self._posture_q is not None:
            self.require_regular(self._posture_q, 'the null-space posture (nullspace.posture)')

    def require_regular(self, q, what: str) -> None:
        """Refuse a configuration ``what`` (the configured posture, a scenario's start) at which the task-space
        inertia Λ = (J D^-1 J^T)^-1 does not exist or the arm is near a singularity (manipulability sqrt(det J J^T)
        below the singularity threshold, where the laws would run on the damped inverse from the first step):
        SingularConfigurationError with the numbers. At run time the damped inverse handles singularities."""
        q = self._posture_vector(q)
        state = self.robot.state(q, np.zeros_like(q))
        jacobian = state.jacobian[self.task.rows]
        factor, info = lapack.dpotrf(jacobian @ jacobian.T)
        manipulability = math.prod(factor.diagonal().tolist()) if info == 0 else 0.0
        _, inertia_info = lapack.dpotrf(jacobian @ np.linalg.solve(state.mass_matrix, jacobian.T))
        threshold = (self.singularity or SingularityDamping()).threshold
        if inertia_info == 0 and manipulability >= threshold:
            return
        kind = 'singular' if inertia_info != 0 or manipulability == 0.0 else 'near-singular'
        raise SingularConfigurationError(
            f'task {self.task.name!r} is {kind} at {what}, q = {np.round(q, 4).tolist()}: manipulability '
            f'sqrt(det J J^T) = {manipulability:.3g}, below singularity.threshold {threshold:g}'
            + ('; the task-space inertia (J D^-1 J^T)^-1 does not exist there' if inertia_info != 0 else '')
            + ': choose a configuration away from it')

    def _posture_vector(self, values):
        array = np.asarray(values, dtype=float)
        if array.shape != (self.robot.dof,) or not np.all(np.isfinite(array)):
            raise ConfigurationError(f'the null-space posture needs {self.robot.dof} finite values, got '
                                     f'{array.tolist()}')
        return array

    def set_impedance(self, impedance: TargetImpedance) -> None:
        if impedance.dimension != self.task.dimension:
            raise ConfigurationError(f'the target impedance needs {self.task.dimension} coordinates for task '
                                     f'{self.task.name!r}, got {impedance.dimension}')
        self.impedance = impedance
        self._inertia_inv = impedance.inertia_inv
        self._inertia_inv_damping = impedance.inertia_inv_damping
        self._inertia_inv_stiffness = impedance.inertia_inv_stiffness

    def reset(self) -> None:
        """A new episode: the posture is taken again from the next state (when not configured)."""
        if self.posture.posture is None:
            self._posture_q = None

    def _posture_torque(self, q, dq):
        if not self.redundant:
            return None
        if self._posture_q is None:
            self._posture_q = np.array(q, dtype=float)
        return -self.posture.stiffness * (q - self._posture_q) - self.posture.damping * dq

    def _damping(self, jacobian):
        """(λ², Cholesky factor of J J^T) at this Jacobian: λ² = 0 away from singularities (strict policy raises).

        LAPACK is called directly: numpy.linalg's per-call overhead (about 20 µs a solve here) would be most of the
        control period's budget for a 7-joint arm."""
        policy = self.singularity
        factor, info = lapack.dpotrf(jacobian @ jacobian.T)
        manipulability = math.prod(factor.diagonal().tolist()) if info == 0 else 0.0  # sqrt(det J J^T)
        threshold = SingularityDamping.threshold if policy is None else policy.threshold
        if manipulability >= threshold:
            self.near_singularity = False
            return 0.0, factor
        if policy is None:
            raise SingularConfigurationError(f'the task Jacobian is singular (manipulability {manipulability:.3g})')
        self.near_singularity = True
        ratio = manipulability / policy.threshold
        return policy.max_damping * policy.max_damping * (1.0 - ratio * ratio), (factor if info == 0 else None)

    def torque(self, t: float, q, dq, reference: PoseSample, wrench=None) -> np.ndarray:
        """Joint torques (N m, ``robot.joint_names`` order) at time t. ``wrench``: the force (and torque) the arm
        exerts on the environment at the tool origin, base frame, [Fx, Fy, Fz(, Tx, Ty, Tz)]; Hogan needs it."""
        raise NotImplementedError

    def torque_values(self, t: float, q, dq, reference: PoseSample, wrench=None) -> np.ndarray:
        """The controller's per-step call: ``torque`` (an array, which the effort limiter reads as it is)."""
        return self.torque(t, q, dq, reference, wrench)

    def advance(self, dt: float) -> None:
        """Integrate the law's own state over dt (no-op for stateless laws)."""

    def _task_wrench(self, wrench):
        if wrench is None:
            if self.needs_wrench:
                raise ShapeError(f'the {self.mode} law needs the measured contact wrench; got None')
            return None
        array = np.asarray(wrench, dtype=float)
        if array.shape == (3,):
            array = np.concatenate([array, np.zeros(3)])
        if array.shape != (6,):
            raise ShapeError(f'the wrench must be [Fx, Fy, Fz] or [Fx, Fy, Fz, Tx, Ty, Tz], got shape {array.shape}')
        return self.task.wrench_rows(array)


class TaskForceCancelLaw(TaskSpaceLaw):
    """Eq. (12) in task space: the model (D, C q' + g, J, J' q'), no force; ``coupling`` 'decoupled' (pose task
    only) sends the feedback through the block-diagonal Λ (module docstring)."""

    mode = 'force_cancel'

    def __init__(self, robot: RobotModel, task: TaskSpace, impedance: TargetImpedance,
                 singularity: SingularityDamping | None = SingularityDamping(),
                 posture: PostureImpedance = PostureImpedance(), coupling: str = 'full'):
        if coupling not in COUPLINGS:
            raise ConfigurationError(f"force_cancel.coupling must be one of {', '.join(COUPLINGS)}, got {coupling!r}")
        if coupling == 'decoupled' and not task.has_orientation:
            raise ConfigurationError(f'force_cancel.coupling decoupled separates the translation and rotation rows '
                                     f'of the task-space inertia; task {task.name!r} has no rotation rows: use task '
                                     'pose, or coupling full')
        self.coupling = coupling
        self._decoupled = coupling == 'decoupled'
        super().__init__(robot, task, impedance, singularity, posture)

    def _model_terms(self, q, dq, reference):
        """(τ of eq. 12, J, Cholesky factor of Λ^-1) at one sample."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        if q.shape != (self.robot.dof,) or dq.shape != (self.robot.dof,):
            raise ShapeError(f'q and dq need {self.robot.dof} values each, got shapes {q.shape} and {dq.shape}')
        position, rotation, jacobian, jdq, mass_inverse, nonlinear = self.robot.control_terms(q, dq)
        if not self._all_rows:
            rows = self.task.rows
            jacobian, jdq = jacobian[rows], jdq[rows]
        error, error_rate, acceleration_desired = self.task.targets(position, rotation, jacobian @ dq, reference)
        if self._decoupled:  # the feedback goes through Λ_bd below, the feed-forward through Λ
            feedback = -(self._inertia_inv_damping @ error_rate + self._inertia_inv_stiffness @ error)
            task_force = acceleration_desired - jdq
        else:
            task_force = acceleration_desired - self._inertia_inv_damping @ error_rate \
                - self._inertia_inv_stiffness @ error - jdq
        mobility_factor = mass_inverse @ jacobian.T           # D^-1 J^T (n × k)
        inverse_inertia = jacobian @ mobility_factor           # Λ^-1 = J D^-1 J^T
        damping, _ = self._damping(jacobian)
        if damping:
            inverse_inertia = inverse_inertia + damping * self._identity
        inertia_factor, info = lapack.dpotrf(inverse_inertia)
        if info != 0:
            raise SingularConfigurationError(f'the task-space inertia is singular at q = {q.tolist()}')
        posture = self._posture_torque(q, dq)
        if posture is not None:
            task_force -= mobility_factor.T @ posture           # J D^-1 tau_0 (projected out)
            nonlinear += posture
        force = lapack.dpotrs(inertia_factor, task_force)[0]
        if self._decoupled:
            force += block_diagonal_inertia_times(inverse_inertia, feedback)
        torque = jacobian.T @ force
        torque += nonlinear
        return torque, jacobian, inertia_factor

    def torque(self, t, q, dq, reference, wrench=None):
        self._task_wrench(wrench)
        return self._model_terms(q, dq, reference)[0]


class TaskHoganLaw(TaskForceCancelLaw):
    """Eq. (10) in task space: adds J^T (I - Λ M^-1) F, so it needs the measured wrench (always with the full Λ:
    its closed loop, eq. 9, does not couple the rows)."""

    mode = 'hogan'
    needs_wrench = True

    def __init__(self, robot: RobotModel, task: TaskSpace, impedance: TargetImpedance,
                 singularity: SingularityDamping | None = SingularityDamping(),
                 posture: PostureImpedance = PostureImpedance()):
        super().__init__(robot, task, impedance, singularity, posture)

    def torque(self, t, q, dq, reference, wrench=None):
        force = self._task_wrench(wrench)
        torque, jacobian, inertia_factor = self._model_terms(q, dq, reference)
        return torque + jacobian.T @ (force - lapack.dpotrs(inertia_factor, self._inertia_inv @ force)[0])


class TaskAdaptiveLaw(TaskSpaceLaw):
    """Eq. (14) with update law (19) in task space: kinematics only (x, J), h(t) ≈ Ŵ^T z(t), Ŵ is β × k.

    Γ = gamma I, P solves A_e^T P + P A_e = -Q for the k-axis error x_e = [e; e'] (2k × 2k Q); the update is
    Ŵ' = -Γ^-1 z x_e^T P B_e, integrated with forward Euler over each control period (as the 2-link law).
    ``gate`` freezes the update in contact (fc_impedance.core.adaptation); ``feedforward`` 'gravity' adds the URDF's
    g(q), so that ĥ learns only what the URDF does not know (and the gate sees contact, not gravity)."""

    mode = 'adaptive'
    uses_dynamics = False

    def __init__(self, robot, task, impedance, basis: FourierBasis, gamma: float, lyapunov_q, initial_weights,
                 robustness: AdaptiveRobustness = AdaptiveRobustness(),
                 singularity: SingularityDamping | None = SingularityDamping(),
                 posture: PostureImpedance = PostureImpedance(), gate: GateSettings = GateSettings(),
                 feedforward: str = 'none'):
        self.basis = basis
        self.robustness = robustness
        self.gate = None if gate.is_paper_law else ContactGate(gate)
        self.feedforward = check_feedforward(feedforward)
        self.gamma = positive_float(gamma, 'adaptive gamma')
        size = 2 * task.dimension
        q_matrix = as_matrix(lyapunov_q, size, size, 'adaptive Q')
        if not np.allclose(q_matrix, q_matrix.T) or np.linalg.eigvalsh(q_matrix).min() <= 0.0:
            raise ConfigurationError(f'adaptive Q must be symmetric positive definite, got {q_matrix.tolist()}')
        self.lyapunov_q = q_matrix
        self.initial_weights = as_matrix(initial_weights, basis.terms, task.dimension, 'adaptive initial weights')
        super().__init__(robot, task, impedance, singularity, posture)
        self.reset()

    def set_impedance(self, impedance):
        super().set_impedance(impedance)
        size = impedance.dimension
        self.lyapunov_p = solve_continuous_lyapunov(impedance.error_dynamics_matrix().T, -self.lyapunov_q)
        input_matrix = np.vstack([np.zeros((size, size)), impedance.inertia_inv])
        self._pb = self.lyapunov_p @ input_matrix  # 2k × k: x_e^T P B_e

    def set_gamma(self, gamma: float) -> None:
        self.gamma = positive_float(gamma, 'adaptive gamma')

    def reset(self) -> None:
        """Back to the initial weights (and a new posture, when not configured)."""
        super().reset()
        self._weights = self.initial_weights.copy()
        self._pending = None
        if self.gate is not None:
            self.gate.reset()

    @property
    def weights(self) -> np.ndarray:
        """Ŵ (β × k), a copy."""
        return self._weights.copy()

    @property
    def weight_columns(self):
        """One list of floats per task axis (the 2-link law's ``weight_columns`` for k axes), a copy."""
        return tuple(self._weights.T.tolist())

    @property
    def weight_record(self) -> bytes:
        """Ŵ's columns, one task axis after the other, as packed doubles (the 2-link law's ``weight_record``)."""
        return self._weights.T.tobytes()

    def estimate(self, t: float) -> np.ndarray:
        return self._weights.T @ self.basis.evaluate(t)

    def torque(self, t, q, dq, reference, wrench=None):
        self._task_wrench(wrench)
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        state = self.robot.state(q, dq, dynamics=False)
        jacobian = state.jacobian[self.task.rows]
        error, error_rate, acceleration_desired = self.task.targets(state.position, state.rotation, jacobian @ dq,
                                                                     reference)
        impedance = self.impedance
        z = self.basis.evaluate(t)
        force = self._weights.T @ z + impedance.inertia @ acceleration_desired - impedance.damping @ error_rate \
            - impedance.stiffness @ error
        torque = jacobian.T @ force
        posture = self._posture_torque(q, dq)
        if posture is not None:
            damping, factor = self._damping(jacobian)
            if damping or factor is None:  # (J J^T + λ² I)^-1 near a singularity
                factor, _ = lapack.dpotrf(jacobian @ jacobian.T + damping * np.eye(len(jacobian)))
            torque += posture - jacobian.T @ lapack.dpotrs(factor, jacobian @ posture)[0]
        if self.feedforward == 'gravity':
            torque += self.robot.gravity_torque(q)
        gradient = np.concatenate([error, error_rate]) @ self._pb
        if self.gate is None:
            self._pending = (z, gradient)
        else:  # |K e + B e'| over the translation rows: the impedance force of the error, about the contact force
            linear = min(3, self.task.dimension)
            force = impedance.stiffness[:linear] @ error + impedance.damping[:linear] @ error_rate
            self._pending = (z, gradient, float(t), math.sqrt(float(force @ force)))
        return torque

    def advance(self, dt: float) -> None:
        if self._pending is None:
            return
        if self.gate is not None and not self._gate_allows(dt):
            self._pending = None
            return
        z, gradient = self._pending[:2]
        step = np.outer(z, -dt * gradient / self.gamma)
        kind = self.robustness.kind
        if kind == 'sigma':
            keep = 1.0 - dt * np.array([self._leakage(column) for column in self._weights.T])
            self._weights = self._weights * keep + step
        else:
            self._weights = self._weights + step
            if kind == 'projection':
                norms = np.linalg.norm(self._weights, axis=0)
                scale = np.where(norms > self.robustness.bound, self.robustness.bound / np.maximum(norms, 1e-300),
                                 1.0)
                self._weights = self._weights * scale
        self._pending = None

    def _gate_allows(self, dt: float) -> bool:
        """Run the contact gate for the pending sample: roll back on entering contact, leak while adapting."""
        t, impedance_force = self._pending[2:]
        adapt, restored = self.gate.decide(t, impedance_force, self._weights.copy)
        if restored is not None:
            self._weights = restored.copy()
        keep = self.gate.keep_factor(dt)
        if adapt and keep != 1.0:
            self._weights = keep * self._weights + (1.0 - keep) * self.initial_weights
        return adapt

    def _leakage(self, column) -> float:
        bound, norm = self.robustness.bound, float(np.linalg.norm(column))
        if norm <= bound:
            return 0.0
        return self.robustness.sigma * min(norm / bound - 1.0, 1.0)
