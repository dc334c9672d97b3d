"""The scenarios through the generic (URDF, n-joint) path: the paper's three equal the closed form to 1e-9, and the
7-joint Panda's runs follow what their target impedance predicts (eq. 9 / 13 generalised): contact force, free-space
error and the tool's orientation."""

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG

from fc_impedance.analysis.contact_prediction import predict_closed_loop, predict_peak_contact_force
from fc_impedance.analysis.metrics import compute_metrics
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario


@pytest.mark.parametrize('name', ['case1_hogan', 'case1_force_cancel', 'case2_adaptive'])
def test_papers_scenarios_through_the_urdf_path_equal_the_closed_form(name):
    """The first 4 s: free space, the impact (1.35 s), the contact and its peak, the release (3.6 s), free space."""
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    scenario.simulator['duration_s'] = 4.0
    closed_form = compute_metrics(run_scenario(scenario))
    scenario.controller['robot_description_file'] = 'urdf/two_link_arm.urdf'
    assert scenario.uses_urdf
    generic = compute_metrics(run_scenario(scenario))
    worst = 0.0
    for key, value in closed_form.items():
        if isinstance(value, float) and math.isfinite(value):
            worst = max(worst, abs(generic[key] - value) / max(abs(value), 1e-300))
        elif isinstance(value, list):
            np.testing.assert_allclose(generic[key], value, rtol=1e-9)
    print(f'{name}: peak {generic["peak_contact_force_n"]:.4f} N, largest relative metric difference {worst:.2e}')
    assert worst < 1e-9


#: The model-based Panda scenarios, each with the coupling of its force-cancel law ('' as in the file).
PANDA_MODEL_BASED = [('panda_wall_hogan', ''), ('panda_wall_force_cancel', ''),
                     ('panda_wall_force_cancel', 'decoupled'), ('panda_wall_position_hogan', ''),
                     ('panda_wall_position_force_cancel', '')]


def _panda_scenario(name, coupling=''):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    if coupling:
        scenario.controller['force_cancel.coupling'] = coupling
    return scenario


@pytest.mark.parametrize('name, coupling', PANDA_MODEL_BASED)
def test_panda_runs_follow_their_target_closed_loop(name, coupling):
    """Peak force, free-space RMS error and (pose task) largest orientation error of the run against the target
    closed loop integrated on its own (contact_prediction: eq. 9 / 13, the decoupled loop, the null-space posture).
    Measured: peaks within 0.01 %, free-space RMS within 1.7 % (position task, force-cancel; the others 0.5 %),
    orientation within 2e-4 rad; an 11 % error in the law's Λ moves the free-space RMS from 0.26 to 1.4 mm, a
    kinematic projector or a zeroed J' q' far more, so 3 % / 5 % bands catch them while leaving room for the 1 kHz
    sampling the prediction does not model."""
    scenario = _panda_scenario(name, coupling)
    series = run_scenario(scenario)
    metrics = compute_metrics(series)
    predicted = predict_closed_loop(scenario)
    measured = metrics['peak_contact_force_n']
    rms, predicted_rms = metrics['free_space_rms_error_m'], predicted.free_space_rms_error_m
    print(f'{name} {coupling}: measured {measured:.3f} N, predicted {predicted.peak_contact_force_n:.3f} N '
          f'({measured / predicted.peak_contact_force_n - 1:+.3%}); free-space RMS error {rms * 1e3:.4f} mm, '
          f'predicted {predicted_rms * 1e3:.4f} mm ({rms / predicted_rms - 1:+.2%})'
          + (f"; max orientation error {np.degrees(metrics['max_orientation_error_rad']):.4f} deg, predicted "
             f'{np.degrees(predicted.max_orientation_error_rad):.4f} deg' if series.orientation_error is not None
             else ''))
    assert metrics['joint_count'] == 7
    assert metrics['peak_tangential_force_n'] < 1e-9  # smooth wall
    assert measured == pytest.approx(predicted.peak_contact_force_n, rel=0.03)
    assert rms == pytest.approx(predicted_rms, rel=0.05)
    if scenario.controller['task'] == 'pose':
        assert metrics['max_orientation_error_rad'] == pytest.approx(predicted.max_orientation_error_rad,
                                                                     rel=0.01, abs=2e-4)
    else:
        assert series.orientation_error is None and 'max_orientation_error_rad' not in metrics
    limits = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    assert np.all(np.max(np.abs(series.torque), axis=0) < limits)  # the prediction holds only unsaturated


def test_the_orientation_error_is_the_tools_rotation_from_the_plants_model():
    """max_orientation_error_rad is the largest |log(R R_d^T)| of the tool, R from forward kinematics of the run's
    q (scipy's rotation vector, not the runner's log3); it survives the npz round trip. Hogan's loop does not turn
    the tool (eq. 9 has no moment from a pure force); force-cancel's does, through M Λ^-1 (docs/task_space.md)."""
    from scipy.spatial.transform import Rotation

    from fc_impedance.core.timeseries import TimeSeries

    tilts = {}
    for mode in ('hogan', 'force_cancel'):
        scenario = load_scenario(CONFIG / f'panda_wall_{mode}.yaml')
        series = run_scenario(scenario)
        robot, held = scenario.plant_model(), scenario.pose_reference().sample_pose(0.0).rotation
        angles = [np.linalg.norm(Rotation.from_matrix(robot.tool_pose(q)[1] @ held.T).as_rotvec()) for q in series.q]
        metrics = compute_metrics(series)
        assert metrics['max_orientation_error_rad'] == pytest.approx(max(angles), rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(np.linalg.norm(series.orientation_error, axis=1), angles, rtol=0, atol=1e-12)
        path = Path(tempfile.mkdtemp()) / 'series.npz'
        series.save_npz(path)
        loaded = TimeSeries.load_npz(path)
        np.testing.assert_array_equal(loaded.orientation_error, series.orientation_error)
        assert compute_metrics(loaded) == metrics
        tilts[mode] = np.degrees(metrics['max_orientation_error_rad'])
    print(f"largest tilt: Hogan {tilts['hogan']:.4f} deg, force-cancel {tilts['force_cancel']:.3f} deg")
    assert tilts['hogan'] < 0.05 and 9.5 < tilts['force_cancel'] < 10.5  # measured 0.0065 and 10.08
    # The derivation of docs/task_space.md: at the (slow) peak, eq. (13)'s rotation rows at rest give
    # K_r e_r = -M_r (Λ^-1 [F; 0])_r, with Λ^-1 here from ABA's response to unit wrenches.
    from test_task_math import inverse_task_inertia_from_aba, jacobian_from_poses
    peak = int(np.argmax(series.normal_force))
    q = series.q[peak]
    mobility = inverse_task_inertia_from_aba(robot, q, jacobian_from_poses(robot, q))
    impedance = scenario.law().impedance
    compliance = np.diag(impedance.inertia)[3:] / np.diag(impedance.stiffness)[3:]  # M_r / K_r
    at_rest = -compliance * (mobility[3:, :3] @ series.wrench[peak])
    print(f'at the peak: tilt {np.degrees(series.orientation_error[peak]).round(3)} deg, eq. 13 at rest '
          f'{np.degrees(at_rest).round(3)} deg')
    np.testing.assert_allclose(series.orientation_error[peak], at_rest, rtol=0, atol=0.01 * np.linalg.norm(at_rest))


def test_decoupled_force_cancel_keeps_the_tool_upright_in_contact():
    """The block-diagonal Λ in the feedback: the tool turns less than 1 degree while it touches the wall (10.1
    full), the contact force stays what eq. (13)'s statics give (within 3.1 % of the full law's peak), and the
    price is in free space: coupled error modes, the slowest 8 rad/s with damping ratio 0.26 at the start posture
    (every mode of the full law has 0.95 or more), a free-space RMS error 2.3 times the full law's."""
    runs = {}
    for coupling in ('full', 'decoupled'):
        series = run_scenario(_panda_scenario('panda_wall_force_cancel', coupling))
        contact = series.normal_force > 0.0
        tilt = np.linalg.norm(series.orientation_error, axis=1)
        runs[coupling] = (compute_metrics(series), np.degrees(tilt[contact].max()),
                          np.degrees(tilt[int(np.argmax(series.normal_force))]))
    (full, full_contact, full_peak), (decoupled, contact_tilt, peak_tilt) = runs['full'], runs['decoupled']
    print(f'tilt in contact: full {full_contact:.3f} deg (at the peak {full_peak:.3f}), decoupled {contact_tilt:.3f} '
          f'deg (at the peak {peak_tilt:.4f}); peak {full["peak_contact_force_n"]:.3f} -> '
          f'{decoupled["peak_contact_force_n"]:.3f} N; free-space RMS {full["free_space_rms_error_m"] * 1e3:.3f} -> '
          f'{decoupled["free_space_rms_error_m"] * 1e3:.3f} mm')
    assert full_contact > 9.5 and contact_tilt < 1.0 and peak_tilt < 0.1  # measured 10.08, 0.68, 0.018
    assert decoupled['peak_contact_force_n'] == pytest.approx(full['peak_contact_force_n'], rel=0.04)
    assert 1.5 < decoupled['free_space_rms_error_m'] / full['free_space_rms_error_m'] < 3.5  # measured 2.31


def test_panda_force_cancel_presses_harder_than_hogan_as_in_the_paper():
    """M (0.5 kg) below the apparent mass along the normal (about 1 kg): eq. 13 gives the larger force."""
    peaks = {mode: predict_peak_contact_force(load_scenario(CONFIG / f'panda_wall_{mode}.yaml'))
             for mode in ('hogan', 'force_cancel')}
    assert peaks['force_cancel'] > 1.5 * peaks['hogan']


def test_panda_adaptive_runs_without_a_model_and_stays_bounded():
    """The model-free law has no target closed loop to predict its free-space error (it is h - ĥ, the
    approximation error), so its band is the value measured once, 1.08 mm, within 10 % (with the URDF's gravity as
    feedforward and the contact gate): the law uses neither Λ nor J' q', and a change of its gains, basis or gate must
    move this band with it."""
    series = run_scenario(load_scenario(CONFIG / 'panda_wall_adaptive.yaml'))
    metrics = compute_metrics(series)
    print(f"panda_wall_adaptive: peak {metrics['peak_contact_force_n']:.2f} N, free-space RMS error "
          f"{metrics['free_space_rms_error_m'] * 1e3:.2f} mm, max |w| {metrics['max_abs_weight']:.1f}, largest "
          f"orientation error {np.degrees(metrics['max_orientation_error_rad']):.2f} deg")
    assert np.all(np.isfinite(series.torque)) and metrics['contact_duration_s'] > 0.5
    assert metrics['free_space_rms_error_m'] == pytest.approx(0.00108, rel=0.10)


@pytest.mark.parametrize('engine', ['builtin', 'mujoco'])
def test_one_rk4_step_per_period_is_converged_for_the_panda(engine):
    """The Panda scenarios integrate one RK4 step per period (their wall's mode: omega h = 0.23); four times finer
    moves the adaptive run's peak (the most sensitive) by about 3e-6, far inside the 0.1 % the plant is held to."""
    scenario = load_scenario(CONFIG / 'panda_wall_adaptive.yaml')
    assert scenario.simulator['physics_substeps'] == 1
    peak = compute_metrics(run_scenario(scenario, engine=engine))['peak_contact_force_n']
    finer = compute_metrics(run_scenario(scenario, engine=engine, substeps=4))['peak_contact_force_n']
    print(f'{engine}: peak {peak:.6f} N, 4 substeps {finer:.6f} N ({abs(peak / finer - 1):.2e})')
    assert abs(peak / finer - 1) < 1e-4


@pytest.mark.ros
def test_the_panda_through_the_ros_graph_equals_the_offline_runner():
    """simulator, trajectory and impedance_controller for 7 joints (URDF model, pose task, 3-D reference and wrench
    messages) in lockstep: the run equals the offline runner's (the first 0.3 s: the start and free space)."""
    from fc_impedance.tools.bringup import Graph
    duration = 0.3
    with Graph(CONFIG / 'panda_wall_hogan.yaml', duration=duration) as graph:
        graph.run(timeout_sec=300)
        through_graph = graph.time_series()
        status = graph.controller.status_values()
    scenario = load_scenario(CONFIG / 'panda_wall_hogan.yaml')
    scenario.simulator['duration_s'] = duration
    offline = run_scenario(scenario)
    print(f'panda through the graph: {len(through_graph.t)} steps, largest torque difference '
          f'{np.abs(through_graph.torque - offline.torque).max():.2e} N m')
    assert status['steps'] == len(offline.t) and status['effort_limits'] == [87.0] * 4 + [12.0] * 3
    np.testing.assert_allclose(through_graph.q, offline.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(through_graph.torque, offline.torque, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(through_graph.x, offline.x, rtol=0, atol=1e-12)


@pytest.mark.ros
def test_the_pandas_sensorless_estimate_through_the_graph_is_the_offline_one():
    """~/wrench_estimate for a URDF arm (force-cancel, no sensor): a WrenchStamped in base_frame whose force equals
    the offline WrenchEstimator's on the same run, and the wall force at its peak within 1 %."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node

    from fc_impedance.core.wrench_estimate import WrenchEstimator
    from fc_impedance.nodes.controller_node import ESTIMATE_QOS
    from fc_impedance.nodes.wire import WrenchCodec
    from fc_impedance.tools.bringup import Graph

    duration = 2.6  # past the peak (t = 2.5 s)
    estimates = {}

    def on_estimate(msg):
        ns, frame, values = WrenchCodec.read_message(msg)
        estimates[ns] = (frame, values)
    with Graph(CONFIG / 'panda_wall_force_cancel.yaml', duration=duration) as graph:
        node = Node('test_estimate', context=graph.context)
        subscription = node.create_subscription(WrenchStamped, '/impedance_controller/wrench_estimate',
                                                on_estimate, ESTIMATE_QOS)
        graph.add_node(node)
        assert graph.spin_until(lambda: subscription.get_publisher_count() >= 1, 30.0)
        graph.run(timeout_sec=300)
        series = graph.time_series()
    scenario = load_scenario(CONFIG / 'panda_wall_force_cancel.yaml')
    law, reference = scenario.law(), scenario.pose_reference()
    estimator = WrenchEstimator(scenario.controller_model(), law.task, law.impedance, scenario.control_period)
    offline = {round(t * 1e9): estimator.update(t, series.q[k], series.dq[k], reference.sample_pose(t))
               for k, t in enumerate(series.t)}
    assert {frame for frame, _ in estimates.values()} == {'panda_link0'}
    settled = [ns for ns in sorted(estimates) if ns >= min(estimates) + 200_000_000]  # the filter's start is over
    assert len(settled) > 0.8 * len(series.t)
    worst = max(np.abs(np.array(estimates[ns][1]) - offline[ns]).max() for ns in settled)
    peak = int(np.argmax(series.wrench[:, 0]))
    at_peak = estimates[round(series.t[peak] * 1e9)][1][0]
    print(f'panda estimate through the graph: {len(estimates)} messages, largest difference to offline '
          f'{worst:.2e} N; at the peak {at_peak:.3f} N against {series.wrench[peak, 0]:.3f} N')
    assert worst < 1e-6
    assert at_peak == pytest.approx(series.wrench[peak, 0], rel=0.01)


@pytest.mark.parametrize('task, value, message', [
    ('pose', 'diagonal', r'parameter force_cancel.coupling must be one of full, decoupled'),
    ('position', 'decoupled', r"force_cancel.coupling decoupled separates the translation and rotation rows of the "
                              r"task-space inertia; task 'position' has no rotation rows"),
])
def test_a_coupling_the_task_cannot_have_is_refused_at_load(tmp_path, task, value, message):
    """Bad input: a coupling that is not one of the choices, or 'decoupled' for a task without rotation rows."""
    import yaml

    from fc_impedance.core.errors import ConfigurationError

    name = 'panda_wall_force_cancel' if task == 'pose' else 'panda_wall_position_force_cancel'
    document = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    document['impedance_controller']['ros__parameters']['force_cancel'] = {'coupling': value}
    path = tmp_path / 'coupling.yaml'
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ConfigurationError, match=message) as caught:
        load_scenario(path)
    assert '\n' not in str(caught.value)


@pytest.mark.ros
def test_an_offset_contacts_moment_reaches_hogans_law_through_the_graph(tmp_path):
    """With a contact_offset the simulator publishes the force's moment about the tool origin on /wall/wrench and
    Hogan's law reads it: the run through the graph equals the offline runner's, contact included (2 s: the tool
    touches the wall at 1.48 s). A simulator that publishes the force alone fails this by 5.5 N m."""
    import yaml

    from fc_impedance.tools.bringup import Graph

    duration = 2.0
    document = yaml.safe_load((CONFIG / 'panda_wall_hogan.yaml').read_text())
    document['simulator']['ros__parameters']['contact_offset'] = [0.0, 0.04, 0.03]
    path = tmp_path / 'panda_wall_hogan_offset.yaml'
    path.write_text(yaml.safe_dump(document))
    with Graph(path, duration=duration) as graph:
        graph.run(timeout_sec=600)
        through_graph = graph.time_series()
    scenario = load_scenario(path)
    scenario.simulator['duration_s'] = duration
    offline = run_scenario(scenario)
    touching = offline.normal_force > 0.0
    print(f'offset contact through the graph: {touching.sum()} samples in contact, largest torque difference '
          f'{np.abs(through_graph.torque - offline.torque).max():.2e} N m')
    assert touching.sum() > 300
    np.testing.assert_allclose(through_graph.torque, offline.torque, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(through_graph.wrench, offline.wrench, rtol=1e-9, atol=1e-9)
