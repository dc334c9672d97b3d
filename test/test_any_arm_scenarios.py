"""The scenarios through the generic (URDF, n-joint) path: the paper's three equal the closed form to 1e-9, and the
7-joint Panda's contact force equals what its target impedance predicts (eq. 9 / 13 generalised) within 3 %."""

import math

import numpy as np
import pytest
from conftest import CONFIG

from fc_impedance.analysis.contact_prediction import predict_peak_contact_force
from fc_impedance.analysis.metrics import compute_metrics
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario


@pytest.mark.parametrize('name', ['case1_hogan', 'case1_force_cancel', 'case2_adaptive'])
def test_papers_scenarios_through_the_urdf_path_equal_the_closed_form(name):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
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


@pytest.mark.parametrize('name', ['panda_wall_hogan', 'panda_wall_force_cancel'])
def test_panda_contact_force_matches_the_target_impedance_prediction(name):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    series = run_scenario(scenario)
    metrics = compute_metrics(series)
    predicted = predict_peak_contact_force(scenario)
    measured = metrics['peak_contact_force_n']
    print(f'{name}: measured {measured:.3f} N, predicted {predicted:.3f} N ({measured / predicted - 1:+.3%}), '
          f"free-space RMS error {metrics['free_space_rms_error_m'] * 1e3:.3f} mm")
    assert metrics['joint_count'] == 7
    assert metrics['peak_tangential_force_n'] < 1e-9  # smooth wall
    assert measured == pytest.approx(predicted, rel=0.03)
    limits = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    assert np.all(np.max(np.abs(series.torque), axis=0) < limits)  # the prediction holds only unsaturated


def test_panda_force_cancel_presses_harder_than_hogan_as_in_the_paper():
    """M (0.5 kg) below the apparent mass along the normal (about 1 kg): eq. 13 gives the larger force."""
    peaks = {mode: predict_peak_contact_force(load_scenario(CONFIG / f'panda_wall_{mode}.yaml'))
             for mode in ('hogan', 'force_cancel')}
    assert peaks['force_cancel'] > 1.5 * peaks['hogan']


def test_panda_adaptive_runs_without_a_model_and_stays_bounded():
    series = run_scenario(load_scenario(CONFIG / 'panda_wall_adaptive.yaml'))
    metrics = compute_metrics(series)
    print(f"panda_wall_adaptive: peak {metrics['peak_contact_force_n']:.2f} N, free-space RMS error "
          f"{metrics['free_space_rms_error_m'] * 1e3:.2f} mm, max |w| {metrics['max_abs_weight']:.1f}")
    assert np.all(np.isfinite(series.torque)) and metrics['contact_duration_s'] > 0.5
    assert metrics['free_space_rms_error_m'] < 0.05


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
