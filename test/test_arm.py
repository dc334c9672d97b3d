"""The two-link arm of section 5: kinematics, joint-space model (eq. 7) and Cartesian model (eq. 8)."""

import math

import numpy as np
import pytest

from fc_impedance.core.arm import ArmParameters, TwoLinkArm
from fc_impedance.core.errors import (
    ConfigurationError,
    NonFiniteError,
    ShapeError,
    SingularConfigurationError,
)

PAPER_Q0 = (0.0022, 1.5019)


#: A second arm whose links differ, so that a swapped m1/m2, l1/l2, lc1/lc2 or I1/I2 cannot hide behind the paper's
#: equal links.
UNEQUAL = ArmParameters(link_masses=(0.7, 0.4), link_lengths=(0.8, 0.6), com_distances=(0.35, 0.25),
                        link_inertias=(0.03, 0.015), gravity=9.81)


@pytest.fixture(scope='module', params=['paper', 'unequal'])
def arm(request):
    return TwoLinkArm() if request.param == 'paper' else TwoLinkArm(UNEQUAL)


@pytest.fixture(scope='module')
def paper_arm():
    return TwoLinkArm()


def random_states(seed, count=20):
    """(q, q') pairs away from the singularities: q2 in [0.3, 2.8]."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 2.8)])
        dq = rng.uniform(-3.0, 3.0, 2)
        yield q, dq


def central_difference(function, q, direction, step=1e-6):
    direction = np.asarray(direction, dtype=float)
    return (function(q + step * direction) - function(q - step * direction)) / (2.0 * step)


# ---- joint-space model -----------------------------------------------------------------------------------------

def test_mass_matrix_symmetric_positive_definite_over_grid(arm):
    smallest = math.inf
    for q1 in np.linspace(-math.pi, math.pi, 13):
        for q2 in np.linspace(-math.pi, math.pi, 25):  # includes the singular q2 = 0, ±pi: D stays SPD there
            mass = arm.mass_matrix([q1, q2])
            np.testing.assert_array_equal(mass, mass.T)
            smallest = min(smallest, np.linalg.eigvalsh(mass).min())
    assert smallest > 1e-3


def test_mass_matrix_matches_kinetic_energy_of_the_links(arm):
    """D from the links' centre-of-mass velocities and rotations (an independent derivation of section 5's D)."""
    (m1, m2), (l1, _), (lc1, lc2), (i1, i2) = (arm.parameters.link_masses, arm.parameters.link_lengths,
                                               arm.parameters.com_distances, arm.parameters.link_inertias)
    for q, _ in random_states(1):
        q1, q2 = q
        s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
        jc1 = np.array([[-lc1 * s1, 0.0], [lc1 * c1, 0.0]])
        jc2 = np.array([[-l1 * s1 - lc2 * s12, -lc2 * s12], [l1 * c1 + lc2 * c12, lc2 * c12]])
        expected = (m1 * jc1.T @ jc1 + m2 * jc2.T @ jc2 + i1 * np.array([[1.0, 0.0], [0.0, 0.0]])
                    + i2 * np.ones((2, 2)))
        np.testing.assert_allclose(arm.mass_matrix(q), expected, rtol=1e-12, atol=1e-14)


def test_gravity_is_gradient_of_potential_energy(arm):
    (m1, m2), (l1, _), (lc1, lc2) = (arm.parameters.link_masses, arm.parameters.link_lengths,
                                     arm.parameters.com_distances)
    g = arm.parameters.gravity

    def potential(q):
        return g * (m1 * lc1 * math.sin(q[0]) + m2 * (l1 * math.sin(q[0]) + lc2 * math.sin(q[0] + q[1])))

    for q, _ in random_states(2):
        gradient = [central_difference(potential, q, e) for e in np.eye(2)]
        np.testing.assert_allclose(arm.gravity_vector(q), gradient, rtol=1e-7, atol=1e-8)


def test_mass_matrix_derivative_minus_two_coriolis_is_skew_symmetric(arm):
    for q, dq in random_states(3):
        d_dot = central_difference(arm.mass_matrix, q, dq)
        n = d_dot - 2.0 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(n, -n.T, atol=1e-7)
        # not trivially zero: N = h (2 q1' + q2') [[0, 1], [-1, 0]] with h = m2 l1 lc2 sin q2
        h = arm.parameters.link_masses[1] * arm.l1 * arm.parameters.com_distances[1] * math.sin(q[1])
        np.testing.assert_allclose(n[0, 1], h * (2.0 * dq[0] + dq[1]), rtol=1e-6, atol=1e-8)


def test_coriolis_matrix_is_the_christoffel_form(arm):
    """C_kj = sum_i c_ijk q'_i with c_ijk = (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) / 2."""
    for q, dq in random_states(4):
        partial = [central_difference(arm.mass_matrix, q, e) for e in np.eye(2)]  # partial[i] = dD/dq_i
        expected = np.zeros((2, 2))
        for k in range(2):
            for j in range(2):
                expected[k, j] = sum(0.5 * (partial[i][k, j] + partial[j][k, i] - partial[k][i, j]) * dq[i]
                                     for i in range(2))
        np.testing.assert_allclose(arm.coriolis_matrix(q, dq), expected, atol=1e-7)


def test_dynamics_scalars_agree_with_numpy_interface(arm):
    for q, dq in random_states(5):
        d11, d12, d22, cdq1, cdq2, g1, g2 = arm.dynamics_scalars(*q, *dq)
        np.testing.assert_allclose([[d11, d12], [d12, d22]], arm.mass_matrix(q), rtol=1e-14)
        np.testing.assert_allclose([cdq1, cdq2], arm.coriolis_matrix(q, dq) @ dq, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose([g1, g2], arm.gravity_vector(q), rtol=1e-14)


@pytest.mark.parametrize('damping', [0.0, 300.0])
def test_the_plants_acceleration_against_the_wall_is_eq_7_with_the_walls_force(arm, damping):
    """The closed-form plant's fused acceleration: D^-1 (tau - C q' - g - J^T F) of the numpy interface, with the
    wall's force (the wall at x = 0.6, inside the reach of the random states, so some are in contact)."""
    from fc_sim.core.contact import Wall
    wall = Wall(0.6, 5.0e4, damping)
    accel = arm.wall_acceleration_function(wall.position_x, wall.stiffness, wall.damping)
    rng = np.random.default_rng(4)
    touched = 0
    for q, dq in random_states(7, count=60):
        tau = rng.uniform(-20.0, 20.0, 2)
        x = arm.forward_kinematics(q)
        force = wall.force_scalars(x[0], (arm.jacobian(q) @ dq)[0])
        touched += force > 0.0
        np.testing.assert_allclose(accel(*q, *dq, *tau), arm.forward_dynamics(q, dq, tau, [force, 0.0]),
                                   rtol=1e-9, atol=1e-9)
    assert touched >= 3


# ---- kinematics ------------------------------------------------------------------------------------------------

def test_jacobian_matches_finite_differences_of_forward_kinematics(arm):
    for q, _ in random_states(6):
        numeric = np.column_stack([central_difference(arm.forward_kinematics, q, e) for e in np.eye(2)])
        np.testing.assert_allclose(arm.jacobian(q), numeric, atol=1e-8)


def test_jacobian_dot_matches_finite_differences_along_motion(arm):
    for q, dq in random_states(7):
        numeric = central_difference(arm.jacobian, q, dq)
        np.testing.assert_allclose(arm.jacobian_dot(q, dq), numeric, atol=1e-7)


def test_kinematics_scalars_jdot_qdot_term(arm):
    for q, dq in random_states(8):
        x, y, j11, j12, j21, j22, jdq_x, jdq_y = arm.kinematics_scalars(*q, *dq)
        np.testing.assert_allclose([jdq_x, jdq_y], arm.jacobian_dot(q, dq) @ dq, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose([x, y], arm.forward_kinematics(q), rtol=1e-15)
        np.testing.assert_allclose([[j11, j12], [j21, j22]], arm.jacobian(q), rtol=1e-15)
        np.testing.assert_allclose(arm.end_effector_velocity(q, dq), arm.jacobian(q) @ dq, rtol=1e-15)


def test_the_tools_x_and_its_rate_are_the_kinematics_bit_for_bit(arm):
    """tool_x_scalars (the wall's reading, every step) repeats kinematics_scalars' operations: the same floats, so
    the contact force does not depend on which of the two computed it."""
    for q, dq in random_states(9, count=200):
        x, _, j11, j12, *_ = arm.kinematics_scalars(*q, *dq)
        assert arm.tool_x_scalars(*q, *dq) == (x, j11 * dq[0] + j12 * dq[1])


def test_the_control_terms_are_the_kinematics_and_dynamics_bit_for_bit(arm):
    """control_scalars (the model-based laws' one call a step) repeats the operations of kinematics_scalars and
    dynamics_scalars: the same floats, so the laws' torques do not depend on which of them computed it."""
    for q, dq in random_states(11, count=200):
        assert arm.control_scalars(*q, *dq) == arm.kinematics_scalars(*q, *dq) + arm.dynamics_scalars(*q, *dq)


def test_the_tool_positions_of_a_run_are_the_kinematics_bit_for_bit(arm):
    """tool_positions (the x column of every run and bag, all rows at once) gives kinematics_scalars' x and y to the
    bit, also for angles far outside one turn, and z = 0."""
    rng = np.random.default_rng(13)
    rows = np.vstack([rng.uniform(-50.0, 50.0, (500, 2)), [[0.0, 0.0], [-0.0, math.pi], [1e-300, -1e-300]]])
    expected = np.array([arm.kinematics_scalars(q1, q2, 0.0, 0.0)[:2] + (0.0,) for q1, q2 in rows.tolist()])
    assert np.array_equal(arm.tool_positions(rows), expected)
    assert arm.tool_positions(np.empty((0, 2))).shape == (0, 3)


def test_initial_configuration_is_the_papers_start_point(paper_arm):
    np.testing.assert_allclose(paper_arm.forward_kinematics(PAPER_Q0), [0.80, 0.75], atol=1e-3)


@pytest.mark.parametrize('elbow_up', [True, False])
def test_inverse_kinematics_round_trip(arm, elbow_up):
    for q, _ in random_states(9):
        q = q if elbow_up else np.array([q[0], -q[1]])
        solved = arm.inverse_kinematics(arm.forward_kinematics(q), elbow_up=elbow_up)
        wrapped = np.array([math.remainder(solved[0] - q[0], 2.0 * math.pi), solved[1] - q[1]])
        np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
        np.testing.assert_allclose(arm.forward_kinematics(solved), arm.forward_kinematics(q), atol=1e-12)


def test_inverse_kinematics_refuses_unreachable_point(arm):
    outside = 1.01 * (arm.l1 + arm.l2)
    with pytest.raises(ConfigurationError, match='reachable'):
        arm.inverse_kinematics([outside, 0.0])
    if arm.l1 != arm.l2:  # the hole of the annulus, radius |l1 - l2|
        with pytest.raises(ConfigurationError, match='reachable'):
            arm.inverse_kinematics([0.5 * abs(arm.l1 - arm.l2), 0.0])


# ---- Cartesian model (eq. 8) -----------------------------------------------------------------------------------

def test_cartesian_dynamics_definitions(arm):
    for q, dq in random_states(10):
        d_x, c_x, g_x = arm.cartesian_dynamics(q, dq)
        jac_inv = np.linalg.inv(arm.jacobian(q))
        np.testing.assert_allclose(d_x, jac_inv.T @ arm.mass_matrix(q) @ jac_inv, rtol=1e-12)
        np.testing.assert_allclose(d_x, d_x.T, rtol=1e-12, atol=1e-14)
        assert np.linalg.eigvalsh(d_x).min() > 0.0
        np.testing.assert_allclose(arm.jacobian(q).T @ g_x, arm.gravity_vector(q), rtol=1e-10, atol=1e-12)


def test_cartesian_model_equals_joint_space_model(arm):
    """Eq. (8) with x'' = J q'' + J' q' and q'' from eq. (7): D_x x'' + C_x x' + g_x = J^-T tau - F."""
    rng = np.random.default_rng(11)
    for q, dq in random_states(11):
        tau = rng.uniform(-20.0, 20.0, 2)
        force = rng.uniform(-100.0, 100.0, 2)
        qdd = arm.forward_dynamics(q, dq, tau, force)
        jac = arm.jacobian(q)
        x_dot = jac @ dq
        x_ddot = jac @ qdd + arm.jacobian_dot(q, dq) @ dq
        d_x, c_x, g_x = arm.cartesian_dynamics(q, dq)
        lhs = d_x @ x_ddot + c_x @ x_dot + g_x
        rhs = np.linalg.solve(jac.T, tau) - force
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9 * np.abs(rhs).max())


def test_forward_dynamics_solves_joint_space_model(arm):
    rng = np.random.default_rng(12)
    for q, dq in random_states(12):
        tau, force = rng.uniform(-20.0, 20.0, 2), rng.uniform(-100.0, 100.0, 2)
        qdd = arm.forward_dynamics(q, dq, tau, force)
        residual = (arm.mass_matrix(q) @ qdd + arm.coriolis_matrix(q, dq) @ dq + arm.gravity_vector(q)
                    - tau + arm.jacobian(q).T @ force)
        np.testing.assert_allclose(residual, 0.0, atol=1e-10)


def test_apparent_mass_is_inverse_of_cartesian_mobility(arm):
    rng = np.random.default_rng(13)
    for q, dq in random_states(13):
        d_x, _, _ = arm.cartesian_dynamics(q, dq)
        mobility = np.linalg.inv(d_x)
        np.testing.assert_allclose(arm.apparent_mass(q), 1.0 / mobility[0, 0], rtol=1e-10)
        np.testing.assert_allclose(arm.apparent_mass(q, (0.0, 1.0)), 1.0 / mobility[1, 1], rtol=1e-10)
        direction = rng.normal(size=2)
        unit = direction / np.linalg.norm(direction)
        np.testing.assert_allclose(arm.apparent_mass(q, 3.0 * direction), 1.0 / (unit @ mobility @ unit),
                                   rtol=1e-10)


def test_apparent_mass_at_the_wall_is_plausible(paper_arm):
    """Between the link masses' scale and the total mass: 0.168 kg at (0.95, 1.0) with the paper's arm."""
    mass = paper_arm.apparent_mass(paper_arm.inverse_kinematics([0.95, 1.0]))
    assert 0.1 < mass < 1.0


# ---- errors ----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('q2', [0.0, math.pi, -math.pi])
def test_singular_jacobian_raises_naming_q(arm, q2):
    q = [0.4, q2]
    for call in (lambda: arm.inverse_jacobian(q), lambda: arm.cartesian_dynamics(q, [0.1, 0.2])):
        with pytest.raises(SingularConfigurationError, match=r'q = \[0\.4, ') as info:
            call()
        assert isinstance(info.value, ValueError)
        assert 'singular' in str(info.value)


def test_near_singular_but_invertible_is_accepted(arm):
    d_x, _, _ = arm.cartesian_dynamics([0.4, 1e-3], [0.0, 0.0])
    assert np.all(np.isfinite(d_x))


@pytest.mark.parametrize('bad', [[0.1], [0.1, 0.2, 0.3], [[0.1, 0.2]], 0.5])
def test_wrong_shape_raises_shape_error(arm, bad):
    for call in (arm.forward_kinematics, arm.jacobian, arm.mass_matrix, arm.gravity_vector):
        with pytest.raises(ShapeError, match='shape'):
            call(bad)
    with pytest.raises(ShapeError, match='dq'):
        arm.jacobian_dot([0.1, 1.0], bad)
    with pytest.raises(ShapeError, match='tau'):
        arm.forward_dynamics([0.1, 1.0], [0.0, 0.0], bad)


@pytest.mark.parametrize('bad', [[math.nan, 1.0], [0.1, math.inf]])
def test_non_finite_raises_non_finite_error(arm, bad):
    for call in (arm.forward_kinematics, arm.jacobian, arm.mass_matrix):
        with pytest.raises(NonFiniteError, match='finite'):
            call(bad)
    with pytest.raises(NonFiniteError, match='wrench'):
        arm.forward_dynamics([0.1, 1.0], [0.0, 0.0], [0.0, 0.0], bad)


@pytest.mark.parametrize('field, value', [
    ('link_masses', (-0.5, 0.5)),
    ('link_masses', (0.0, 0.5)),
    ('link_lengths', (0.75, -0.75)),
    ('com_distances', (0.375, math.nan)),
    ('link_inertias', (-0.01, 0.0234)),
    ('link_masses', (0.5, 0.5, 0.5)),
    ('gravity', -9.81),
    ('gravity', math.nan),
])
def test_bad_arm_parameters_raise_configuration_error(field, value):
    with pytest.raises(ConfigurationError, match=field.split('_')[0]):
        ArmParameters(**{field: value})


def test_zero_link_inertia_is_allowed():
    arm = TwoLinkArm(ArmParameters(link_inertias=(0.0, 0.0)))
    assert np.linalg.eigvalsh(arm.mass_matrix([0.1, 1.0])).min() > 0.0
