"""The paper's planar two-link arm (section 5): kinematics, joint-space and Cartesian dynamics.

Joint space, eq. (7):      D(q) q'' + C(q, q') q' + g(q) = tau - J^T F_ext
Cartesian space, eq. (8):  D_x x'' + C_x x' + g_x = J^-T tau - F_ext,
  with D_x = J^-T D J^-1,  C_x = J^-T (C - D J^-1 J') J^-1,  g_x = J^-T g.

The arm moves in the vertical plane with gravity along -y. Angles: q1 from the +x axis, q2 relative to link 1.

``TwoLinkArm`` is a robot model like the URDF one (``fc_impedance.core.robot.RobotModel``): the same
``control_terms``, ``state``, ``gravity_torque`` and ``tool_pose`` over arrays, the tool moving in the x-y plane of
``base_frame`` (z = 0, turned about z by q1 + q2), so that every law, estimator and loop takes either. It also has
``*_scalars`` methods over plain floats, the fast path its closed-form laws (``fc_impedance.core.laws``) run on: a
2×2 numpy array costs about 20× the float arithmetic it holds, which is most of a control period's budget in Python.
"""

import math
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import ConfigurationError, SingularConfigurationError
from fc_impedance.core.model import RobotState
from fc_impedance.core.validation import as_vector

#: Below this |det J| (m²) the Cartesian model is treated as singular (q2 within about 1e-6 rad of 0 or π for the
#: paper's links): the model refuses to divide by ~0; the laws damp near singularities (laws.SingularityDamping).
SINGULAR_DETERMINANT = 1e-6


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the two-link arm. Defaults are the paper's section 5 values (SI units)."""

    link_masses: tuple = (0.5, 0.5)
    link_lengths: tuple = (0.75, 0.75)
    com_distances: tuple = (0.375, 0.375)
    link_inertias: tuple = (0.0234, 0.0234)
    gravity: float = 9.81

    def __post_init__(self):
        for name in ('link_masses', 'link_lengths', 'com_distances', 'link_inertias'):
            values = getattr(self, name)
            try:
                vector = as_vector(values, 2, f'arm {name}')
            except ValueError as error:
                raise ConfigurationError(str(error)) from None
            if np.any(vector < 0.0) or (name != 'link_inertias' and np.any(vector <= 0.0)):
                raise ConfigurationError(f'arm {name} must be positive, got {list(values)}')
            object.__setattr__(self, name, tuple(float(v) for v in vector))
        if not math.isfinite(self.gravity) or self.gravity < 0.0:
            raise ConfigurationError(f'arm gravity must be a finite number >= 0, got {self.gravity!r}')
        object.__setattr__(self, 'gravity', float(self.gravity))


def _each(function, values: list) -> np.ndarray:
    """``function`` of every float in ``values``, as an array (math's functions, not numpy's)."""
    return np.fromiter(map(function, values), float, len(values))


class TwoLinkArm:
    """Model of the arm. Simulator and controller each hold their own instance; they may differ."""

    #: What the URDF of the paper's arm calls its frames (``urdf/two_link_arm.urdf``).
    base_frame = 'base_link'
    tool_frame = 'tool0'
    dof = 2
    #: No joint of the planar arm is held by the model (the URDF model's locked, uncommanded joints).
    locked_positions = {}

    def __init__(self, parameters: ArmParameters = ArmParameters(), joint_names=('joint1', 'joint2')):
        self.parameters = parameters
        joint_names = tuple(str(name) for name in joint_names)
        if len(joint_names) != 2 or len(set(joint_names)) != 2 or not all(joint_names):
            raise ConfigurationError(f'the two-link arm needs two distinct joint names, got {list(joint_names)}')
        self.joint_names = joint_names
        #: No limits of its own (the URDF model reads them from the URDF).
        self.effort_limits = np.full(2, math.inf)
        m1, m2 = parameters.link_masses
        l1, l2 = parameters.link_lengths
        lc1, lc2 = parameters.com_distances
        i1, i2 = parameters.link_inertias
        g = parameters.gravity
        self.l1, self.l2 = l1, l2
        # Constant groups of the paper's D, C and g (section 5), precomputed once.
        self._d11_const = m1 * lc1**2 + m2 * (l1**2 + lc2**2) + i1 + i2
        self._d11_cos = 2.0 * m2 * l1 * lc2
        self._d12_const = m2 * lc2**2 + i2
        self._coupling = m2 * l1 * lc2
        self._d22 = m2 * lc2**2 + i2
        self._g1 = (m1 * lc1 + m2 * l1) * g
        self._g2 = m2 * lc2 * g

    # ---- plain-float interface (hot path) ---------------------------------------------------------------------
    def dynamics_scalars(self, q1, q2, dq1, dq2):
        """Return (D11, D12, D22, (C q')_1, (C q')_2, g1, g2) as floats."""
        c2 = math.cos(q2)
        h = self._coupling * math.sin(q2)
        d11 = self._d11_const + self._d11_cos * c2
        d12 = self._d12_const + self._coupling * c2
        cdq1 = -h * dq2 * dq1 - h * (dq1 + dq2) * dq2
        cdq2 = h * dq1 * dq1
        c12 = math.cos(q1 + q2)
        g1 = self._g1 * math.cos(q1) + self._g2 * c12
        g2 = self._g2 * c12
        return d11, d12, self._d22, cdq1, cdq2, g1, g2

    def kinematics_scalars(self, q1, q2, dq1, dq2):
        """Return (x, y, J11, J12, J21, J22, (J' q')_x, (J' q')_y) as floats."""
        l1, l2 = self.l1, self.l2
        c1, s1 = math.cos(q1), math.sin(q1)
        c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
        j11 = -l1 * s1 - l2 * s12
        j12 = -l2 * s12
        j21 = l1 * c1 + l2 * c12
        j22 = l2 * c12
        w12 = dq1 + dq2
        jdq_x = -l1 * c1 * dq1 * dq1 - l2 * c12 * w12 * w12
        jdq_y = -l1 * s1 * dq1 * dq1 - l2 * s12 * w12 * w12
        return l1 * c1 + l2 * c12, l1 * s1 + l2 * s12, j11, j12, j21, j22, jdq_x, jdq_y

    def control_scalars(self, q1, q2, dq1, dq2):
        """``kinematics_scalars`` and ``dynamics_scalars`` in one pass (the same operations, so the same floats): the
        15 values the model-based laws read every step, with the trigonometry of both computed once."""
        l1, l2 = self.l1, self.l2
        c1, s1 = math.cos(q1), math.sin(q1)
        q12 = q1 + q2
        c12, s12 = math.cos(q12), math.sin(q12)
        c2 = math.cos(q2)
        h = self._coupling * math.sin(q2)
        w12 = dq1 + dq2
        g12 = self._g2 * c12
        return (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12,
                -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12,
                -l1 * c1 * dq1 * dq1 - l2 * c12 * w12 * w12, -l1 * s1 * dq1 * dq1 - l2 * s12 * w12 * w12,
                self._d11_const + self._d11_cos * c2, self._d12_const + self._coupling * c2, self._d22,
                -h * dq2 * dq1 - h * (dq1 + dq2) * dq2, h * dq1 * dq1,
                self._g1 * c1 + g12, g12)

    def tool_x_scalars(self, q1, q2, dq1, dq2):
        """(x, x') of the tool as floats, the same operations as ``kinematics_scalars``: what a wall x = const
        needs to know."""
        l1, l2 = self.l1, self.l2
        s12 = math.sin(q1 + q2)
        return l1 * math.cos(q1) + l2 * math.cos(q1 + q2), (-l1 * math.sin(q1) - l2 * s12) * dq1 + (-l2 * s12) * dq2

    def wall_acceleration_function(self, wall_x: float, stiffness: float, damping: float):
        """q'' = D^-1 (tau - C q' - g - J^T F) against the wall x = ``wall_x`` (F = [max(0, k d + c x'), 0] while the
        tool is in), as one function of floats ``accel(q1, q2, dq1, dq2, tau1, tau2) -> (q1'', q2'')``: the closed-form
        plant calls it 16 times a control period, so the trigonometry is shared and every constant is bound once."""
        l1, l2 = self.l1, self.l2
        d11_const, d11_cos, d12_const, d22 = self._d11_const, self._d11_cos, self._d12_const, self._d22
        coupling, g1_const, g2_const = self._coupling, self._g1, self._g2
        cos, sin = math.cos, math.sin

        def accel(q1, q2, dq1, dq2, tau1, tau2):
            c1, s1 = cos(q1), sin(q1)
            c12, s12 = cos(q1 + q2), sin(q1 + q2)
            c2 = c1 * c12 + s1 * s12  # cos(q12 - q1)
            s2 = c1 * s12 - s1 * c12
            h = coupling * s2
            g12 = g2_const * c12
            j11, j12 = -l1 * s1 - l2 * s12, -l2 * s12
            penetration = l1 * c1 + l2 * c12 - wall_x
            force = 0.0
            if penetration > 0.0:
                force = stiffness * penetration + damping * (j11 * dq1 + j12 * dq2)
                if not force > 0.0:
                    force = 0.0  # the wall pushes, never pulls
            r1 = tau1 - (-h * dq2 * dq1 - h * (dq1 + dq2) * dq2 + g1_const * c1 + g12) - j11 * force
            r2 = tau2 - (h * dq1 * dq1 + g12) - j12 * force
            d11, d12 = d11_const + d11_cos * c2, d12_const + coupling * c2
            det = d11 * d22 - d12 * d12
            return (d22 * r1 - d12 * r2) / det, (d11 * r2 - d12 * r1) / det
        return accel

    # ---- numpy interface ----------------------------------------------------------------------------------------
    def forward_kinematics(self, q) -> np.ndarray:
        """End-effector position [x, y] (m)."""
        q1, q2 = as_vector(q, 2, 'q')
        return np.array(self.kinematics_scalars(q1, q2, 0.0, 0.0)[:2])

    def jacobian(self, q) -> np.ndarray:
        """J(q) with x' = J q'."""
        q1, q2 = as_vector(q, 2, 'q')
        _, _, j11, j12, j21, j22, _, _ = self.kinematics_scalars(q1, q2, 0.0, 0.0)
        return np.array([[j11, j12], [j21, j22]])

    def jacobian_dot(self, q, dq) -> np.ndarray:
        """dJ/dt along the motion q'."""
        q1, q2 = as_vector(q, 2, 'q')
        dq1, dq2 = as_vector(dq, 2, 'dq')
        l1, l2 = self.l1, self.l2
        c1, s1 = math.cos(q1), math.sin(q1)
        c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
        w12 = dq1 + dq2
        return np.array([
            [-l1 * c1 * dq1 - l2 * c12 * w12, -l2 * c12 * w12],
            [-l1 * s1 * dq1 - l2 * s12 * w12, -l2 * s12 * w12],
        ])

    def end_effector_velocity(self, q, dq) -> np.ndarray:
        return self.jacobian(q) @ as_vector(dq, 2, 'dq')

    def mass_matrix(self, q) -> np.ndarray:
        """D(q), symmetric positive definite."""
        q1, q2 = as_vector(q, 2, 'q')
        d11, d12, d22, *_ = self.dynamics_scalars(q1, q2, 0.0, 0.0)
        return np.array([[d11, d12], [d12, d22]])

    def coriolis_matrix(self, q, dq) -> np.ndarray:
        """C(q, q') as printed in section 5 (the Christoffel form: D' - 2C is skew-symmetric)."""
        _, q2 = as_vector(q, 2, 'q')
        dq1, dq2 = as_vector(dq, 2, 'dq')
        h = self._coupling * math.sin(q2)
        return np.array([[-h * dq2, -h * (dq1 + dq2)], [h * dq1, 0.0]])

    def gravity_vector(self, q) -> np.ndarray:
        q1, q2 = as_vector(q, 2, 'q')
        return np.array(self.dynamics_scalars(q1, q2, 0.0, 0.0)[5:])

    def inverse_jacobian(self, q) -> np.ndarray:
        """J^-1, refusing configurations where |det J| < SINGULAR_DETERMINANT."""
        jac = self.jacobian(q)
        check_not_singular(float(np.linalg.det(jac)), q)
        return np.linalg.inv(jac)

    def cartesian_dynamics(self, q, dq):
        """(D_x, C_x, g_x) of eq. (8) at (q, q'), computed literally from their definitions."""
        jac_inv = self.inverse_jacobian(q)
        mass = self.mass_matrix(q)
        d_x = jac_inv.T @ mass @ jac_inv
        c_x = jac_inv.T @ (self.coriolis_matrix(q, dq) - mass @ jac_inv @ self.jacobian_dot(q, dq)) @ jac_inv
        g_x = jac_inv.T @ self.gravity_vector(q)
        return d_x, c_x, g_x

    def apparent_mass(self, q, direction=(1.0, 0.0)) -> float:
        """Mass (kg) a force along unit ``direction`` at the end effector meets: 1 / (n^T D_x^-1 n).

        D_x^-1 = J D^-1 J^T is defined even at a singularity, where the mass along the lost direction is infinite.
        """
        normal = as_vector(direction, 2, 'direction')
        normal = normal / np.linalg.norm(normal)
        jac = self.jacobian(q)
        mobility = float(normal @ jac @ np.linalg.solve(self.mass_matrix(q), jac.T @ normal))
        return 1.0 / mobility if mobility > 0.0 else math.inf

    def forward_dynamics(self, q, dq, tau, wrench=(0.0, 0.0)) -> np.ndarray:
        """q'' from eq. (7) for torque ``tau`` and the force ``wrench`` the arm exerts on the environment."""
        q_arr, dq_arr = as_vector(q, 2, 'q'), as_vector(dq, 2, 'dq')
        rhs = (as_vector(tau, 2, 'tau') - self.coriolis_matrix(q_arr, dq_arr) @ dq_arr
               - self.gravity_vector(q_arr) - self.jacobian(q_arr).T @ as_vector(wrench, 2, 'wrench'))
        return np.linalg.solve(self.mass_matrix(q_arr), rhs)

    def inverse_kinematics(self, position, elbow_up: bool = True) -> np.ndarray:
        """Joint angles that put the end effector at ``position`` (elbow sign chosen by ``elbow_up``)."""
        x, y = as_vector(position, 2, 'position')
        l1, l2 = self.l1, self.l2
        cos_q2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if abs(cos_q2) > 1.0:
            raise ConfigurationError(f'position {[x, y]} is outside the reachable annulus of the arm')
        q2 = math.acos(cos_q2) * (1.0 if elbow_up else -1.0)
        q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
        return np.array([q1, q2])


    # ---- the robot-model interface (as fc_impedance.core.robot.RobotModel) -------------------------------------
    def control_terms(self, q, dq):
        """(position (3), rotation (3×3), J (6 × 2), J' q' (6), D^-1, C q' + g) at (q, q'): what the task-space laws
        and the wrench estimator take from any model. The tool moves in the base frame's x-y plane."""
        q1, q2 = float(q[0]), float(q[1])
        dq1, dq2 = float(dq[0]), float(dq[1])
        x, y, j11, j12, j21, j22, jdq_x, jdq_y = self.kinematics_scalars(q1, q2, dq1, dq2)
        d11, d12, d22, cdq1, cdq2, g1, g2 = self.dynamics_scalars(q1, q2, dq1, dq2)
        det = d11 * d22 - d12 * d12
        mass_inverse = np.array([[d22 / det, -d12 / det], [-d12 / det, d11 / det]])
        return (np.array([x, y, 0.0]), _rotation_z(q1 + q2),
                np.array([[j11, j12], [j21, j22], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]),
                np.array([jdq_x, jdq_y, 0.0, 0.0, 0.0, 0.0]), mass_inverse, np.array([cdq1 + g1, cdq2 + g2]))

    def state(self, q, dq, dynamics: bool = True):
        """The tool frame's kinematics (and with ``dynamics`` D and C q' + g) as a RobotState."""
        q_arr, dq_arr = as_vector(q, 2, 'q'), as_vector(dq, 2, 'dq')
        position, rotation, jacobian, jdq, _, nonlinear = self.control_terms(q_arr, dq_arr)
        if not dynamics:
            return RobotState(position, rotation, jacobian, jdq)
        return RobotState(position, rotation, jacobian, jdq, self.mass_matrix(q_arr), nonlinear)

    def gravity_torque(self, q) -> np.ndarray:
        """g(q) (N m): the torque that holds the arm still against gravity."""
        return self.gravity_vector(q)

    def tool_pose(self, q):
        """(position (3), rotation) of the tool in the base frame."""
        q1, q2 = as_vector(q, 2, 'q')
        x, y = self.kinematics_scalars(q1, q2, 0.0, 0.0)[:2]
        return np.array([x, y, 0.0]), _rotation_z(q1 + q2)

    def tool_positions(self, q_rows) -> np.ndarray:
        """The tool origin (N × 3, base frame) at each row of joint positions (plain-float kinematics, the same
        numbers as in the loop): kinematics_scalars' x and y, the sines and cosines from ``math`` (numpy's may
        differ in the last bit), the sums and products by numpy (correctly rounded, the same bits as the floats')."""
        q = np.asarray(q_rows, dtype=float).reshape(-1, 2)
        q1, q12 = q[:, 0].tolist(), (q[:, 0] + q[:, 1]).tolist()
        out = np.zeros((len(q), 3))
        out[:, 0] = self.l1 * _each(math.cos, q1) + self.l2 * _each(math.cos, q12)
        out[:, 1] = self.l1 * _each(math.sin, q1) + self.l2 * _each(math.sin, q12)
        return out

    def contact_mass_bound(self, samples: int = 36) -> float:
        """Smallest apparent mass along x over the workspace (q2 away from the singularities): the controller knows
        neither the wall nor the reference, so its sampled-stability check assumes the stiffest contact it can meet.
        1 / (n^T J D^-1 J^T n) on a samples × samples grid, evaluated over arrays at once."""
        q1, q2 = np.meshgrid(np.linspace(-math.pi, math.pi, samples, endpoint=False),
                             np.linspace(0.05, math.pi - 0.05, samples), indexing='ij')
        s1, s12, c2 = np.sin(q1), np.sin(q1 + q2), np.cos(q2)
        jx1, jx2 = -self.l1 * s1 - self.l2 * s12, -self.l2 * s12   # first row of J
        d11, d12, d22 = self._d11_const + self._d11_cos * c2, self._d12_const + self._coupling * c2, self._d22
        det = d11 * d22 - d12 * d12
        mobility = (d22 * jx1 * jx1 - 2.0 * d12 * jx1 * jx2 + d11 * jx2 * jx2) / det  # n^T J D^-1 J^T n
        return float(1.0 / mobility.max())


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def check_not_singular(det_jacobian: float, q) -> None:
    """Raise SingularConfigurationError when the Jacobian determinant is too small to invert safely."""
    if not abs(det_jacobian) >= SINGULAR_DETERMINANT:  # also catches NaN
        raise SingularConfigurationError(
            f'Jacobian is singular at q = {np.asarray(q, dtype=float).tolist()} (det J = {det_jacobian:.3g}); '
            'the Cartesian model needs the elbow away from q2 = 0 or pi')
