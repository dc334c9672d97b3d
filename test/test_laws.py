"""The control laws against the paper's literal eqs. (10), (12), (14), (19) and their closed loops (9), (13), (15)."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from fc_impedance.core.arm import ArmParameters, TwoLinkArm
from fc_impedance.core.errors import (
    ConfigurationError,
    FcImpedanceError,
    ShapeError,
    SingularConfigurationError,
    UnknownModeError,
)
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import MODES, AdaptiveLaw, ForceCancelLaw, FourierBasis, HoganLaw, check_mode
from fc_impedance.core.parameters import PAPER_LYAPUNOV_Q
from fc_impedance.core.reference import ReferenceSample
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'

#: A full (non-diagonal) SPD impedance whose M^-1 B and M^-1 K are not symmetric: catches index mix-ups that the
#: paper's diagonal impedance would hide.
COUPLED = TargetImpedance([[0.2, 0.05], [0.05, 0.15]], [100.0, 60.0], [[3000.0, 400.0], [400.0, 1500.0]])
IMPEDANCES = {'paper': TargetImpedance.paper(), 'coupled': COUPLED}


@pytest.fixture(scope='module')
def arm():
    return TwoLinkArm()


@pytest.fixture(params=sorted(IMPEDANCES))
def impedance(request):
    return IMPEDANCES[request.param]


def test_coupled_impedance_really_couples():
    for product in (COUPLED.inertia_inv_damping, COUPLED.inertia_inv_stiffness):
        assert abs(product[0, 1] - product[1, 0]) > 10.0


def random_samples(arm, seed, count=15):
    """(t, q, q', reference, F): states away from singularities, references a few cm off, forces up to 200 N."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 2.8)])
        dq = rng.uniform(-2.0, 2.0, 2)
        reference = ReferenceSample(arm.forward_kinematics(q) + rng.normal(0.0, 0.05, 2), rng.uniform(-0.5, 0.5, 2),
                                    rng.uniform(-2.0, 2.0, 2))
        force = rng.uniform(-200.0, 200.0, 2)
        yield rng.uniform(0.0, 10.0), q, dq, reference, force


def literal_torque(arm, impedance, q, dq, reference, force=None):
    """Eq. (10) term by term (eq. 12 when ``force`` is None), built from TwoLinkArm.cartesian_dynamics."""
    jac = arm.jacobian(q)
    d_x, c_x, g_x = arm.cartesian_dynamics(q, dq)
    m_inv = np.linalg.inv(impedance.inertia)
    b, k = impedance.damping, impedance.stiffness
    x, x_dot = arm.forward_kinematics(q), jac @ dq
    x_d, xd_dot, xd_ddot = reference.position, reference.velocity, reference.acceleration
    tau = (jac.T @ d_x @ xd_ddot + jac.T @ d_x @ m_inv @ b @ xd_dot + jac.T @ d_x @ m_inv @ k @ x_d
           + jac.T @ (c_x - d_x @ m_inv @ b) @ x_dot + jac.T @ g_x - jac.T @ d_x @ m_inv @ k @ x)
    if force is not None:
        tau = tau + jac.T @ (np.eye(2) - d_x @ m_inv) @ force
    return tau


def closed_loop(arm, q, dq, tau, force):
    """Cartesian acceleration of the continuous plant (eq. 7) under torque tau and wall force F."""
    qdd = arm.forward_dynamics(q, dq, tau, force)
    return arm.jacobian(q) @ qdd + arm.jacobian_dot(q, dq) @ dq


def impedance_residual(impedance, arm, q, dq, x_ddot, reference):
    e = arm.forward_kinematics(q) - reference.position
    e_dot = arm.jacobian(q) @ dq - reference.velocity
    return (impedance.inertia @ (x_ddot - reference.acceleration) + impedance.damping @ e_dot
            + impedance.stiffness @ e)


# ---- (a) computed-torque form == literal eqs. (10) and (12) ----------------------------------------------------

def test_hogan_equals_literal_eq_10(arm, impedance):
    law = HoganLaw(arm, impedance)
    for t, q, dq, reference, force in random_samples(arm, 1):
        expected = literal_torque(arm, impedance, q, dq, reference, force)
        np.testing.assert_allclose(law.torque(t, q, dq, reference, force), expected, rtol=1e-9,
                                   atol=1e-9 * np.abs(expected).max())


def test_force_cancel_equals_literal_eq_12(arm, impedance):
    law = ForceCancelLaw(arm, impedance)
    for t, q, dq, reference, force in random_samples(arm, 2):
        expected = literal_torque(arm, impedance, q, dq, reference)
        atol = 1e-9 * np.abs(expected).max()
        np.testing.assert_allclose(law.torque(t, q, dq, reference), expected, rtol=1e-9, atol=atol)
        # the sensorless law ignores a wrench even when one is given
        np.testing.assert_allclose(law.torque(t, q, dq, reference, force), expected, rtol=1e-9, atol=atol)


def test_hogan_force_term_is_not_zero(arm):
    """Guards the tests above: with a force, Hogan and force-cancel differ by J^T (I - D_x M^-1) F."""
    impedance = TargetImpedance.paper()
    hogan, cancel = HoganLaw(arm, impedance), ForceCancelLaw(arm, impedance)
    for t, q, dq, reference, force in random_samples(arm, 3, count=5):
        d_x, _, _ = arm.cartesian_dynamics(q, dq)
        expected = arm.jacobian(q).T @ (np.eye(2) - d_x @ np.linalg.inv(impedance.inertia)) @ force
        difference = hogan.torque(t, q, dq, reference, force) - cancel.torque(t, q, dq, reference)
        np.testing.assert_allclose(difference, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
        assert np.abs(difference).max() > 1.0


# ---- (b) closed loop on the continuous plant == target impedance -----------------------------------------------

def test_hogan_closed_loop_is_eq_9(arm, impedance):
    """M (x'' - x_d'') + B e' + K e = -F."""
    law = HoganLaw(arm, impedance)
    for t, q, dq, reference, force in random_samples(arm, 4):
        x_ddot = closed_loop(arm, q, dq, law.torque(t, q, dq, reference, force), force)
        np.testing.assert_allclose(impedance_residual(impedance, arm, q, dq, x_ddot, reference), -force,
                                   rtol=1e-7, atol=1e-7)


def test_force_cancel_closed_loop_is_eq_13(arm, impedance):
    """M (x'' - x_d'') + B e' + K e = -M D_x^-1 F."""
    law = ForceCancelLaw(arm, impedance)
    for t, q, dq, reference, force in random_samples(arm, 5):
        x_ddot = closed_loop(arm, q, dq, law.torque(t, q, dq, reference), force)
        d_x, _, _ = arm.cartesian_dynamics(q, dq)
        expected = -impedance.inertia @ np.linalg.solve(d_x, force)
        np.testing.assert_allclose(impedance_residual(impedance, arm, q, dq, x_ddot, reference), expected,
                                   rtol=1e-7, atol=1e-7)
        assert np.abs(expected + force).max() > 1.0  # eq. (13) really differs from eq. (9) here


# ---- (c) free space -------------------------------------------------------------------------------------------

def test_hogan_and_force_cancel_identical_in_free_space(arm, impedance):
    hogan, cancel = HoganLaw(arm, impedance), ForceCancelLaw(arm, impedance)
    for t, q, dq, reference, _ in random_samples(arm, 6):
        np.testing.assert_allclose(hogan.torque(t, q, dq, reference, [0.0, 0.0]), cancel.torque(t, q, dq, reference),
                                   rtol=1e-12, atol=1e-12)


def test_strict_laws_refuse_singular_configuration(arm):
    reference = ReferenceSample(np.array([1.5, 0.0]), np.zeros(2), np.zeros(2))
    for law in (HoganLaw(arm, TargetImpedance.paper(), singularity=None),
                ForceCancelLaw(arm, TargetImpedance.paper(), singularity=None)):
        with pytest.raises(SingularConfigurationError, match='q = '):
            law.torque(0.0, [0.0, 0.0], [0.0, 0.0], reference, [0.0, 0.0])


@pytest.mark.parametrize('q2', [0.0, 1e-9, -1e-4, math.pi])
def test_damped_laws_stay_finite_and_flag_the_singularity(arm, q2):
    reference = ReferenceSample(np.array([1.4, 0.1]), np.array([0.1, 0.0]), np.zeros(2))
    for law in (HoganLaw(arm, TargetImpedance.paper()), ForceCancelLaw(arm, TargetImpedance.paper())):
        torque = law.torque(0.0, [0.1, q2], [0.2, -0.1], reference, [30.0, 0.0])
        assert np.all(np.isfinite(torque)) and law.near_singularity


def test_damping_is_continuous_at_the_threshold_and_off_away_from_it(arm):
    """Just outside the threshold the law is exact; just inside, lambda -> 0 so the torque barely moves."""
    reference = ReferenceSample(np.array([1.0, 0.5]), np.zeros(2), np.zeros(2))
    policy_threshold = ForceCancelLaw(arm, TargetImpedance.paper()).singularity.threshold
    q2_edge = math.asin(policy_threshold / (0.75 * 0.75))
    damped, strict = ForceCancelLaw(arm, TargetImpedance.paper()), ForceCancelLaw(arm, TargetImpedance.paper(), None)
    outside = damped.torque(0.0, [0.3, q2_edge * 1.001], [0.0, 0.0], reference)
    assert not damped.near_singularity
    np.testing.assert_allclose(outside, strict.torque(0.0, [0.3, q2_edge * 1.001], [0.0, 0.0], reference))
    inside = damped.torque(0.0, [0.3, q2_edge * 0.999], [0.0, 0.0], reference)
    assert damped.near_singularity
    np.testing.assert_allclose(inside, outside, rtol=0.05)


def test_hogan_without_wrench_raises(arm):
    law = HoganLaw(arm, TargetImpedance.paper())
    reference = ReferenceSample(np.array([0.8, 0.8]), np.zeros(2), np.zeros(2))
    with pytest.raises(ShapeError, match='wrench'):
        law.torque(0.0, [0.0022, 1.5019], [0.0, 0.0], reference)


def test_set_impedance_takes_effect(arm):
    law = ForceCancelLaw(arm, TargetImpedance.paper())
    law.set_impedance(COUPLED)
    for t, q, dq, reference, _ in random_samples(arm, 7, count=3):
        expected = literal_torque(arm, COUPLED, q, dq, reference)
        np.testing.assert_allclose(law.torque(t, q, dq, reference), expected, rtol=1e-9,
                                   atol=1e-9 * np.abs(expected).max())


# ---- modes -----------------------------------------------------------------------------------------------------

def test_check_mode():
    for mode in MODES:
        assert check_mode(mode) == mode
    with pytest.raises(UnknownModeError) as info:
        check_mode('bogus')
    message = str(info.value)
    assert 'bogus' in message
    for mode in ('hogan', 'force_cancel', 'adaptive'):
        assert mode in message
    assert isinstance(info.value, ConfigurationError)


# ---- (d) adaptive law ------------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def paper_adaptive():
    return load_scenario(CONFIG / 'case2_adaptive.yaml').law()


def make_adaptive(arm, impedance, seed=0, gamma=0.1):
    rng = np.random.default_rng(seed)
    weights = rng.normal(0.0, 20.0, (21, 2))
    return AdaptiveLaw(arm, impedance, FourierBasis(21, 10.0, 0.1), gamma, np.reshape(PAPER_LYAPUNOV_Q, (4, 4)),
                       weights)


def error_state(arm, q, dq, reference):
    return np.concatenate([arm.forward_kinematics(q) - reference.position,
                           arm.jacobian(q) @ dq - reference.velocity])


def input_matrix(impedance):
    return np.vstack([np.zeros((2, 2)), np.linalg.inv(impedance.inertia)])


def test_paper_adaptive_initial_estimate(paper_adaptive):
    assert isinstance(paper_adaptive, AdaptiveLaw)
    np.testing.assert_allclose(paper_adaptive.estimate(0.0), [-3.0, 5.0], rtol=1e-12)
    weights = paper_adaptive.weights
    assert weights.shape == (21, 2)
    np.testing.assert_array_equal(weights[0], [-30.0, 50.0])
    np.testing.assert_array_equal(weights[1:], 0.0)
    assert paper_adaptive.gamma == 0.1


def test_adaptive_torque_is_eq_14(arm, impedance):
    """tau = J^T [ĥ + M x_d'' - B e' - K e], ĥ = Ŵ^T z(t)."""
    law = make_adaptive(arm, impedance, seed=1)
    for t, q, dq, reference, force in random_samples(arm, 8):
        h_hat = law.weights.T @ law.basis.evaluate(t)
        np.testing.assert_allclose(law.estimate(t), h_hat, rtol=1e-12, atol=1e-12)
        e = arm.forward_kinematics(q) - reference.position
        e_dot = arm.jacobian(q) @ dq - reference.velocity
        expected = arm.jacobian(q).T @ (h_hat + impedance.inertia @ reference.acceleration
                                        - impedance.damping @ e_dot - impedance.stiffness @ e)
        atol = 1e-10 * np.abs(expected).max()
        np.testing.assert_allclose(law.torque(t, q, dq, reference), expected, rtol=1e-10, atol=atol)
        # force-sensorless: a measured wrench changes nothing
        np.testing.assert_allclose(law.torque(t, q, dq, reference, force), expected, rtol=1e-10, atol=atol)


def test_adaptive_law_uses_no_dynamic_model(impedance):
    """Only kinematics: arms with different masses (same links) give the same torque."""
    light = TwoLinkArm()
    heavy = TwoLinkArm(ArmParameters(link_masses=(5.0, 3.0), link_inertias=(1.0, 0.5), gravity=1.0))
    law_light, law_heavy = make_adaptive(light, impedance, seed=2), make_adaptive(heavy, impedance, seed=2)
    for t, q, dq, reference, _ in random_samples(light, 9, count=5):
        np.testing.assert_array_equal(law_light.torque(t, q, dq, reference), law_heavy.torque(t, q, dq, reference))


def test_lyapunov_matrix(paper_adaptive, impedance):
    q_matrix = np.reshape(PAPER_LYAPUNOV_Q, (4, 4))
    law = make_adaptive(TwoLinkArm(), impedance)
    for candidate in (law, paper_adaptive):
        a_e = candidate.impedance.error_dynamics_matrix()
        p = candidate.lyapunov_p
        np.testing.assert_allclose(a_e.T @ p + p @ a_e, -q_matrix, rtol=1e-9, atol=1e-9 * np.abs(q_matrix).max())
        np.testing.assert_allclose(p, p.T, rtol=1e-10, atol=1e-12 * np.abs(p).max())
        assert np.linalg.eigvalsh(p).min() > 0.0
        np.testing.assert_allclose(p, solve_continuous_lyapunov(a_e.T, -q_matrix), rtol=1e-10)


def test_error_dynamics_matrix_is_papers_a_e(impedance):
    m_inv = np.linalg.inv(impedance.inertia)
    expected = np.block([[np.zeros((2, 2)), np.eye(2)],
                         [-m_inv @ impedance.stiffness, -m_inv @ impedance.damping]])
    np.testing.assert_allclose(impedance.error_dynamics_matrix(), expected, rtol=1e-14)


def test_one_advance_is_one_euler_step_of_eq_19(arm, impedance):
    """Ŵ(t + dt) - Ŵ(t) = -dt / gamma z x_e^T P B_e."""
    dt, gamma = 1e-3, 0.37
    law = make_adaptive(arm, impedance, seed=3, gamma=gamma)
    a_e = impedance.error_dynamics_matrix()
    p = solve_continuous_lyapunov(a_e.T, -np.reshape(PAPER_LYAPUNOV_Q, (4, 4)))
    for t, q, dq, reference, _ in random_samples(arm, 10, count=5):
        before = law.weights
        law.torque(t, q, dq, reference)
        law.advance(dt)
        z = law.basis.evaluate(t)
        expected = -dt / gamma * np.outer(z, error_state(arm, q, dq, reference) @ p @ input_matrix(impedance))
        np.testing.assert_allclose(law.weights - before, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
        assert np.abs(expected).max() > 1e-6
        # a second advance without a new sample must not integrate the same sample again
        after = law.weights
        law.advance(dt)
        np.testing.assert_array_equal(law.weights, after)


def test_reset_restores_initial_weights(arm):
    law = make_adaptive(arm, TargetImpedance.paper(), seed=4)
    initial = law.weights
    for t, q, dq, reference, _ in random_samples(arm, 11, count=3):
        law.torque(t, q, dq, reference)
        law.advance(1e-3)
    assert np.abs(law.weights - initial).max() > 0.0
    law.reset()
    np.testing.assert_array_equal(law.weights, initial)


def test_adaptive_closed_loop_is_eq_15(arm, impedance):
    """M (x'' - x_d'') + B e' + K e = (ĥ - h) - M D_x^-1 F with h of section 4 and the plant's x''."""
    law = make_adaptive(arm, impedance, seed=5)
    m = impedance.inertia
    for t, q, dq, reference, force in random_samples(arm, 12):
        x_ddot = closed_loop(arm, q, dq, law.torque(t, q, dq, reference), force)
        d_x, c_x, g_x = arm.cartesian_dynamics(q, dq)
        x_dot = arm.jacobian(q) @ dq
        m_dx_inv_f = m @ np.linalg.solve(d_x, force)
        h = d_x @ x_ddot + c_x @ x_dot + g_x + force - m @ x_ddot - m_dx_inv_f
        expected = (law.estimate(t) - h) - m_dx_inv_f
        np.testing.assert_allclose(impedance_residual(impedance, arm, q, dq, x_ddot, reference), expected,
                                   rtol=1e-7, atol=1e-7 * max(1.0, np.abs(h).max()))


def test_lyapunov_derivative_in_free_space(arm, impedance):
    """V' = x_e^T P x_e' + Tr(W̃^T Γ Ŵ') = -x_e^T Q x_e / 2 along eq. (18) (free space, h = W^T z) with eq. (19)."""
    rng = np.random.default_rng(13)
    dt, gamma = 1e-3, 0.1
    law = make_adaptive(arm, impedance, seed=6, gamma=gamma)
    q_matrix = np.reshape(PAPER_LYAPUNOV_Q, (4, 4))
    a_e, b_e, p = impedance.error_dynamics_matrix(), input_matrix(impedance), law.lyapunov_p
    for t, q, dq, reference, _ in random_samples(arm, 14):
        true_weights = rng.normal(0.0, 20.0, (21, 2))
        w_hat = law.weights
        w_tilde = w_hat - true_weights
        z = law.basis.evaluate(t)
        x_e = error_state(arm, q, dq, reference)
        law.torque(t, q, dq, reference)
        law.advance(dt)
        w_hat_dot = (law.weights - w_hat) / dt
        x_e_dot = a_e @ x_e + b_e @ (w_tilde.T @ z)
        coupling = x_e @ p @ b_e @ (w_tilde.T @ z)  # the term the update law must cancel
        v_dot = x_e @ p @ x_e_dot + np.trace(w_tilde.T @ (gamma * np.eye(21)) @ w_hat_dot)
        expected = -0.5 * x_e @ q_matrix @ x_e
        scale = abs(expected) + abs(coupling)
        np.testing.assert_allclose(v_dot, expected, rtol=0.0, atol=1e-9 * scale)
        # the cancelled term is far above the tolerance: a wrong sign in (19) would leave 2 x_e^T P B_e W̃^T z
        assert abs(coupling) > 1e-3 * scale


# ---- Fourier basis ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize('terms, period, constant', [(21, 10.0, 0.1), (1, 10.0, 0.1), (7, 2.5, 1.0), (41, 3.3, 0.5)])
def test_fourier_basis_matches_direct_formula(terms, period, constant):
    basis = FourierBasis(terms, period, constant)
    omega = 2.0 * math.pi / period
    assert math.isclose(basis.omega, omega)
    for t in (0.0, 0.001, 0.37, 2.5, 7.3, 9.999, 19.9):
        expected = [constant]
        for k in range(1, (terms - 1) // 2 + 1):
            expected += [math.cos(k * omega * t), math.sin(k * omega * t)]
        z = basis.evaluate(t)
        assert z.shape == (terms,)
        np.testing.assert_allclose(z, expected, rtol=0.0, atol=1e-12)
        assert basis.evaluate_list(t) == z.tolist()


@pytest.mark.parametrize('terms', [20, 0, -1, True, False, 21.0, '21', None])
def test_fourier_basis_rejects_bad_terms(terms):
    with pytest.raises(ConfigurationError, match='odd integer'):
        FourierBasis(terms)


@pytest.mark.parametrize('kwargs', [{'period': 0.0}, {'period': -1.0}, {'constant': math.nan}, {'constant': 0.0}])
def test_fourier_basis_rejects_bad_period_and_constant(kwargs):
    with pytest.raises(FcImpedanceError):
        FourierBasis(21, **kwargs)


def test_fourier_basis_accepts_numpy_integer():
    assert FourierBasis(np.int64(5)).terms == 5


@pytest.mark.parametrize('kwargs, match', [
    ({'gamma': 0.0}, 'gamma'),
    ({'gamma': -0.1}, 'gamma'),
    ({'lyapunov_q': -np.eye(4)}, 'Q'),
    ({'lyapunov_q': np.eye(3)}, 'Q'),
    ({'initial_weights': np.zeros((20, 2))}, 'weights'),
])
def test_adaptive_law_rejects_bad_gains(arm, kwargs, match):
    arguments = {'gamma': 0.1, 'lyapunov_q': np.reshape(PAPER_LYAPUNOV_Q, (4, 4)), 'initial_weights': np.zeros((21, 2))}
    arguments.update(kwargs)
    with pytest.raises(FcImpedanceError, match=match):
        AdaptiveLaw(arm, TargetImpedance.paper(), FourierBasis(), **arguments)
