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


def _estimate(name, cutoff_hz=50.0, scenario=None, coupling='full'):
    """The estimate along a scenario's offline run, with the scenario's controller model (any arm)."""
    scenario = load_scenario(CONFIG / f'{name}.yaml') if scenario is None else scenario
    series = run_scenario(scenario)
    law, reference = scenario.law(), scenario.pose_reference()
    estimator = WrenchEstimator(scenario.controller_model(), law.task, law.impedance, scenario.control_period,
                                cutoff_hz, mode=scenario.controller['mode'], coupling=coupling)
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


# ---- any arm from its URDF: eq. (13) with Λ, eq. (9) with M ----------------------------------------------

def _task_estimate(scenario, coupling=None):
    """(series, estimate) with the law's coupling (or ``coupling``)."""
    law = scenario.law()
    series, estimate, _ = _estimate(None, scenario=scenario,
                                    coupling=getattr(law, 'coupling', 'full') if coupling is None else coupling)
    return series, estimate


def _panda(mode, coupling='full', offset=(0.0, 0.0, 0.0)):
    scenario = load_scenario(CONFIG / f'panda_wall_{mode}.yaml')
    scenario.controller['force_cancel.coupling'] = coupling
    scenario.simulator['contact_offset'] = list(offset)
    return scenario


@pytest.mark.parametrize('mode, coupling', [('force_cancel', 'full'), ('force_cancel', 'decoupled'),
                                            ('hogan', 'full')])
def test_the_task_space_estimate_matches_the_pandas_wall_force(mode, coupling):
    """The 7-joint Panda (pose task, null-space posture): the estimate's x row against the wall force in steady
    contact; the other rows, which no force drives, stay near zero: the tangential force, and the moment about the
    tool origin, which the wall's force at that origin does not have (below the moment of a 1 mm lever)."""
    series, estimate = _task_estimate(_panda(mode, coupling))
    assert estimate.shape == (len(series.t), 6)
    force = series.wrench[:, 0]
    steady = _steady_contact(series)
    relative = np.abs(estimate[steady, 0] - force[steady]) / force[steady]
    moment = np.abs(estimate[steady, 3:]).max()
    print(f'{mode} {coupling}: steady contact max {relative.max():.2%}, median {np.median(relative):.2%}; peak '
          f'{estimate[:, 0].max():.3f} N against {force.max():.3f} N; largest moment {moment:.4f} N m')
    # Measured: max 3.4 % / 2.7 % / 5.1 %, median 0.38 % / 0.39 % / 0.38 % (force-cancel full / decoupled, Hogan);
    # the lag times dF/dt is most of it. Moments: 0.003 / 0.002 / 0.008 N m.
    assert relative.max() < 0.10 and np.median(relative) < 0.01
    assert estimate[:, 0].max() == pytest.approx(force.max(), rel=0.01)
    assert np.abs(estimate[steady, 1:3]).max() < 0.01 * force.max()  # smooth wall: no tangential force
    assert np.abs(estimate[force == 0.0, :3]).max() < 0.02 * force.max()
    assert moment < 1e-3 * force.max()


def test_the_estimate_must_read_back_the_loop_the_law_makes():
    """The decoupled law's loop is Λ (x'' - x_d'') = Λ_bd (a - x_d'') - F: read back as eq. (13) (the full Λ) the
    estimate is wrong by far more than the wall force (measured: 11 times it), so the controller gives the
    estimator the law's coupling."""
    series, estimate = _task_estimate(_panda('force_cancel', 'decoupled'), coupling='full')
    steady = _steady_contact(series)
    force = series.wrench[steady, 0]
    assert np.median(np.abs(estimate[steady, 0] - force) / force) > 1.0


#: A contact point 4 cm along the tool's y and 3 cm along its z (the tool points down: 3 cm below the tool origin and
#: 4 cm to the side in the base frame), so the wall force has a moment about the tool origin about base y and z.
CONTACT_OFFSET = (0.0, 0.04, 0.03)


@pytest.mark.parametrize('mode', ['force_cancel', 'hogan'])
def test_with_a_contact_offset_the_moment_rows_are_r_cross_f(mode):
    """The wall force F acts at c = o + R contact_offset: about the tool origin o (where the task's wrench is
    taken) it carries the moment (R contact_offset) × F, here derived from the plant model's tool rotation and the
    run's force. The estimate's moment rows equal it in steady contact (measured within 0.2 % / 1.4 % of its
    largest value, Hogan / force-cancel), Hogan's law reads it from the wrench (the plant's contact_wrench), and
    Hogan's loop (eq. 9) then holds the rotation at K_r e_r = -(r × F) at rest (measured within 0.5 % at the
    peak)."""
    scenario = _panda(mode, offset=CONTACT_OFFSET)
    series, estimate = _task_estimate(scenario)
    robot = scenario.plant_model()
    lever = np.array([robot.tool_pose(q)[1] @ np.asarray(CONTACT_OFFSET) for q in series.q])
    expected = np.cross(lever, series.wrench)
    steady = _steady_contact(series)
    largest = np.abs(expected[steady]).max()
    worst = np.abs(estimate[steady, 3:] - expected[steady]).max()
    print(f'{mode}: moment up to {largest:.3f} N m, estimate within {worst:.4f} N m ({worst / largest:.2%})')
    assert largest > 0.5 and abs(expected[steady, 0]).max() < 1e-9  # r × F about y and z only (F along x)
    assert worst < 0.03 * largest
    plant, mujoco = scenario.plant(), scenario.plant('mujoco')
    for k in np.nonzero(steady)[0][::200]:  # the wrench the runner gives Hogan's law, state by state
        plant.reset(series.q[k], series.dq[k])
        wrench = plant.contact_wrench()
        np.testing.assert_allclose(wrench[:3], series.wrench[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(wrench[3:], expected[k], rtol=0, atol=1e-9)
        mujoco.reset(series.q[k], series.dq[k])  # MuJoCo's own force (its soft contact), the same lever
        wrench = mujoco.contact_wrench()
        assert wrench[0] == pytest.approx(series.wrench[k, 0], rel=0.05)
        np.testing.assert_allclose(wrench[3:], np.cross(lever[k], wrench[:3]), rtol=0, atol=1e-6)
    if mode == 'hogan':
        peak = int(np.argmax(series.normal_force))
        stiffness = np.diag(scenario.law().impedance.stiffness)[3:]
        np.testing.assert_allclose(series.orientation_error[peak], -expected[peak] / stiffness, rtol=0.02,
                                   atol=1e-5)


def test_the_estimate_through_the_papers_urdf_is_the_closed_form_models():
    """planar_xy through urdf/two_link_arm.urdf (Pinocchio): the same estimate as the closed-form model's."""
    scenario = load_scenario(CONFIG / 'case1_force_cancel.yaml')
    _, closed_form, _ = _estimate('case1_force_cancel')
    scenario.controller['robot_description_file'] = 'urdf/two_link_arm.urdf'
    _, generic, _ = _estimate('case1_force_cancel', scenario=scenario)
    np.testing.assert_allclose(generic, closed_form, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize('coupling', ['full', 'decoupled'])
def test_at_rest_the_pose_estimate_is_the_law_inertia_times_the_commanded_acceleration(coupling):
    """At rest (x'' = 0) the estimate is what the law's task force would be against a wall holding the arm still:
    Λ a (eq. 13 read back) or, decoupled, Λ x_d'' + Λ_bd (a - x_d''), all six rows, with Λ^-1 from the
    articulated-body algorithm's response to unit wrenches (not the estimator's J D^-1 J^T) and the orientation
    error from scipy's rotation vector."""
    from scipy.spatial.transform import Rotation
    from test_task_math import PANDA_Q0, inverse_task_inertia_from_aba, jacobian_from_poses

    from fc_impedance.core.robot import RobotModel, read_description
    from fc_impedance.core.task_space import PoseSample, TaskSpace
    from fc_impedance.core.wrench_estimate import WrenchEstimator

    text, _ = read_description('', 'package://example-robot-data/robots/panda_description/urdf/panda.urdf')
    robot = RobotModel(text, [f'panda_joint{i}' for i in range(1, 8)], 'panda_link0', 'panda_hand_tcp')
    impedance = TargetImpedance(np.r_[np.full(3, 0.5), np.full(3, 0.05)], np.r_[np.full(3, 70.0), np.full(3, 3.0)],
                                np.r_[np.full(3, 1000.0), np.full(3, 50.0)])
    estimator = WrenchEstimator(robot, TaskSpace('pose'), impedance, 1e-3, cutoff_hz=30.0, coupling=coupling)
    rng = np.random.default_rng(9)
    for _ in range(3):
        q = PANDA_Q0 + rng.normal(scale=0.2, size=7)
        position, rotation = robot.tool_pose(q)
        desired = Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix() @ rotation
        reference = PoseSample(position + rng.normal(scale=0.01, size=3), rng.normal(scale=0.05, size=3),
                               rng.normal(scale=0.3, size=3), desired)
        estimator.reset()
        for k in range(5):
            result = estimator.update(k * 1e-3, q, np.zeros(7), reference)
        error = np.r_[position - reference.position, Rotation.from_matrix(rotation @ desired.T).as_rotvec()]
        rate = -np.r_[reference.velocity, np.zeros(3)]
        acceleration_desired = np.r_[reference.acceleration, np.zeros(3)]
        feedback = -impedance.inertia_inv @ (impedance.damping @ rate + impedance.stiffness @ error)
        mobility = inverse_task_inertia_from_aba(robot, q, jacobian_from_poses(robot, q))
        if coupling == 'full':
            expected = np.linalg.solve(mobility, acceleration_desired + feedback)
        else:
            blocks = np.zeros((6, 6))
            blocks[:3, :3], blocks[3:, 3:] = np.linalg.inv(mobility[:3, :3]), np.linalg.inv(mobility[3:, 3:])
            expected = np.linalg.solve(mobility, acceleration_desired) + blocks @ feedback
        np.testing.assert_allclose(result, expected, rtol=1e-6, atol=1e-6)
