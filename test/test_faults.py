"""Fault tolerance through the ROS graph: real nodes, real executors, a fault injector in the loop.

The ``fault_injector`` node sits between the simulator and the controller (the controller's /joint_states or
/wall/wrench is remapped onto the injector's output; no node's code changes). Lockstep keeps every run
deterministic: a step whose state the injector withholds is answered by its zero-order hold (the command applied
last), so 'delay d' means the command of step k comes from the state of step k - d.

Figures (printed per fault; run with -s to see them): tracking error, peak contact force, largest torque, steps to
the safe state or to the fallback.
"""

import math

import numpy as np
import pytest
from conftest import CONFIG, DEADLINE_S
from diagnostic_msgs.msg import DiagnosticStatus
from fault_graphs import (
    SCENARIOS,
    DiagnosticsListener,
    assert_safe_commands,
    fault_graph,
    figures,
    offline,
    report,
    run_series,
)
from rclpy.node import Node
from std_srvs.srv import SetBool, Trigger

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.faults import FaultConfig, FaultInjector, StateSample
from fc_impedance.core.stamps import step_stamp_ns
from fc_impedance.tools.bringup import GraphError
from fc_sim.core.scenario import load_scenario

pytestmark = pytest.mark.ros

FAULTS = {
    'drop 10 %': {'drop_rate': 0.1, 'seed': 1},
    'delay 1 period': {'delay_steps': 1},
    'noise 1 mrad': {'noise_std': 1e-3, 'seed': 1},
}


@pytest.fixture(scope='module')
def fault_free():
    """Each mode's run without faults (the reference for the figures)."""
    return {mode: run_series(mode)[0] for mode in SCENARIOS}




# ---- the loop under dropped, delayed and noisy joint states ---------------------------------------------------

@pytest.mark.parametrize('fault', list(FAULTS))
@pytest.mark.parametrize('mode', list(SCENARIOS))
def test_the_loop_stays_stable_under_dropped_delayed_and_noisy_states(fault_free, mode, fault):
    series, graph = run_series(mode, state_faults=FAULTS[fault])
    controller, counts = graph.controller, graph.injector().injector.counts
    clean = figures(fault_free[mode])
    faulty = figures(series)
    report(f'{mode}, {fault}', {**faulty, 'fault_free': clean, 'skipped_steps': controller.core.skipped_steps,
                                'max_state_age_ms': controller.core.max_age_ns / 1e6, 'held_steps': counts['holds']})
    assert graph.simulator.finished and not controller.core.fault and controller.core.safe_steps == 0
    assert_safe_commands(series)
    # Bounded tracking: in free space at most 1 mm (max) and 0.5 mm (rms) worse than without the fault.
    assert faulty['max_free_space_error_mm'] < clean['max_free_space_error_mm'] + 1.0
    assert faulty['free_space_rms_error_mm'] < clean['free_space_rms_error_mm'] + 0.5
    assert faulty['peak_contact_force_n'] == pytest.approx(clean['peak_contact_force_n'], rel=0.06)
    if fault.startswith('drop'):
        assert controller.core.skipped_steps == counts['dropped'] > 200  # each drop: one step on the held command
    if fault.startswith('delay'):
        assert controller.core.max_age_ns == 1_000_000 and controller.core.tolerated_delay_steps == 1
        if mode == 'force_cancel':  # one period of delay still matches the paper (157.7 N; test_sampling.py)
            assert faulty['peak_contact_force_n'] == pytest.approx(157.7, abs=0.1)


def test_duplicated_reordered_and_corrupted_states_are_refused_and_the_loop_goes_on(fault_free):
    faults = {'duplicate_rate': 0.05, 'reorder_rate': 0.03, 'corrupt_rate': 0.05, 'seed': 4, 'start_s': 0.05}
    series, graph = run_series('force_cancel', state_faults=faults)
    controller, node = graph.controller, graph.injector()
    counts, kinds = node.injector.counts, node.injector.corrupted_kinds
    report('force_cancel, duplicates 5 % + reorders 3 % + corruptions 5 %',
           {**figures(series), 'rejections': controller.core.rejections, 'injected': kinds,
            'ignored_duplicates': controller.core.ignored_duplicates})
    assert graph.simulator.finished and controller.core.safe_steps == 0
    assert_safe_commands(series)
    assert controller.core.ignored_duplicates == counts['duplicated'] > 50
    assert controller.core.rejections['stamp_back'] == counts['reordered'] + kinds.get('stamp_back', 0)
    # The 'names' corruption puts an unknown joint in place of the second: a partial state of our joints.
    for kind, refused in (('names', 'partial'), ('length', 'length'), ('stamp_jump', 'stamp_jump')):
        assert controller.core.rejections[refused] == kinds.get(kind, 0) > 0, kind
    assert controller.core.rejections['non_finite'] == kinds.get('nan', 0) + kinds.get('inf', 0) > 0
    assert controller.core.rejected_states == sum(controller.core.rejections.values())
    assert figures(series)['peak_contact_force_n'] == pytest.approx(
        figures(fault_free['force_cancel'])['peak_contact_force_n'], rel=0.02)


# ---- latency beyond what the gains tolerate -------------------------------------------------------------------

@pytest.mark.parametrize('delay', [2, 5])
def test_latency_beyond_the_tolerated_delay_diverges_unchecked_and_goes_to_the_safe_state_checked(delay):
    with fault_graph('force_cancel', 1.0, state_faults={'delay_steps': delay},
                     controller={'latency.check': False}) as graph:
        with pytest.raises(GraphError, match='diverged'):
            graph.run(timeout_sec=120)
        diverged_at = graph.simulator.k
    listener = DiagnosticsListener()
    with fault_graph('force_cancel', 1.0, state_faults={'delay_steps': delay}) as graph:
        listener.attach(graph)
        graph.run(timeout_sec=120)
        series = graph.time_series()
        controller = graph.controller
        since_step = round(controller.core.fault_since_ns / 1e6)
        # The first state the controller sees is step 0, at step `delay`; the mean age of the last 20 states passes
        # the bound (1.5 ms) at the n-th state with n * delay / 20 > 1.5: the safe state from there on.
        assert graph.spin_until(lambda: listener.level('impedance_controller') == DiagnosticStatus.ERROR, 5.0)
        message = listener.message('impedance_controller')
    report(f'force_cancel, delay {delay} periods', {
        'check off: diverged at step': diverged_at, 'check on: safe state from state step': since_step,
        'at loop step': since_step + delay, 'safe_steps': controller.core.safe_steps,
        'max |tau|': [round(v, 2) for v in np.abs(series.torque).max(axis=0)],
        'max |dq| rad/s': round(float(np.abs(series.dq).max()), 3), 'reason': controller.core.fault})
    assert diverged_at < 300  # two periods of delay diverge within 0.2 s (test_sampling.py)
    assert graph.simulator.finished and since_step == math.floor(30 / delay)
    assert controller.core.safe_steps == controller.core.steps - since_step
    assert 'over the last 20 states, beyond 1.5 ms (sustained delay' in controller.core.fault
    assert f'the last {delay} ms); the gains tolerate 1 period(s) (1 ms) at 1000 Hz' in controller.core.fault
    assert 'safe state (hold)' in message and f'the last {delay} ms' in message
    assert_safe_commands(series)
    # The window lets the first delay-periods of the start-up transient through (faster than fault-free: up to about
    # 6 rad/s with 2 periods), then the hold (gravity and joint damping) brings the arm to rest: nothing runs away.
    assert np.abs(series.dq).max() < 10.0  # the simulator's runaway limit (max_joint_speed) was never reached
    assert np.abs(series.dq[-200:]).max() < 0.5


def test_a_latency_fault_is_latched_until_reset_or_recovers_after_young_states():
    faults = {'delay_steps': 3, 'start_s': 0.3, 'end_s': 0.4}
    with fault_graph('force_cancel', 1.2, state_faults=faults) as graph:
        node = Node('test_reset_fault', context=graph.context)
        graph.add_node(node)
        reset = node.create_client(Trigger, '/impedance_controller/reset_fault')
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.k >= 600, DEADLINE_S)
        controller = graph.controller
        # 3 periods from 0.3 s: the 11th late state (stamped 0.310 s) brings the mean of 20 beyond 1.5 ms.
        assert controller.core.fault and controller.core.fault_since_ns == 310_000_000  # latched after the delay ended
        assert reset.wait_for_service(timeout_sec=DEADLINE_S)
        future = reset.call_async(Trigger.Request())
        assert graph.spin_until(future.done, DEADLINE_S) and future.result().success
        assert 'latency safe state' in future.result().message
        graph.run(timeout_sec=120)
        series = graph.time_series()
        latched = (controller.core.latency_faults, controller.core.fault)
    with fault_graph('force_cancel', 1.2, state_faults=faults, controller={'latency.recover_steps': 50}) as graph:
        graph.run(timeout_sec=120)
        recovered = graph.time_series()
        controller = graph.controller
        steps_in_safe_state = controller.core.safe_steps
        assert controller.core.latency_faults == 1 and not controller.core.fault
    tail = series.t > 1.0
    report('force_cancel, delay 3 periods from 0.3 to 0.4 s', {
        'latched: error at the end (mm)': round(float(series.tracking_error[-1]) * 1e3, 3),
        'recover_steps 50: safe steps': steps_in_safe_state,
        'recover_steps 50: error at the end (mm)': round(float(recovered.tracking_error[-1]) * 1e3, 3)})
    assert latched == (1, '')
    # The safe state begins at the state stamped 0.310 s (the window's mean passes the bound there) and covers the
    # late states to 0.396 s (87; the last three went stale when the delay ended), then 49 young ones; the 50th is
    # answered by the law again.
    assert steps_in_safe_state == 87 + 49
    for run in (series, recovered):  # back on the reference once control resumed
        assert_safe_commands(run)
        assert run.tracking_error[tail].max() < 5e-3


# ---- the force sensor fails during contact in hogan mode ------------------------------------------------------

@pytest.mark.parametrize('failure', ['wrench lost', 'wrench NaN'])
def test_wrench_failure_in_contact_falls_back_to_force_cancel(fault_free, failure):
    """The fallback comes at the step whose wrench failed, whatever the machine's speed: a lost wrench is noticed
    after wrench.timeout_s of wall time, which the fault graph sets long (1 s) so that it never runs out on a wrench
    that is merely late; which step falls back is then decided by the injector's sim-time onset alone."""
    onset = 1.6  # in contact since 1.35 s
    faults = ({'drop_rate': 1.0, 'start_s': onset} if failure == 'wrench lost'
              else {'corrupt_rate': 1.0, 'corruptions': ['nan'], 'start_s': onset})
    series, graph = run_series('hogan', wrench_faults=faults)
    controller = graph.controller
    fallback_step = round(controller.core.wrench_fallback_since_ns / 1e6)
    force_cancel, hogan = fault_free['force_cancel'], fault_free['hogan']
    after = series.t >= onset
    peak, peak_fc = series.wrench[after, 0].max(), force_cancel.wrench[after, 0].max()
    pressed = after & (force_cancel.wrench[:, 0] > 20.0)
    deviation = np.abs(series.wrench[pressed, 0] - force_cancel.wrench[pressed, 0]) / force_cancel.wrench[pressed, 0]
    report(f'hogan, {failure} at {onset} s', {
        'first step without a valid wrench': round(onset * 1000), 'fallback at step': fallback_step,
        'steps after detection': fallback_step - round(onset * 1000), 'peak force after (N)': round(float(peak), 2),
        'force_cancel run (N)': round(float(peak_fc), 2), 'hogan run (N)': round(float(hogan.wrench[:, 0].max()), 2),
        'max relative deviation from the force_cancel run': float(deviation.max()),
        'reason': controller.core.wrench_fallback_reason})
    assert graph.simulator.finished and controller.core.wrench_fallback and controller.core.wrench_fallbacks == 1
    assert fallback_step == round(onset * 1000)  # the very step whose wrench failed: within one period
    assert controller.core.wrench_fallback_steps == len(series.t) + 1 - fallback_step  # and every step after
    assert abs(peak - peak_fc) <= 0.2 * peak_fc and deviation.max() < 0.2
    assert_safe_commands(series)
    expected = (f'no wrench for t = {onset:.6f} s within 1 s' if failure == 'wrench lost'
                else f'at t = {onset:.6f} s')
    reason = controller.core.wrench_fallback_reason
    assert expected in reason and controller.health()[0] == DiagnosticStatus.WARN, reason
    assert failure == 'wrench lost' or reason.startswith('non-finite wrench [nan'), reason


def test_hogan_returns_from_the_fallback_when_configured_and_the_sensor_recovers(fault_free):
    series, graph = run_series('hogan', wrench_faults={'drop_rate': 1.0, 'start_s': 1.6, 'end_s': 1.9},
                               controller={'wrench.recover': True})
    controller = graph.controller
    assert graph.simulator.finished and not controller.core.wrench_fallback and controller.core.wrench_fallbacks == 1
    # 1.6 s to 1.9 s: the step of 1.9 s too, as its wrench (the first one back) arrives after its state.
    assert controller.core.wrench_fallback_steps == 301
    late = series.t > 2.2
    hogan = fault_free['hogan']
    assert np.abs(series.wrench[late, 0] - hogan.wrench[late, 0]).max() < 0.05 * hogan.wrench[:, 0].max()


# ---- stale states ---------------------------------------------------------------------------------------------

def test_stale_states_stop_commanding_and_the_loop_resumes_cleanly():
    """Pausing the simulator starves the controller: stale after state_timeout_s; resumed without a jump: the run is
    the offline one to the last bit (the torques depend on the adaptive weights: they were not disturbed)."""
    with fault_graph('adaptive', 0.6, controller={'state_timeout_s': 0.15}) as graph:
        node = Node('test_pause', context=graph.context)
        graph.add_node(node)
        pause = node.create_client(SetBool, '/simulator/pause')
        assert graph.wait_matched() and pause.wait_for_service(timeout_sec=DEADLINE_S)
        assert graph.spin_until(lambda: graph.simulator.k >= 300, DEADLINE_S)
        future = pause.call_async(SetBool.Request(data=True))
        assert graph.spin_until(future.done, DEADLINE_S)
        controller = graph.controller
        assert graph.spin_until(lambda: controller.core.stale, DEADLINE_S)
        level, message, _ = controller.health()
        assert level == DiagnosticStatus.WARN and message.startswith('stale: no valid joint state')
        steps = controller.core.steps
        future = pause.call_async(SetBool.Request(data=False))
        assert graph.spin_until(future.done, DEADLINE_S)
        graph.run(timeout_sec=120)
        series = graph.time_series()
        assert not controller.core.stale and controller.core.stale_episodes == 1 and controller.core.steps > steps
    np.testing.assert_array_equal(series.torque, offline('case2_adaptive', 0.6).torque)  # the weights as well


# ---- singularities --------------------------------------------------------------------------------------------

def _singular_cases():
    arm = TwoLinkArm()
    stretched = (1.5 / math.sqrt(2), 1.5 / math.sqrt(2))  # q = [pi/4, 0]: the arm straight, det J = 0
    inward = (1.48 / math.sqrt(2), 1.48 / math.sqrt(2))
    radius = 1.5 - math.hypot(0.75, 0.75)  # a circle that touches the edge of the workspace
    phase = 3 * math.pi / 4 - 0.5          # ... 0.8 s after the start
    start = (0.75 + radius * math.sin(phase), 0.75 - radius * math.cos(phase))
    return {
        'singular start, held': ([math.pi / 4, 0.0], {'kind': 'fixed_point', 'center': list(stretched)}, {}),
        'singular start, leaving it': ([math.pi / 4, 0.0], {'kind': 'fixed_point', 'center': list(inward)},
                                       {'singularity.threshold': 0.2, 'singularity.max_damping': 0.2}),
        'path through the singularity': ([float(v) for v in arm.inverse_kinematics(start)],
                                         {'kind': 'circle', 'center': [0.75, 0.75], 'radius': radius,
                                          'start_phase': phase}, {}),
    }


SINGULAR_CASES = _singular_cases()


@pytest.mark.parametrize('case', list(SINGULAR_CASES))
@pytest.mark.parametrize('mode', ['force_cancel', 'hogan'])
def test_singularities_give_no_nan_and_no_torque_beyond_the_limits(mode, case):
    q0, trajectory, singularity = SINGULAR_CASES[case]
    limits = [30.0, 15.0]
    series, graph = run_series(mode, 1.6, trajectory=trajectory, controller={'effort_limits': limits, **singularity},
                               simulator=[('initial_positions', q0), ('wall.point', [5.0, 0.0, 0.0])])
    controller = graph.controller
    sin_q2 = np.abs(np.sin(series.q[:, 1]))
    report(f'{mode}, {case}', {'min |sin q2|': float(sin_q2.min()), 'singular_steps': controller.core.singular_steps,
                               'max |tau|': [round(v, 2) for v in np.abs(series.torque).max(axis=0)],
                               'max |dq|': round(float(np.abs(series.dq).max()), 3),
                               'max error (mm)': round(float(series.tracking_error.max()) * 1e3, 3),
                               'within 1 mm from (s)': float(series.t[np.nonzero(series.tracking_error >= 1e-3)[0][-1]
                                                                       + 1]) if series.tracking_error.max() >= 1e-3
                               else 0.0})
    assert graph.simulator.finished
    assert_safe_commands(series, limits)
    assert controller.core.singular_steps > 0 and sin_q2.min() < 1e-3
    assert series.tracking_error[-100:].max() < 1e-3  # on target at the end


# ---- adaptive robustness over a long noisy run ----------------------------------------------------------------

def offline_noisy_adaptive(duration, noise_std, seed=1, **controller):
    """The offline loop (fc_sim.core.runner's sequence: the same ImpedanceController step) with the fault injector's
    position noise between plant and controller: what the graph computes with a noise-only injector, without the
    middleware. The graph's controller also answers the final state (t = duration), so the law advances once more
    here. Returns the weight-column norms at the end of every second, the final weights, the peak contact force and
    the laps (10 s each) with a contact."""
    scenario = load_scenario(CONFIG / 'case2_adaptive.yaml')
    scenario.simulator['duration_s'] = duration
    scenario.controller.update(controller)
    noise = FaultInjector(FaultConfig(noise_std=noise_std, seed=seed))
    core, trajectory, plant = scenario.make_controller(), scenario.pose_reference(), scenario.plant()
    period, steps, rate = scenario.control_period, scenario.steps, scenario.simulator['control_rate_hz']
    law = core.laws['adaptive']
    norms, peak, laps = [], 0.0, set()
    for k in range(steps + 1):
        q, dq = plant.joint_state()
        (measured,) = noise.push(StateSample(k, ('joint1', 'joint2'), q, dq)).emit
        reference = core.make_reference('', *trajectory.sample_message(k * period))
        command = core.update(step_stamp_ns(k, rate), measured.position, measured.velocity, reference)
        if k < steps:
            plant.step(command.efforts, period)
            force = plant.contact_wrench_scalars()[0]
            peak = max(peak, force)
            if force > 0.0:
                laps.add(k // 10_000)
        if k % 1000 == 999:
            norms.append(np.linalg.norm(law.weights, axis=0))
    return np.array(norms), law.weights, peak, len(laps)


#: 1 mrad of position noise and a faster adaptation (gamma 0.01, so that the drift shows within a minute).
NOISY_ADAPTATION = {'adaptive.gamma': 0.01, 'adaptive.robustness': 'sigma', 'adaptive.sigma': 1.0}


def test_the_sigma_modification_through_the_graph_is_the_offline_loop():
    """6 s through the graph (the first contact, the adaptation it drives) with a bound the weights pass there
    (40; the first contact lifts the column norm to about 57), so that the sigma leak acts in the run: the graph's
    weights are the offline loop's to 1e-9. The minute-long figures then come from the offline loop alone."""
    duration, settings = 6.0, {**NOISY_ADAPTATION, 'adaptive.weight_bound': 40.0}
    with fault_graph('adaptive', duration, state_faults={'noise_std': 1e-3, 'seed': 1}, controller=settings) as graph:
        graph.run(timeout_sec=120)
        series = graph.time_series()
        # The controller answers the final state (t = 6 s) too: its weights once it has.
        assert graph.spin_until(lambda: graph.controller.core.steps >= graph.simulator.k + 1, DEADLINE_S)
        weights = graph.controller.core.weights
    norms_on, weights_on, _, _ = offline_noisy_adaptive(duration, 1e-3, **settings)
    norms_off, _, _, _ = offline_noisy_adaptive(duration, 1e-3, **{**settings, 'adaptive.robustness': 'none'})
    report('adaptive through the graph, 6 s, bound 40', {
        'sigma: column norms every second': norms_on.max(axis=1).round(1).tolist(),
        'none: column norms every second': norms_off.max(axis=1).round(1).tolist()})
    np.testing.assert_allclose(weights, weights_on, rtol=0, atol=1e-9)  # graph == offline loop
    assert norms_off[-1].max() > 1.3 * 40.0 > norms_on[-1].max()  # the leak acted: the run tests the sigma path
    assert_safe_commands(series)


def test_adaptive_weights_stay_bounded_over_60_s_of_noise_and_repeated_contact():
    """60 s (six laps, six contacts) of the offline loop that the graph reproduces (the test above): the paper's
    law lets the weights drift; the sigma-modification keeps them near its bound."""
    duration, bound = 60.0, 100.0
    settings = {**NOISY_ADAPTATION, 'adaptive.weight_bound': bound}
    norms_on, _, peak_force_on, contacts = offline_noisy_adaptive(duration, 1e-3, **settings)
    norms_off, _, peak_force_off, _ = offline_noisy_adaptive(duration, 1e-3,
                                                             **{**settings, 'adaptive.robustness': 'none'})
    report('adaptive, 60 s, noise 1 mrad, gamma 0.01', {
        'contacts': contacts,
        'sigma: weight-column norms every 10 s': norms_on[9::10].round(1).tolist(),
        'none: weight-column norms every 10 s': norms_off[9::10].round(1).tolist(),
        'sigma: largest column norm': round(float(norms_on.max()), 1),
        'sigma: peak force (N)': round(peak_force_on, 1), 'none: peak force (N)': round(peak_force_off, 1)})
    assert contacts == 6
    # Bounded: the switching sigma leaks above the bound (fully at twice it): each contact lifts the norm about 17 %
    # over it, free space brings it back under.
    assert norms_on.max() < 1.25 * bound and norms_on[-1].max() <= bound
    assert norms_off[-1, 0] > 1.8 * bound and norms_off[-1, 0] > norms_off[-20, 0] + 20  # drifting, still growing
