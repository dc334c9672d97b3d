"""The sensorless contact-force estimate (eqs. 13 and 9) against the simulated wall force of the paper's Case 1."""

from pathlib import Path

import numpy as np
import pytest

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, UnknownModeError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.reference import ReferenceSample
from fc_impedance.core.task_space import TaskSpace
from fc_impedance.core.wrench_estimate import WrenchEstimator
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
#: Contact samples near onset and release are left out of the steady-contact comparison (s).
EDGE_S = 0.05


PLANE = TaskSpace('planar_xy')


def planar_estimator(impedance, arm=None, period=1e-3, cutoff_hz=50.0, mode='force_cancel'):
    return WrenchEstimator(TwoLinkArm() if arm is None else arm, PLANE, impedance, period, cutoff_hz, mode)


def _estimate(name, cutoff_hz=50.0, scenario=None):
    """The estimate along a scenario's offline run, with the scenario's controller model (any arm)."""
    scenario = load_scenario(CONFIG / f'{name}.yaml') if scenario is None else scenario
    series = run_scenario(scenario)
    law, reference = scenario.law(), scenario.pose_reference()
    estimator = WrenchEstimator(scenario.controller_model(), law.task, law.impedance, scenario.control_period,
                                cutoff_hz, mode=scenario.controller['mode'])
    estimate = np.array([estimator.update(t, series.q[k], series.dq[k], reference.sample_pose(t))
                         for k, t in enumerate(series.t)])
    return series, estimate, estimator


@pytest.fixture(scope='module', params=['case1_force_cancel', 'case1_hogan'])
def case1(request):
    return _estimate(request.param)


def _steady_contact(series):
    force = series.wrench[:, 0]
    contact_times = series.t[force > 0.0]
    return ((force > 0.2 * force.max()) & (series.t > contact_times[0] + EDGE_S)
            & (series.t < contact_times[-1] - EDGE_S))


def test_the_estimate_matches_the_wall_force_in_steady_contact(case1):
    series, estimate, _ = case1
    force = series.wrench[:, 0]
    steady = _steady_contact(series)
    relative = np.abs(estimate[steady, 0] - force[steady]) / force[steady]
    # Measured at 50 Hz: max 2.5 %, median 0.3 % (both laws); the lag (3.2 ms) times dF/dt is most of it.
    assert relative.max() < 0.10
    assert relative.max() < 0.04 and np.median(relative) < 0.01
    assert np.abs(estimate[steady, 1]).max() < 0.01 * force.max()  # smooth wall: no tangential force
    assert estimate[:, 0].max() == pytest.approx(force.max(), rel=0.01)


def test_the_estimate_stays_near_zero_in_free_space_and_through_the_start_up_transient(case1):
    series, estimate, _ = case1
    free = (series.t > 0.3) & (series.wrench[:, 0] <= 0.0)
    assert np.abs(estimate[free]).max() < 2.0  # N; measured 0.9 N (force-cancel), 0.7 N (Hogan)
    # The start-up transient accelerates at about 1000 m/s^2: pairing x'' with the command it came from keeps
    # the estimate at zero there (measured < 0.1 N).
    assert np.abs(estimate[series.t < 0.3]).max() < 1.0


def test_the_estimate_lags_the_force_by_lag_s(case1):
    series, estimate, estimator = case1
    steady = _steady_contact(series)
    force = series.wrench[:, 0]
    delayed = np.interp(series.t - estimator.lag_s, series.t, force)
    plain = np.abs(estimate[steady, 0] - force[steady]).max()
    shifted = np.abs(estimate[steady, 0] - delayed[steady]).max()
    assert estimator.lag_s == pytest.approx(1.0 / (2.0 * np.pi * 50.0), rel=0.01)
    assert shifted < 0.1 * plain  # measured: 0.8 N -> 0.02 N


def test_without_the_filter_the_estimate_is_within_half_a_percent():
    series, estimate, estimator = _estimate('case1_force_cancel', cutoff_hz=None)
    steady = _steady_contact(series)
    force = series.wrench[:, 0]
    assert estimator.lag_s == pytest.approx(0.5e-3)
    assert (np.abs(estimate[steady, 0] - force[steady]) / force[steady]).max() < 0.005


def test_adaptive_mode_is_flagged_because_its_loop_is_eq13_only_once_h_hat_has_converged():
    series, estimate, estimator = _estimate('case2_adaptive')
    assert not estimator.closed_loop_known
    free = (series.t > 0.3) & (series.wrench[:, 0] <= 0.0)
    assert np.abs(estimate[free]).max() > 10.0  # the approximation error h^ - h appears as a force


@pytest.mark.parametrize('mode', ['force_cancel', 'hogan'])
def test_at_rest_the_estimate_is_the_impedance_force_weighted_by_dx_or_m(mode):
    arm = TwoLinkArm()
    impedance = TargetImpedance([0.2, 0.12], [80.0, 120.0], [2500.0, 3500.0])
    estimator = planar_estimator(impedance, arm, cutoff_hz=30.0, mode=mode)
    for q in ([0.3, 1.2], [-0.4, 2.0], [1.0, -1.3]):
        estimator.reset()
        x = arm.forward_kinematics(q)
        reference = ReferenceSample(x + [0.01, -0.02], np.array([0.05, 0.1]), np.array([0.3, -0.2]))
        for k in range(5):  # at rest: x'' = 0, so F = W (a - 0) with a = x_d'' - M^-1 (B e' + K e)
            result = estimator.update(k * 1e-3, q, [0.0, 0.0], reference)
        impedance_force = (impedance.damping @ (-reference.velocity) + impedance.stiffness @ (x - reference.position)
                           - impedance.inertia @ reference.acceleration)
        weight = arm.cartesian_dynamics(q, [0.0, 0.0])[0] @ impedance.inertia_inv if mode != 'hogan' else np.eye(2)
        np.testing.assert_allclose(result, -weight @ impedance_force, rtol=1e-9)
        np.testing.assert_allclose(estimator.estimate, result)


def test_a_repeated_stamp_changes_nothing_and_time_jumps_restart_the_difference_quotient():
    one = planar_estimator(TargetImpedance.paper())
    rng = np.random.default_rng(5)
    assert not one.ready
    for k in range(20):
        q, dq = rng.uniform([0.0, 0.5], [1.0, 2.5]), rng.uniform(-1, 1, 2)
        ref = tuple(rng.uniform(-1, 1, 6))
        sample = ReferenceSample(np.array(ref[:2]), np.array(ref[2:4]), np.array(ref[4:]))
        one.update(k * 1e-3, q, dq, sample)
    assert one.ready
    held = one.estimate
    np.testing.assert_array_equal(one.update(19 * 1e-3, q + 0.1, dq, sample), held)  # the same stamp again: no-op
    assert one.ready
    np.testing.assert_array_equal(one.update(0.0, q, dq, sample), held)  # time went back: restart, hold
    assert not one.ready
    np.testing.assert_array_equal(one.update(1.0, q, dq, sample), held)  # a gap: restart again
    one.update(1.001, q, dq, sample)
    assert one.ready
    one.reset()
    assert not one.ready and one.estimate.tolist() == [0.0, 0.0]


def test_bad_settings_are_refused():
    with pytest.raises(ConfigurationError, match='Nyquist'):
        planar_estimator(TargetImpedance.paper(), cutoff_hz=600.0)
    with pytest.raises(UnknownModeError, match='unknown control mode'):
        planar_estimator(TargetImpedance.paper(), mode='sensor')
    with pytest.raises(ValueError, match='period'):
        planar_estimator(TargetImpedance.paper(), period=0.0)


# ---- any arm from its URDF (issue 9): eq. (13) with Λ, eq. (9) with M ----------------------------------------------

@pytest.mark.parametrize('mode', ['force_cancel', 'hogan'])
def test_the_task_space_estimate_matches_the_pandas_wall_force(mode):
    """The 7-joint Panda (pose task, null-space posture): the estimate's x row against the wall force in steady
    contact; the other rows, which no force drives, stay near zero."""
    series, estimate, _ = _estimate(f'panda_wall_{mode}')
    assert estimate.shape == (len(series.t), 6)
    force = series.wrench[:, 0]
    steady = _steady_contact(series)
    relative = np.abs(estimate[steady, 0] - force[steady]) / force[steady]
    print(f'{mode}: steady contact max {relative.max():.2%}, median {np.median(relative):.2%}; peak '
          f'{estimate[:, 0].max():.3f} N against {force.max():.3f} N')
    # Measured: max 3.4 % / 5.1 %, median 0.38 % (force-cancel / Hogan); the lag times dF/dt is most of it.
    assert relative.max() < 0.10 and np.median(relative) < 0.01
    assert estimate[:, 0].max() == pytest.approx(force.max(), rel=0.01)
    assert np.abs(estimate[steady, 1:3]).max() < 0.01 * force.max()  # smooth wall: no tangential force
    assert np.abs(estimate[force == 0.0, :3]).max() < 0.02 * force.max()


def test_the_estimate_through_the_papers_urdf_is_the_closed_form_models():
    """planar_xy through urdf/two_link_arm.urdf (Pinocchio): the same estimate as the closed-form model's."""
    scenario = load_scenario(CONFIG / 'case1_force_cancel.yaml')
    _, closed_form, _ = _estimate('case1_force_cancel')
    scenario.controller['robot_description_file'] = 'urdf/two_link_arm.urdf'
    _, generic, _ = _estimate('case1_force_cancel', scenario=scenario)
    np.testing.assert_allclose(generic, closed_form, rtol=1e-6, atol=1e-6)
