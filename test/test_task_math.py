"""The 6-D task as mathematics, checked without the code under test's own kinematics.

The tool's velocity and acceleration come from finite differences of its poses alone (forward kinematics, the
rotation's logarithm by scipy), the inverse task-space inertia J D^-1 J^T from the articulated-body algorithm's
response to unit wrenches (no mass matrix, no Cholesky factor), the orientation error from scipy's rotation vector.
Against these: every row of J and of J' q' (both RobotModel paths), the rate of log(R R_d^T) against the angular
velocity, and the closed loops the model-based laws promise (eq. 13 and eq. 9) with a null-space posture torque.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.robot import RobotModel, read_description
from fc_impedance.core.task_laws import PostureImpedance, TaskForceCancelLaw, TaskHoganLaw
from fc_impedance.core.task_space import PoseSample, TaskSpace

PANDA = 'package://example-robot-data/robots/panda_description/urdf/panda.urdf'
PANDA_JOINTS = [f'panda_joint{i}' for i in range(1, 8)]
PANDA_Q0 = np.array([0.0, -0.1872, 0.0, -2.0933, 0.0, 1.9061, 0.7854])
#: Step in t of the pose differences. Richardson's extrapolation over h and 2h leaves O(h^4): measured below 1e-9
#: (m/s, m/s^2, rad/s, rad/s^2) on the Panda at unit joint speeds; the tolerances below are 100 times that.
STEP = 2e-3
TOLERANCE = 1e-7


@pytest.fixture(scope='module')
def panda():
    text, _ = read_description('', PANDA)
    return RobotModel(text, PANDA_JOINTS, 'panda_link0', 'panda_hand_tcp')


@pytest.fixture(scope='module')
def paper_arm():
    text, _ = read_description('', 'urdf/two_link_arm.urdf')
    return RobotModel(text, ['joint1', 'joint2'], 'base_link', 'tool0')


def rotation_log(rotation) -> np.ndarray:
    """The rotation vector of a rotation matrix (scipy's, not Pinocchio's log3)."""
    return Rotation.from_matrix(rotation).as_rotvec()


def motion_from_poses(robot, path, step=STEP):
    """(velocity, acceleration), 6 rows each, at t = 0 of the tool frame moving along q = path(t), from its poses.

    Linear rows: the origin's p' and p'' (the classical acceleration). Angular rows: with φ(t) = log(R(t) R(0)^T),
    φ = ω t + ω' t^2 / 2 + O(t^3) for any smooth R(t) with R' = [ω] R (expand both sides to second order), so the
    central differences of φ give ω and ω' as those of p give p' and p''. Base-frame axes throughout."""
    position0, rotation0 = robot.tool_pose(path(0.0))
    estimates = []
    for h in (step, 2.0 * step):
        (p_plus, r_plus), (p_minus, r_minus) = robot.tool_pose(path(h)), robot.tool_pose(path(-h))
        phi_plus, phi_minus = rotation_log(r_plus @ rotation0.T), rotation_log(r_minus @ rotation0.T)
        estimates.append((np.r_[p_plus - p_minus, phi_plus - phi_minus] / (2.0 * h),
                          np.r_[p_plus - 2.0 * position0 + p_minus, phi_plus + phi_minus] / (h * h)))
    (velocity_h, acceleration_h), (velocity_2h, acceleration_2h) = estimates
    return (4.0 * velocity_h - velocity_2h) / 3.0, (4.0 * acceleration_h - acceleration_2h) / 3.0


def jacobian_from_poses(robot, q) -> np.ndarray:
    """6 × n: column i is the tool's velocity for q' = e_i."""
    return np.column_stack([motion_from_poses(robot, lambda t, unit=unit: q + t * unit)[0]
                            for unit in np.eye(len(q))])


def inverse_task_inertia_from_aba(robot, q, jacobian) -> np.ndarray:
    """J D^-1 J^T without D: the task acceleration at rest (gravity balanced) for each unit wrench, by ABA."""
    rest = np.zeros_like(q)
    gravity = robot.gravity_torque(q)
    return np.column_stack([jacobian @ robot.forward_dynamics(q, rest, gravity + jacobian.T @ unit)
                            for unit in np.eye(len(jacobian))])


def left_jacobian_inverse(e) -> np.ndarray:
    """J_l^-1(e): d/dt log(exp([e])) = J_l^-1(e) ω when exp([e])' = [ω] exp([e]) (Barfoot, State Estimation for
    Robotics, eq. 7.77b): (θ/2) cot(θ/2) I + (1 - (θ/2) cot(θ/2)) a a^T - (θ/2) [a], e = θ a."""
    theta = float(np.linalg.norm(e))
    if theta < 1e-12:
        return np.eye(3)
    axis = e / theta
    half_cot = 0.5 * theta / np.tan(0.5 * theta)
    skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return half_cot * np.eye(3) + (1.0 - half_cot) * np.outer(axis, axis) - 0.5 * theta * skew


def rate_error_bound(theta: float) -> float:
    """max over ω of |d/dt log(R R_d^T) - ω| / |ω| = ||J_l^-1(e) - I||_2 for |e| = θ: on the plane normal to e the
    two terms -[e]/2 and c [e]^2 (c = (1 - (θ/2) cot(θ/2)) / θ^2) are orthogonal, so sqrt((θ/2)^2 + (c θ^2)^2)."""
    c_theta_squared = 1.0 - 0.5 * theta / np.tan(0.5 * theta)
    return float(np.hypot(0.5 * theta, c_theta_squared))


def _states(count, seed, scale=0.3):
    rng = np.random.default_rng(seed)
    return [(PANDA_Q0 + rng.normal(scale=scale, size=7), rng.normal(size=7)) for _ in range(count)]


# ---- J and J' q', every row, both RobotModel paths ---------------------------------------------------------------

def test_every_row_of_the_jacobian_is_the_tool_velocity_from_poses(panda, paper_arm):
    """Rows 0-2: the origin's velocity; rows 3-5: the angular velocity, from log(R(q + h e_i) R(q)^T) / h."""
    for robot, states in ((panda, _states(6, 1)), (paper_arm, [(np.array([0.4, 1.2]), np.array([0.7, -1.1])),
                                                                (np.array([-1.0, 2.1]), np.array([2.0, 0.3]))])):
        for q, dq in states:
            numeric = jacobian_from_poses(robot, q)
            np.testing.assert_allclose(robot.state(q, dq).jacobian, numeric, rtol=0, atol=TOLERANCE)
            np.testing.assert_allclose(robot.state(q, dq, dynamics=False).jacobian, numeric, rtol=0, atol=TOLERANCE)
            np.testing.assert_allclose(robot.control_terms(q, dq)[2], numeric, rtol=0, atol=TOLERANCE)
            assert np.abs(numeric[3:]).max() > 0.5  # the angular rows are not trivially zero


def test_jacobian_dot_velocity_is_the_classical_acceleration_from_poses(panda, paper_arm):
    """J' q' is what the laws subtract from the commanded task acceleration: x'' - J q'' at q'' = 0. For the
    position rows that is the classical acceleration p'' of the tool origin (the second difference of p along
    q + t q'), not the spatial one, whose linear part is p'' - ω × p'; for the angular rows ω'. Checked for all six
    rows of both RobotModel paths, also against the difference of J(q) q' along the motion."""
    discriminating = 0.0
    for robot, states in ((panda, _states(8, 2)), (paper_arm, [(np.array([0.4, 1.2]), np.array([0.7, -1.1]))])):
        for q, dq in states:
            velocity, acceleration = motion_from_poses(robot, lambda t, q=q, dq=dq: q + t * dq)
            along = (robot.state(q + STEP * dq, dq).jacobian - robot.state(q - STEP * dq, dq).jacobian) @ dq \
                / (2.0 * STEP)
            for value in (robot.state(q, dq).jacobian_dot_velocity,
                          robot.state(q, dq, dynamics=False).jacobian_dot_velocity, robot.control_terms(q, dq)[3]):
                np.testing.assert_allclose(value, acceleration, rtol=0, atol=TOLERANCE)
                np.testing.assert_allclose(value, along, rtol=0, atol=1e-4)  # O(h^2) without extrapolation
            assert np.abs(acceleration[3:]).max() > 0.1 or robot is paper_arm
            discriminating = max(discriminating, float(np.abs(np.cross(velocity[3:], velocity[:3])).max()))
    # The spatial acceleration's linear part differs by ω × p', far above the tolerance: the test tells them apart.
    assert discriminating > 1e4 * TOLERANCE


# ---- the orientation error's rate ---------------------------------------------------------------------------------

@pytest.mark.parametrize('degrees', [0.01, 1.0, 10.0, 60.0, 150.0])
def test_the_rate_of_log_r_rd_is_the_angular_velocity_to_first_order(panda, degrees):
    """e = log(R R_d^T) with R_d fixed: e' = J_l^-1(e) ω exactly, so e' = ω + O(|e| |ω|): the laws' error rate ω
    (task velocity J q' with ω_d = 0) is e' to within ||J_l^-1(e) - I|| = |e|/2 (1 + O(|e|^2)) relative."""
    theta = np.radians(degrees)
    rng = np.random.default_rng(int(degrees * 100))
    worst = 0.0
    for q, dq in _states(4, int(degrees * 10)):
        axis = rng.normal(size=3)
        error0 = theta * axis / np.linalg.norm(axis)
        rotation = panda.tool_pose(q)[1]
        desired = Rotation.from_rotvec(-error0).as_matrix() @ rotation  # R R_d^T = exp([e0])
        error = lambda t, q=q, dq=dq, desired=desired: rotation_log(panda.tool_pose(q + t * dq)[1] @ desired.T)  # noqa: E731
        np.testing.assert_allclose(error(0.0), error0, atol=1e-12)
        rate = (8.0 * (error(STEP) - error(-STEP)) - (error(2 * STEP) - error(-2 * STEP))) / (12.0 * STEP)
        omega = motion_from_poses(panda, lambda t, q=q, dq=dq: q + t * dq)[0][3:]
        np.testing.assert_allclose(rate, left_jacobian_inverse(error0) @ omega, rtol=0, atol=TOLERANCE)
        deviation = np.linalg.norm(rate - omega) / np.linalg.norm(omega)
        assert deviation <= rate_error_bound(theta) * (1.0 + 1e-6) + 1e-7
        worst = max(worst, deviation)
    bound = rate_error_bound(theta)
    assert bound == pytest.approx(np.linalg.norm(left_jacobian_inverse(error0) - np.eye(3), 2), rel=1e-9)
    assert bound == pytest.approx(theta / 2.0, rel=theta ** 2 / 40.0 + 1e-9)
    print(f'|e| = {degrees:g} deg: |e\' - ω| / |ω| at most {bound:.3%} (largest seen {worst:.3%})')


@pytest.mark.parametrize('degrees', [10.0, 90.0, 170.0])
def test_the_orientation_stiffness_is_the_gradient_of_its_potential_at_any_angle(panda, degrees):
    """d/dt |e|^2 / 2 = e · ω exactly (J_l^-T(e) e = e): with an isotropic K the torque -K e and the damping on ω
    keep V = ω^T M ω / 2 + K |e|^2 / 2 a Lyapunov function at any |e| < π, not only where e' ≈ ω."""
    theta = np.radians(degrees)
    for q, dq in _states(3, int(degrees)):
        rotation = panda.tool_pose(q)[1]
        desired = Rotation.from_rotvec(-theta * np.array([0.6, -0.0, 0.8])).as_matrix() @ rotation
        potential = lambda t, q=q, dq=dq, desired=desired: 0.5 * float(np.sum(  # noqa: E731
            rotation_log(panda.tool_pose(q + t * dq)[1] @ desired.T) ** 2))
        rate = (8.0 * (potential(STEP) - potential(-STEP)) - (potential(2 * STEP) - potential(-2 * STEP))) \
            / (12.0 * STEP)
        omega = motion_from_poses(panda, lambda t, q=q, dq=dq: q + t * dq)[0][3:]
        assert rate == pytest.approx(float(theta * np.array([0.6, 0.0, 0.8]) @ omega), abs=TOLERANCE)


# ---- the closed loops the laws promise ----------------------------------------------------------------------------

@pytest.mark.parametrize('task_name', ['position', 'pose'])
def test_closed_loops_are_the_target_impedance_measured_from_the_motion(panda, task_name):
    """The commanded torque through the plant's forward dynamics (ABA, with the wrench on the environment), and the
    tool's acceleration read from the poses of the resulting motion: force-cancel gives x'' = a - Λ^-1 F (eq. 13),
    Hogan x'' = a - M^-1 F (eq. 9), with a = x_d'' - M^-1 (B e' + K e), e' = [p' - p_d'; ω], Λ^-1 from ABA, and a
    null-space posture torque that must not reach the task. Nothing here is read from RobotModel.state."""
    task = TaskSpace(task_name)
    size = task.dimension
    impedance = TargetImpedance(np.linspace(0.5, 1.0, size), np.linspace(40.0, 70.0, size),
                                np.linspace(600.0, 900.0, size))
    rng = np.random.default_rng(5)
    position_d, rotation_d = panda.tool_pose(PANDA_Q0)
    rotation_d = Rotation.from_rotvec([0.05, -0.1, 0.08]).as_matrix() @ rotation_d
    reference = PoseSample(position_d + 0.01, np.array([0.05, 0.0, -0.02]), np.array([0.1, 0.2, 0.0]), rotation_d)
    acceleration_d = np.r_[reference.acceleration, np.zeros(3)][:size]
    for q, dq in _states(3, 17, scale=0.2):
        dq = 0.5 * dq
        # A moment acts outside a position task's coordinates: that task gets a pure force.
        wrench = np.r_[rng.normal(scale=20.0, size=3), rng.normal(scale=1.0, size=3) if size == 6 else np.zeros(3)]
        jacobian = jacobian_from_poses(panda, q)
        rows = jacobian[task.rows]
        velocity = motion_from_poses(panda, lambda t, q=q, dq=dq: q + t * dq)[0]
        position, rotation = panda.tool_pose(q)
        error = np.r_[position - reference.position, rotation_log(rotation @ reference.rotation.T)][:size]
        rate = (velocity - np.r_[reference.velocity, np.zeros(3)])[:size]
        target = acceleration_d - impedance.inertia_inv @ (impedance.damping @ rate + impedance.stiffness @ error)
        mobility = inverse_task_inertia_from_aba(panda, q, rows)
        force = wrench[task.rows]
        for law_class, expected in ((TaskForceCancelLaw, target - mobility @ force),
                                    (TaskHoganLaw, target - impedance.inertia_inv @ force)):
            law = law_class(panda, task, impedance, posture=PostureImpedance(25.0, 3.0, tuple(PANDA_Q0 + 0.3)))
            torque = law.torque(0.0, q, dq, reference, wrench)
            qdd = panda.forward_dynamics(q, dq, torque - jacobian.T @ wrench)
            # The path's higher derivatives grow with |q''| (hundreds of rad/s^2 here): a shorter step keeps the
            # extrapolated difference at its O(h^4) error.
            step = STEP / np.sqrt(1.0 + np.abs(qdd).max())
            acceleration = motion_from_poses(panda, lambda t, q=q, dq=dq, qdd=qdd: q + t * dq + 0.5 * t * t * qdd,
                                             step)[1]
            np.testing.assert_allclose(acceleration[task.rows], expected, rtol=0, atol=1e-6,
                                       err_msg=f'{law.mode}, task {task_name}')
