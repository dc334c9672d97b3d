"""The calibration of the sensorless estimate (fc_impedance/core/estimate_calibration.py, ~/calibrate's core): the
fit on data whose model is known, the joint residual of a plant with a known extra torque, the estimate before and
after on MuJoCo with joint damping and friction the model lacks, the excitation's derivatives, the file."""

import math
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, ForceControlError
from fc_impedance.core.estimate_calibration import Excitation, JointResidual, ResidualRecorder, fit_joint_residual
from fc_impedance.core.stamps import step_stamp_ns
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
JOINTS = ('joint1', 'joint2')


def test_the_fit_recovers_a_known_model_from_its_own_data():
    generator = np.random.default_rng(3)
    velocities = generator.normal(0.0, 0.3, (2000, 2))
    accelerations = generator.normal(0.0, 2.0, (2000, 2))
    truth = JointResidual(JOINTS, [0.05, -0.02], [1.0, 0.4], [0.5, 0.3], [0.1, 0.02], 0.01)
    residuals = np.array([truth.torque(v, a) for v, a in zip(velocities, accelerations, strict=True)])
    fitted = fit_joint_residual(JOINTS, velocities, accelerations, residuals)
    assert fitted.smoothing_speed == 0.01
    for name in ('offset', 'viscous', 'coulomb', 'armature'):
        np.testing.assert_allclose(getattr(fitted, name), getattr(truth, name), rtol=1e-4, atol=1e-6, err_msg=name)
    assert max(fitted.report['rms_after_nm']) < 1e-4 * max(fitted.report['rms_before_nm'])


def test_a_joint_that_did_not_move_gets_no_friction_fitted_to_noise():
    generator = np.random.default_rng(4)
    velocities = np.column_stack([generator.normal(0.0, 0.3, 500), generator.normal(0.0, 1e-5, 500)])
    accelerations = np.column_stack([generator.normal(0.0, 2.0, 500), generator.normal(0.0, 1e-4, 500)])
    residuals = np.column_stack([0.5 * np.tanh(velocities[:, 0] / 0.01), generator.normal(0.0, 0.01, 500)])
    fitted = fit_joint_residual(JOINTS, velocities, accelerations, residuals)
    assert fitted.viscous[1] == fitted.coulomb[1] == fitted.armature[1] == 0.0
    assert fitted.report['not_excited'] == ['joint2']


def test_the_recorder_measures_the_torque_the_model_lacks():
    """The paper's arm integrated with an extra joint torque -b q' that its model does not have: the recorder's
    residual tau - D q'' - n of each period is that torque (to the period's discretisation)."""
    arm, period, damping = TwoLinkArm(), 1e-3, np.array([0.8, 0.3])
    recorder = ResidualRecorder(arm, period)
    q, dq = np.array([0.3, 1.2]), np.zeros(2)

    def acceleration(q, dq, tau):
        return arm.forward_dynamics(q, dq, tau - damping * dq)

    for k in range(1500):
        tau = arm.gravity_torque(q) + np.array([2.0 * math.sin(6.0 * k * period), -1.0 * math.cos(4.0 * k * period)])
        recorder.record(q, dq, tau)
        h = period / 8
        for _ in range(8):  # RK4 with the torque held, as the plants
            a1 = acceleration(q, dq, tau)
            a2 = acceleration(q + 0.5 * h * dq, dq + 0.5 * h * a1, tau)
            a3 = acceleration(q + 0.5 * h * (dq + 0.5 * h * a1), dq + 0.5 * h * a2, tau)
            a4 = acceleration(q + h * (dq + 0.5 * h * a2), dq + h * a3, tau)
            q, dq = (q + h * dq + h * h / 6.0 * (a1 + a2 + a3),
                     dq + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))
    residual = np.array(recorder.residuals)
    expected = damping * np.array(recorder.velocities)
    assert np.abs(expected).max() > 0.1
    assert np.abs(residual - expected).max() < 0.02 * np.abs(expected).max()
    fitted = recorder.fit(JOINTS)
    np.testing.assert_allclose(fitted.viscous, damping, rtol=0.03)


def mujoco_scene(calibrate: bool, path=None):
    """The paper's arm on MuJoCo with joint damping and friction its model lacks, its circle in free space (the
    wall moved out of reach): calibrate over the first 2 s, then the third second is the test."""
    scenario = load_scenario(CONFIG / 'case1_force_cancel.yaml')
    scenario.simulator.update({'engine': 'mujoco', 'joint_damping': [0.5], 'joint_friction': [0.3],
                               'duration_s': 3.0, 'wall.point': [1.6, 0.0, 0.0]})
    scenario.controller.update({'calibration.at_start': calibrate, 'calibration.duration_s': 2.0,
                                'calibration.amplitude_m': 0.02, 'calibration.file': str(path or '')})
    return scenario


def free_space_estimates(scenario, controller=None):
    """|estimate| over the last second."""
    controller = controller or scenario.make_controller()
    controller.estimate_wanted = True
    plant, trajectory = scenario.plant(), scenario.pose_reference()
    values = []
    for k in range(scenario.steps):
        q, dq, _ = plant.sample()
        reference = controller.make_reference('', *trajectory.sample_message(k * 1e-3))
        command = controller.update(step_stamp_ns(k, 1000.0), q, dq, reference)
        if k >= 2000:
            values.append(np.linalg.norm(command.estimate[:2]))
        plant.step(command.efforts, 1e-3)
    return np.array(values), controller


def test_a_calibration_removes_most_of_the_free_space_estimate_and_is_kept_in_its_file(tmp_path):
    path = tmp_path / 'calibration.yaml'
    before, _ = free_space_estimates(mujoco_scene(False))
    after, controller = free_space_estimates(mujoco_scene(True, path))
    assert controller.calibrations == 1 and controller.calibration_result is not None
    print(f'free-space |estimate| median {np.median(before):.3f} -> {np.median(after):.3f} N, max '
          f'{before.max():.3f} -> {after.max():.3f} N')
    assert np.median(before) > 1.0
    assert np.median(after) < 0.2 * np.median(before)
    kept = JointResidual.load(path, JOINTS)
    np.testing.assert_array_equal(kept.viscous, controller.calibration_result.viscous)
    assert 'kept in' in controller.status_values()['calibration']
    # a controller started later takes it from the file: the same estimate without calibrating again
    later = mujoco_scene(False, path)
    again, loaded = free_space_estimates(later)
    assert loaded.calibrations == 0 and loaded.status_values()['calibrated']
    assert np.median(again) < 0.2 * np.median(before)


def test_the_correction_has_to_be_subtracted():
    """A correction added instead of removed (the deliberate mistake) doubles the free-space error: the test above
    would catch it."""
    scenario = mujoco_scene(True)
    after, controller = free_space_estimates(scenario)
    wrong = mujoco_scene(False)
    flipped = controller.calibration_result
    flipped = JointResidual(JOINTS, -flipped.offset, -flipped.viscous, -flipped.coulomb, -flipped.armature,
                            flipped.smoothing_speed)
    mistaken = wrong.make_controller()
    mistaken.config.estimator.residual = flipped
    doubled, _ = free_space_estimates(wrong, mistaken)
    before, _ = free_space_estimates(mujoco_scene(False))
    assert np.median(doubled) > 1.5 * np.median(before) > 10 * np.median(after)


def test_the_excitation_starts_and_ends_at_rest_and_its_derivatives_are_right():
    excitation = Excitation(0.01, 4.0, 1.0, 3)
    for s in (0.0, 4.0, -1.0, 5.0):
        assert excitation.offset(s) == ((0.0,) * 3,) * 3
    h = 1e-6
    for s in np.linspace(0.01, 3.99, 97):
        before, here, after = (np.array(excitation.offset(x)) for x in (s - h, s, s + h))
        np.testing.assert_allclose((after[0] - before[0]) / (2 * h), here[1], atol=1e-7)
        np.testing.assert_allclose((after[1] - before[1]) / (2 * h), here[2], atol=1e-5)
        assert np.abs(here[0]).max() <= 0.01
    near_end = np.array(excitation.offset(4.0 - 1e-3))
    assert np.abs(near_end).max() < 1e-3  # the window brings position, velocity and acceleration back to 0
    assert Excitation(0.01, 4.0, 1.0, 2).offset(1.3)[0][2] == 0.0  # planar: no z


@pytest.mark.parametrize('text, reason', [('joint_names: [a, b]\n', 'missing'), ('[1, 2', 'not valid YAML'),
                                          ('- 1\n', 'mapping')])
def test_a_bad_file_is_refused_with_its_reason(tmp_path, text, reason):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=reason):
        JointResidual.load(path)


def test_a_file_for_other_joints_is_refused_at_start(tmp_path):
    path = tmp_path / 'other.yaml'
    JointResidual(('a', 'b'), [0, 0], [0, 0], [0, 0], [0, 0], 0.01).save(path)
    with pytest.raises(ConfigurationError, match='calibrate again'):
        mujoco_scene(False, path).make_controller()


def test_a_calibration_is_refused_while_pressing_and_cancelled_by_a_contact():
    scenario = load_scenario(CONFIG / 'case1_hogan.yaml')
    scenario.controller.update({'force_control.autostart': True, 'force_control.target': [10.0, 0.0, 0.0]})
    controller = scenario.make_controller()
    with pytest.raises(ForceControlError, match='needs free space'):
        controller.start_calibration()
    controller.stop_force_control()
    controller.force_loop.reset()
    controller._update_shaping()
    assert 'calibrating the estimate' in controller.start_calibration()
    with pytest.raises(ForceControlError, match='already running'):
        controller.start_calibration()
    reference = controller.make_reference('', (0.8, 0.75, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3)
    controller.update(0, (0.0022, 1.5019), (0.0, 0.0), reference, (5.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert 'cancelled' in controller.status_values()['calibration'] and not controller.status_values()['calibrating']
