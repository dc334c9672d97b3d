"""The simulated plant (wall, RK4 integrator) and the offline closed loop against the paper's section 5 numbers."""

import math
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.analysis.metrics import compute_metrics, free_space_torque_agreement
from fc_impedance.core.arm import ArmParameters, TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, DivergenceError, ShapeError
from fc_sim.core.contact import Wall
from fc_sim.core.plant import ArmPlant
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
PAPER_Q0 = (0.0022, 1.5019)
NO_WALL = Wall(position_x=100.0)  # out of the arm's reach (1.5 m)


# ---- the wall --------------------------------------------------------------------------------------------------

def test_wall_force_zero_outside_and_spring_inside():
    wall = Wall(0.95, 5.0e4)
    for x in (-1.0, 0.0, 0.8, 0.95 - 1e-9, 0.95):
        assert wall.force_scalars(x, 0.3) == 0.0
    for depth in (1e-6, 1e-3, 0.003, 0.05):
        assert wall.force_scalars(0.95 + depth, -0.2) == pytest.approx(5.0e4 * depth, rel=1e-9)


def test_wall_damping_never_pulls():
    wall = Wall(0.95, 5.0e4, damping=200.0)
    assert wall.force_scalars(0.96, 0.5) == pytest.approx(5.0e4 * 0.01 + 200.0 * 0.5)
    assert wall.force_scalars(0.96, -1.0) == pytest.approx(5.0e4 * 0.01 - 200.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, vx = rng.uniform(0.9, 1.0), rng.uniform(-20.0, 20.0)
        force = wall.force_scalars(x, vx)
        assert force >= 0.0
        if x <= 0.95:
            assert force == 0.0
    assert wall.force_scalars(0.951, -10.0) == 0.0  # the damper would pull: clipped


@pytest.mark.parametrize('kwargs', [{'stiffness': -1.0}, {'damping': -1.0}, {'position_x': math.nan},
                                    {'position_x': 'far'}, {'stiffness': math.inf}])
def test_wall_rejects_bad_parameters(kwargs):
    with pytest.raises(ConfigurationError):
        Wall(**kwargs)


def test_plant_contact_wrench_is_normal_to_the_wall():
    arm = TwoLinkArm()
    q = arm.inverse_kinematics([0.96, 1.0])
    plant = ArmPlant(arm, Wall(0.95, 5.0e4), q)
    fx, fy = plant.contact_wrench_scalars()
    assert fx == pytest.approx(5.0e4 * 0.01, rel=1e-9)
    assert fy == 0.0


def test_plant_acceleration_in_contact_matches_forward_dynamics():
    """One tiny RK4 step from rest agrees with q'' of eq. (7) with the wall force F = [k d, 0]."""
    arm = TwoLinkArm()
    q = arm.inverse_kinematics([0.955, 1.0])
    tau = (3.0, -2.0)
    plant = ArmPlant(arm, Wall(0.95, 5.0e4), q, substeps=1)
    qdd = arm.forward_dynamics(q, [0.0, 0.0], tau, [5.0e4 * 0.005, 0.0])
    dt = 1e-7
    plant.step(tau, dt)
    np.testing.assert_allclose(plant.state[2:] / dt, qdd, rtol=1e-5)
    np.testing.assert_allclose(plant.time, dt)


# ---- energy ----------------------------------------------------------------------------------------------------

def kinetic_energy(arm, state):
    q, dq = state[:2], state[2:]
    return 0.5 * dq @ arm.mass_matrix(q) @ dq


def potential_energy(arm, q):
    (m1, m2), (l1, _), (lc1, lc2) = (arm.parameters.link_masses, arm.parameters.link_lengths,
                                     arm.parameters.com_distances)
    return arm.parameters.gravity * (m1 * lc1 * math.sin(q[0])
                                     + m2 * (l1 * math.sin(q[0]) + lc2 * math.sin(q[0] + q[1])))


def test_gravity_compensation_at_rest_stays_at_rest():
    arm = TwoLinkArm()
    plant = ArmPlant(arm, NO_WALL, PAPER_Q0)
    tau = arm.gravity_vector(PAPER_Q0)
    for _ in range(1000):
        plant.step(tau, 1e-3)
    np.testing.assert_allclose(plant.state[:2], PAPER_Q0, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(plant.state[2:], 0.0, atol=1e-12)
    assert plant.time == pytest.approx(1.0)


def test_without_compensation_the_arm_falls():
    """Guards the test above: the paper's start pose is not an equilibrium."""
    plant = ArmPlant(TwoLinkArm(), NO_WALL, PAPER_Q0)
    for _ in range(100):
        plant.step((0.0, 0.0), 1e-3)
    assert plant.state[0] < PAPER_Q0[0] - 0.03  # the shoulder drops about 0.07 rad in 0.1 s


@pytest.mark.parametrize('dq0', [(1.5, -2.0), (0.0, 3.0), (-2.5, 1.0)])
def test_compensated_arm_conserves_kinetic_energy(dq0):
    """tau = g(q) leaves D q'' + C q' = 0: the Coriolis/centrifugal terms do no work, so 0.5 q'^T D q' is constant.

    The plant holds the torque over a step, so exact compensation along the trajectory is modelled by an arm whose
    gravity is zero (g(q) = 0 = tau); the full-gravity case is the conservative test below.
    """
    arm = TwoLinkArm(ArmParameters(gravity=0.0))
    plant = ArmPlant(arm, NO_WALL, PAPER_Q0, dq0)
    initial = kinetic_energy(arm, plant.state)
    energies = []
    for _ in range(1000):
        plant.step(arm.gravity_vector(plant.state[:2]), 1e-3)
        energies.append(kinetic_energy(arm, plant.state))
    np.testing.assert_allclose(energies, initial, rtol=1e-6)
    assert abs(plant.state[1] - PAPER_Q0[1]) > 0.5  # the elbow really moved, so C q' was exercised


def test_free_arm_conserves_total_energy():
    """tau = 0 under gravity: kinetic + potential energy is conserved by RK4 to 1e-6 relative over 1 s."""
    arm = TwoLinkArm()
    plant = ArmPlant(arm, NO_WALL, PAPER_Q0, (1.0, -1.0))
    initial = kinetic_energy(arm, plant.state) + potential_energy(arm, plant.state[:2])
    scale = abs(initial) + kinetic_energy(arm, plant.state)
    total = []
    for _ in range(1000):
        plant.step((0.0, 0.0), 1e-3)
        total.append(kinetic_energy(arm, plant.state) + potential_energy(arm, plant.state[:2]))
    np.testing.assert_allclose(total, initial, rtol=0.0, atol=1e-6 * scale)
    assert kinetic_energy(arm, plant.state) > 2.0 * kinetic_energy(arm, np.array([*PAPER_Q0, 1.0, -1.0]))


def test_wall_spring_conserves_energy():
    """An elastic wall returns the energy it stores: kinetic + wall spring energy constant over a bounce."""
    arm = TwoLinkArm(ArmParameters(gravity=0.0))
    wall = Wall(0.95, 5.0e4)
    q0 = arm.inverse_kinematics([0.945, 1.0])
    dq0 = np.linalg.solve(arm.jacobian(q0), [1.0, 0.0])  # 1 m/s towards the wall
    plant = ArmPlant(arm, wall, q0, dq0)
    initial = kinetic_energy(arm, plant.state)
    deepest = 0.0
    for _ in range(400):
        plant.step((0.0, 0.0), 1e-4)
        x = arm.forward_kinematics(plant.state[:2])[0]
        deepest = max(deepest, x - 0.95)
        spring = 0.5 * wall.stiffness * max(x - 0.95, 0.0) ** 2
        # 1e-4: RK4 loses its order at the kink of the force where contact starts and ends
        np.testing.assert_allclose(kinetic_energy(arm, plant.state) + spring, initial, rtol=1e-4)
    assert deepest > 1e-3  # about 1.8 mm deep
    assert x < 0.95        # and back out


def test_plant_refuses_bad_initial_state():
    with pytest.raises(ShapeError, match='initial joint positions'):
        ArmPlant(TwoLinkArm(), NO_WALL, (0.1, 0.2, 0.3))


# ---- the paper's numbers ---------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def runs():
    """Each shipped scenario run once: {name: (scenario, series, metrics)}."""
    results = {}
    for name in ('case1_hogan', 'case1_force_cancel', 'case2_adaptive'):
        scenario = load_scenario(CONFIG / f'{name}.yaml')
        series = run_scenario(scenario)
        results[name] = (scenario, series, compute_metrics(series))
    return results


def test_hogan_peak_contact_force(runs):
    assert 135.0 <= runs['case1_hogan'][2]['peak_contact_force_n'] <= 148.0


def test_force_cancel_peak_contact_force(runs):
    assert 150.0 <= runs['case1_force_cancel'][2]['peak_contact_force_n'] <= 168.0


def test_force_cancel_pushes_harder_than_hogan(runs):
    """Eq. (13) scales the force by M D_x^-1 with M = 0.15 < apparent mass 0.168: the paper's 160 N vs 140 N."""
    assert runs['case1_force_cancel'][2]['peak_contact_force_n'] > 1.05 * runs['case1_hogan'][2]['peak_contact_force_n']


@pytest.mark.parametrize('name', ['case1_hogan', 'case1_force_cancel', 'case2_adaptive'])
def test_contact_force_is_normal_and_consistent_with_the_wall(runs, name):
    _, series, metrics = runs[name]
    assert metrics['peak_tangential_force_n'] == 0.0
    np.testing.assert_array_equal(series.wrench[:, 1], 0.0)
    penetration = series.x[:, 0] - series.wall_position_x
    np.testing.assert_allclose(series.wrench[:, 0], 5.0e4 * np.maximum(penetration, 0.0), rtol=1e-12, atol=1e-12)
    # the reference cuts 5 cm into the wall for about a quarter of the lap
    assert 1.5 < metrics['contact_duration_s'] < 3.0
    assert metrics['max_contact_deviation_m'] > 0.04


@pytest.mark.parametrize('name', ['case1_hogan', 'case1_force_cancel', 'case2_adaptive'])
def test_tracking_error_at_0p1s(runs, name):
    _, series, metrics = runs[name]
    assert metrics['tracking_error_at_0p1s_m'] < 5e-3
    assert series.tracking_error[0] == pytest.approx(0.05, abs=1e-3)  # the paper's 5 cm initial error


def test_hogan_and_force_cancel_identical_before_contact(runs):
    hogan, cancel = runs['case1_hogan'][1], runs['case1_force_cancel'][1]
    assert free_space_torque_agreement(hogan, cancel) < 1e-9
    first_contact = int(np.argmax(hogan.wrench[:, 0] > 0.0))
    assert first_contact > 1000  # more than a second of free space was compared
    np.testing.assert_allclose(hogan.q[:first_contact], cancel.q[:first_contact], rtol=1e-12, atol=1e-14)
    # and the agreement measure does see the contact phase, where the laws differ
    assert np.abs(hogan.torque[first_contact:] - cancel.torque[first_contact:]).max() > 1.0


def test_adaptive_peak_force_like_hogan(runs):
    hogan = runs['case1_hogan'][2]['peak_contact_force_n']
    adaptive = runs['case2_adaptive'][2]['peak_contact_force_n']
    assert abs(adaptive - hogan) <= 0.15 * hogan


def test_adaptive_free_space_tracking_and_bounded_weights(runs):
    _, series, metrics = runs['case2_adaptive']
    assert metrics['free_space_rms_error_m'] < 5e-3
    assert math.isfinite(metrics['max_abs_weight'])
    assert metrics['max_abs_weight'] < 1e3
    assert series.weights.shape == (series.t.size, 21, 2)
    np.testing.assert_array_equal(series.weights[0, 0], [-30.0, 50.0])
    np.testing.assert_allclose(series.h_hat[0], [-3.0, 5.0], rtol=1e-12)
    assert np.abs(series.weights[-1] - series.weights[0]).max() > 1e-3  # the weights did adapt


def test_case1_free_space_tracking(runs):
    for name in ('case1_hogan', 'case1_force_cancel'):
        metrics = runs[name][2]
        assert metrics['free_space_rms_error_m'] < 1e-3
        assert metrics['settling_time_s'] < 0.1  # "transients end in about 0.1 s"


def test_substep_convergence(runs):
    scenario, _, metrics = runs['case1_force_cancel']
    assert scenario.simulator['physics_substeps'] == 4
    finer = compute_metrics(run_scenario(scenario, substeps=8))['peak_contact_force_n']
    assert abs(finer - metrics['peak_contact_force_n']) < 1e-3 * finer


@pytest.mark.parametrize('name', ['case1_hogan', 'case1_force_cancel'])
def test_recorded_torque_is_the_law_at_the_recorded_sample(runs, name):
    """The runner's wiring: tau_k = law(t_k, q_k, q'_k, x_d(t_k), F(t_k)), sampled in free space and in contact."""
    scenario, series, _ = runs[name]
    law, reference = scenario.law(), scenario.reference()
    in_contact = np.nonzero(series.wrench[:, 0] > 0.0)[0]
    for k in [0, 1, 500, 1349, *in_contact[::400], in_contact[-1]]:
        torque = law.torque(series.t[k], series.q[k], series.dq[k], reference.sample(series.t[k]), series.wrench[k])
        np.testing.assert_allclose(series.torque[k], torque, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(series.x_d[k], reference.sample(series.t[k]).position, rtol=1e-15)
        np.testing.assert_allclose(series.x[k], scenario.plant_model().forward_kinematics(series.q[k]), rtol=1e-15)


def test_recorded_adaptive_weights_follow_eq_19(runs):
    """W_{k+1} - W_k = -T / gamma z(t_k) x_e(t_k)^T P B_e: one Euler step of (19) per control period."""
    scenario, series, _ = runs['case2_adaptive']
    law, reference, arm = scenario.law(), scenario.reference(), scenario.controller_model()
    b_e = np.vstack([np.zeros((2, 2)), np.linalg.inv(law.impedance.inertia)])
    period = scenario.control_period
    in_contact = np.nonzero(series.wrench[:, 0] > 0.0)[0]
    for k in [0, 1, 250, 999, in_contact[0], in_contact[len(in_contact) // 2], series.t.size - 2]:
        sample = reference.sample(series.t[k])
        velocity = arm.jacobian(series.q[k]) @ series.dq[k]
        x_e = np.concatenate([series.x[k] - sample.position, velocity - sample.velocity])
        expected = -period / law.gamma * np.outer(law.basis.evaluate(series.t[k]), x_e @ law.lyapunov_p @ b_e)
        step = series.weights[k + 1] - series.weights[k]
        np.testing.assert_allclose(step, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())
        np.testing.assert_allclose(series.h_hat[k], series.weights[k].T @ law.basis.evaluate(series.t[k]), rtol=1e-12)


def test_runner_is_deterministic(runs):
    scenario, series, _ = runs['case1_hogan']
    short = load_scenario(CONFIG / 'case1_hogan.yaml')
    short.simulator['duration_s'] = 0.05
    again = run_scenario(short)
    assert again.t.size == 50
    np.testing.assert_array_equal(again.torque, series.torque[:50])
    np.testing.assert_array_equal(again.q, series.q[:50])


# ---- divergence ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('rate_hz', [200.0, 250.0])
def test_unstable_rate_raises_divergence_error(tmp_path, rate_hz):
    text = (CONFIG / 'case1_hogan.yaml').read_text()
    assert text.count('control_rate_hz: 1000.0') == 1  # set once, under /**
    path = tmp_path / f'hogan_{int(rate_hz)}hz.yaml'
    path.write_text(text.replace('control_rate_hz: 1000.0', f'control_rate_hz: {rate_hz!r}'))
    scenario = load_scenario(path, check_stability=False)
    assert scenario.control_period == pytest.approx(1.0 / rate_hz)
    with pytest.raises(DivergenceError, match='diverged'):
        run_scenario(scenario)
