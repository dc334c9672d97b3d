"""ImpedanceController without ROS: the step, and every decision of its supervisor, driven by hand.

Time is handed to the core (stamps, the clock's reading, a wall time for timeouts), so each rule is checked here with
exact numbers; the graph tests keep what only a graph shows.
"""

import math
import random

import numpy as np
import pytest

from fc_impedance.core.builders import law_from_parameters, model_from_parameters
from fc_impedance.core.controller import ERROR, OK, WARN, ImpedanceController
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import CONTROLLER_SPECS, resolve_parameters
from fc_impedance.core.reference import PoseSample
from fc_impedance.core.supervision import RESEND_AFTER_S

MS = 1_000_000
Q0, DQ0 = (0.0022, 1.5019), (0.0, 0.0)
#: The reference at the paper's start, in the plane z = 0 (position, quaternion, velocity, acceleration).
REFERENCE = ((0.8, 0.8, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def params(**values):
    return resolve_parameters(CONTROLLER_SPECS, {key.replace('__', '.'): value for key, value in values.items()},
                              'impedance_controller')


def controller(log=None, **values):
    values.setdefault('mode', 'force_cancel')
    resolved = params(**values)
    return ImpedanceController(resolved, model_from_parameters(resolved), sim_time=True,
                               log=log if log is not None else (lambda level, text: None))


def step(core, k, q=Q0, dq=DQ0, clock=None, wall=0.0, wrench=None, reference=REFERENCE):
    """The messages of step k in the graph's order: reference, (wrench), state; the command or None."""
    core.on_reference(k * MS, '', *reference, wall)
    if wrench is not None:
        core.on_wrench(k * MS, '', wrench, wall)
    return core.on_state(k * MS, q, dq, k * MS if clock is None else clock, wall)


def sample():
    return PoseSample(*(REFERENCE[i] for i in (0, 2, 3)))


# ---- the step ---------------------------------------------------------------------------------------------------

def test_each_stamp_is_answered_with_the_laws_limited_torque():
    core = controller(effort_limits=[5.0, 100.0])
    law = law_from_parameters(core.params, core.model)
    command = step(core, 0)
    expected = law.torque(0.0, Q0, DQ0, sample())
    assert command.kind == 'control' and command.ns == 0 and command.mode == 'force_cancel'
    assert command.efforts == (min(max(expected[0], -5.0), 5.0), expected[1]) and core.limiter.saturated
    assert core.steps == 1 and command.estimate is None


def test_update_is_the_three_messages_of_a_step():
    first, second = controller(mode='adaptive'), controller(mode='adaptive')
    for k in range(5):
        q = (0.0022 + 1e-3 * k, 1.5019 - 2e-3 * k)
        by_messages = step(first, k, q)
        direct = second.update(k * MS, q, DQ0, second.make_reference('', *REFERENCE))
        assert by_messages.efforts == direct.efforts
    np.testing.assert_array_equal(first.weights, second.weights)


def follow_the_wrench_subscription(core) -> None:
    """What the node does after a parameter change: (un)subscribe the wrench as the mode asks."""
    if core.wants_wrench and not core.status_values()['wrench_subscription']:
        core.wrench_stream_started()
    elif not core.wants_wrench and core.status_values()['wrench_subscription']:
        core.wrench_stream_stopped()


@pytest.mark.parametrize('mode', ['hogan', 'force_cancel', 'adaptive'])
def test_update_decides_as_the_messages_do_over_random_runs(mode):
    """update takes a short way while nothing is pending or latched. Over random runs with gaps, repeats, stamps
    that go back or leave the grid, missing and non-finite wrenches, ticks past the timeouts, mode switches and
    fault resets, it answers and counts exactly as the three messages of each step do."""
    rng = random.Random(mode)
    settings = {'mode': mode, 'wrench__recover': True, 'wrench__timeout_s': 0.05, 'state_timeout_s': 0.5}
    by_messages, direct = controller(**settings), controller(**settings)
    k, wall, answers = 1, 0.0, 0
    for _ in range(600):
        event = rng.random()
        k = max(1, k - rng.randint(1, 3)) if event < 0.04 else k if event < 0.08 else \
            k + rng.randint(2, 4) if event < 0.14 else k + 1
        ns = k * MS + (rng.randint(1, 999) if rng.random() < 0.02 else 0)  # now and then off the grid
        wall += rng.choice((0.001, 0.001, 0.001, 0.03, 0.7))
        q = (0.0022 + 0.05 * math.sin(0.01 * k), 1.5019 - 0.05 * math.cos(0.013 * k))
        dq = (0.1 * math.cos(0.01 * k), 0.0)
        wrench = rng.choice(((rng.uniform(0.0, 80.0), 0.0, 0.0, 0.0, 0.0, 0.0),) * 8 + (None, (math.nan,) * 6))
        if rng.random() < 0.1:  # the node's timer, before the messages: a long gap goes stale
            assert direct.tick(wall) == by_messages.tick(wall)
        by_messages.on_reference(ns, '', *REFERENCE, wall)
        if wrench is not None and by_messages.status_values()['wrench_subscription']:
            by_messages.on_wrench(ns, '', wrench, wall)
        expected = by_messages.on_state(ns, q, dq, 0, wall)
        assert direct.update(ns, q, dq, direct.make_reference('', *REFERENCE), wrench, wall) == expected
        answers += expected is not None
        if rng.random() < 0.1:
            assert direct.tick(wall + 0.02) == by_messages.tick(wall + 0.02)
        if rng.random() < 0.01:
            new_mode = rng.choice(('hogan', 'force_cancel', 'adaptive'))
            for core in (by_messages, direct):
                core.reconfigure({**core.params, 'mode': new_mode}, wall)
                follow_the_wrench_subscription(core)
        if rng.random() < 0.02:
            assert direct.reset_fault() == by_messages.reset_fault()
    timing = ('last_compute_us', 'max_compute_us')
    assert {key: value for key, value in direct.status_values().items() if key not in timing} == \
        {key: value for key, value in by_messages.status_values().items() if key not in timing}
    assert answers > 300
    counts = direct.status_values()
    assert counts['stale_episodes'] and counts['second_source_states'] and counts['rejected_stamp_back']
    assert counts['safe_steps'] and counts['wrench_fallbacks'] and counts['resent_commands']


def test_a_step_waits_for_its_reference_and_the_adaptive_law_advances_one_period_each_step():
    core = controller(mode='adaptive')
    assert core.on_state(0, Q0, DQ0, 0, 0.0) is None  # no reference for t = 0 yet
    assert core.on_reference(0, '', *REFERENCE, 0.0).ns == 0  # it came: the state waiting for it is answered
    law = law_from_parameters(core.params, core.model)
    law.torque(0.0, Q0, DQ0, sample())
    law.advance(1e-3)
    np.testing.assert_array_equal(core.weights, law.weights)


def test_the_estimate_is_attached_only_while_someone_listens():
    core = controller()
    core.estimate_wanted = True
    commands = [step(core, k, (0.0022, 1.5019 + 1e-4 * k)) for k in range(3)]
    assert all(len(c.estimate) == 6 for c in commands) and commands[0].estimate == (0.0,) * 6


# ---- states: stamps, duplicates, second sources ------------------------------------------------------------------

def test_a_stamp_older_than_the_last_answer_and_one_that_leads_the_clock_are_refused():
    core = controller()
    step(core, 0)
    step(core, 1)
    assert step(core, 0, wall=0.1) is None and core.rejections['stamp_back'] == 1  # t = 0 too: only reset restarts
    assert core.on_state(1000 * MS, Q0, DQ0, 2 * MS, 0.1) is None and core.rejections['stamp_jump'] == 1
    assert core.screen_stamp(0, 0.1) is False and core.rejections['stamp_back'] == 2
    assert step(core, 2).ns == 2 * MS and core.rejected_states == 3


def test_a_repeated_state_is_ignored_then_its_answer_is_sent_again_once_it_was_evidently_lost():
    core = controller()
    answer = step(core, 0, wall=10.0)
    assert core.on_state(0, Q0, DQ0, 0, 10.0 + 0.1) is None and core.ignored_duplicates == 1
    again = core.on_state(0, Q0, DQ0, 0, 10.0 + RESEND_AFTER_S)
    assert again.kind == 'resend' and again.efforts == answer.efforts and core.resent_commands == 1
    assert core.on_state(0, Q0, DQ0, 0, 10.0 + RESEND_AFTER_S + 0.1) is None  # not at every repeat
    assert core.steps == 1


@pytest.mark.parametrize('policy', ['fault', 'ignore'])
def test_a_second_source_of_our_joints_is_never_used_and_faults_unless_ignored(policy):
    reports = []
    core = controller(log=lambda level, text: reports.append((level, text)), joint_states__second_source=policy)
    step(core, 0)
    assert core.on_state(0, (0.3, 1.0), DQ0, 0, 0.0) is None  # a different state for the stamp answered
    assert core.on_state(MS // 2, Q0, DQ0, MS, 0.0) is None   # off the 1 kHz grid
    assert core.second_source_states == 2 and core.rejections['second_source'] == 2
    command = step(core, 1)
    if policy == 'ignore':
        assert command.kind == 'control' and not core.fault
        assert any(level == 'warn' and 'ignored joint state' in text for level, text in reports)
    else:
        assert command.kind == 'safe' and 'second source of joint1, joint2' in core.fault
        assert core.health(0.0)[0] == ERROR and core.status_changed
        assert core.reset_fault() == 'cleared: latency safe state'
        assert step(core, 2).kind == 'control'


# ---- latency ----------------------------------------------------------------------------------------------------

def test_a_sustained_delay_latches_the_safe_state_and_one_late_state_does_not():
    core = controller(latency__window_steps=10, latency__max_age_s=0.0)
    for k in range(10):
        assert step(core, k, clock=(k + (3 if k == 5 else 0)) * MS).kind == 'control'  # one state 3 ms old
    assert not core.fault and core.late_states == 1
    k = 10
    while not core.fault:  # from now on every state 2 periods old (the gains tolerate 1)
        step(core, k, clock=(k + 2) * MS)
        k += 1
    assert core.latency_faults == 1 and 'sustained delay' in core.fault and k < 40
    hold = step(core, k, clock=k * MS, dq=(0.1, -0.2))
    gravity = core.model.gravity_torque(np.array(Q0)) - core.params['safe_state_damping'] * np.array([0.1, -0.2])
    assert hold.kind == 'safe' and hold.efforts == tuple(gravity.tolist())
    assert step(core, k + 1).kind == 'safe'  # latched: young states do not end it (recover_steps 0)
    assert core.reset_fault() == 'cleared: latency safe state' and step(core, k + 2).kind == 'control'


def test_the_latency_fault_ends_after_recover_steps_young_states():
    core = controller(latency__window_steps=1, latency__recover_steps=3)
    step(core, 0)
    step(core, 1, clock=4 * MS)  # 3 periods old: beyond at once
    assert core.fault
    kinds = [step(core, k).kind for k in range(2, 7)]
    assert kinds == ['safe', 'safe', 'control', 'control', 'control']  # the third young state is answered again


def test_latency_check_off_only_reports():
    reports = []
    core = controller(log=lambda level, text: reports.append(text), latency__check=False, latency__window_steps=1)
    step(core, 0)
    assert step(core, 1, clock=5 * MS).kind == 'control' and not core.fault
    assert any('latency.check is off' in text for text in reports)


# ---- stale states -----------------------------------------------------------------------------------------------

def test_no_valid_state_for_state_timeout_is_stale_and_the_laws_start_over_after_it():
    core = controller(mode='adaptive', state_timeout_s=0.1, max_effort_rate=1000.0)
    for k in range(3):
        step(core, k, wall=0.0)
    core.tick(0.05)
    assert not core.stale
    core.tick(0.2)
    assert core.stale and core.stale_episodes == 1 and core.health(0.2)[0] == WARN
    law = law_from_parameters(core.params, core.model)
    for k in range(3):
        law.torque(k * 1e-3, Q0, DQ0, sample())
        law.advance(1e-3)
    command = step(core, 2000, wall=2.0)  # two seconds later in sim time too: one period of integration
    law.torque(2.0, Q0, DQ0, sample())
    law.advance(1e-3)
    assert command.kind == 'control' and not core.stale and core.skipped_steps == 0
    np.testing.assert_array_equal(core.weights, law.weights)
    core.run_finished()
    core.tick(100.0)
    assert not core.stale  # the scenario ended: silence is expected


def test_a_wall_clock_stall_that_missed_no_step_of_sim_time_leaves_the_laws_as_the_offline_run_has_them():
    """Lockstep on a stalled machine: no state for state_timeout_s of wall time, then the very next step. Stale is
    reported, but the plant's time did not jump: the commands are the uninterrupted run's, bit for bit."""
    stalled, steady = (controller(mode='force_cancel', state_timeout_s=0.1, max_effort_rate=1000.0)
                       for _ in range(2))
    for core in (stalled, steady):
        core.estimate_wanted = True  # the sensorless estimate filters the states: a restart would change it
    for k in range(8):
        q, dq = (Q0[0] + 0.01 * k, Q0[1] - 0.02 * k * k), (DQ0[0] + 0.1 * k, DQ0[1] - 0.3 * k)
        expected = step(steady, k, q, dq, wall=0.0)
        if k == 4:
            stalled.tick(0.2)
            assert stalled.stale and stalled.stale_episodes == 1
        command = step(stalled, k, q, dq, wall=0.2 if k >= 4 else 0.0)
        assert command.efforts == expected.efforts and command.estimate == expected.estimate, k
    assert not stalled.stale


# ---- Hogan's sensor ---------------------------------------------------------------------------------------------

def ticks(core, start: float, end: float, period: float = 0.01):
    """The node's supervisor timer: tick every ``period`` from ``start`` to ``end`` (wall s); the first command any
    tick returned, or None."""
    command = None
    for i in range(1, round((end - start) / period) + 1):
        command = command or core.tick(start + i * period)
    return command


def test_hogan_waits_for_the_wrench_of_its_step_and_falls_back_when_it_does_not_come():
    core = controller(mode='hogan', wrench__timeout_s=0.05)
    assert core.wants_wrench
    assert step(core, 0, wrench=(10.0, 0.0, 0.0)).mode == 'hogan'
    assert step(core, 1, wall=1.0) is None  # waits for the wrench of t = 1 ms
    assert ticks(core, 1.0, 1.04) is None
    command = ticks(core, 1.04, 1.07)
    assert command.mode == 'force_cancel' and core.wrench_fallback and core.wrench_fallback_since_ns == MS
    assert step(core, 2, wall=1.1).mode == 'force_cancel' and core.wrench_fallback_steps == 2
    assert core.health(1.1)[0] == WARN and core.reset_fault() == 'cleared: wrench fallback'
    assert step(core, 3, wall=1.2, wrench=(5.0, 0.0, 0.0)).mode == 'hogan'


def test_a_stall_of_the_process_itself_is_not_a_late_wrench():
    """A busy machine stops the controller's process for 0.3 s (less than state_timeout_s) between a state and its
    wrench (no tick runs): that time counts as one tick period at most, so the step waits on, and the wrench found
    after the stall is used."""
    core = controller(mode='hogan', wrench__timeout_s=0.05)
    step(core, 0, wrench=(10.0, 0.0, 0.0))
    assert step(core, 1, wall=1.0) is None
    assert ticks(core, 1.0, 1.02) is None
    assert core.tick(1.32) is None and not core.wrench_fallback  # the stall: one tick 0.3 s after the last one
    command = core.on_wrench(MS, '', (10.0, 0.0, 0.0), 1.32)
    assert command.mode == 'hogan' and core.wrench_fallbacks == 0
    # The same wait with the process running throughout falls back: the stall, not the timeout, made the difference.
    steady = controller(mode='hogan', wrench__timeout_s=0.05)
    step(steady, 0, wrench=(10.0, 0.0, 0.0))
    assert step(steady, 1, wall=1.0) is None
    assert ticks(steady, 1.0, 1.32).mode == 'force_cancel' and steady.wrench_fallbacks == 1


def test_a_state_sent_again_while_its_step_waits_for_the_wrench_does_not_restart_the_wait():
    """In lockstep the simulator re-sends a step left unanswered (every 0.25 s): the wait for its wrench runs from
    the first copy, else a wrench.timeout_s above the re-send period would never run out."""
    core = controller(mode='hogan', wrench__timeout_s=0.5)
    assert step(core, 0, wrench=(10.0, 0.0, 0.0)).mode == 'hogan'
    assert step(core, 1, wall=1.0) is None  # waits for the wrench of t = 1 ms
    assert ticks(core, 1.0, 1.25) is None
    assert core.on_state(MS, Q0, DQ0, MS, 1.25) is None and ticks(core, 1.25, 1.5) is None  # the same state again
    assert core.on_state(MS, Q0, DQ0, MS, 1.5) is None
    command = ticks(core, 1.5, 1.52)  # 0.51 s after the first copy
    assert command.mode == 'force_cancel' and command.ns == MS and core.wrench_fallback_since_ns == MS


def test_a_non_finite_wrench_falls_back_at_once_and_recovers_when_told_to():
    core = controller(mode='hogan', wrench__recover=True)
    step(core, 0, wrench=(1.0, 0.0, 0.0))
    assert step(core, 1, wrench=(math.nan, 0.0, 0.0)).mode == 'force_cancel'
    assert 'non-finite wrench [nan' in core.wrench_fallback_reason
    assert step(core, 2, wrench=(2.0, 0.0, 0.0)).mode == 'hogan' and not core.wrench_fallback  # back: its step
    assert core.wrench_fallbacks == 1 and core.wrench_fallback_steps == 1


def test_without_a_fallback_a_failed_sensor_gives_no_command_and_an_error():
    core = controller(mode='hogan', wrench__fallback='none')
    step(core, 0, wrench=(1.0, 0.0, 0.0))
    assert step(core, 1, wrench=(math.inf, 0.0, 0.0)) is None
    assert 'wrench.fallback is none' not in core.error and 'non-finite wrench' in core.error
    assert core.health(0.0)[0] == ERROR


def test_a_wrench_in_the_tool_frame_is_turned_into_the_base_frame_and_another_frame_is_refused():
    in_base, in_tool = controller(mode='hogan'), controller(mode='hogan')
    rotation = in_tool.model.tool_pose(np.array(Q0))[1]
    force = np.array([20.0, -5.0, 0.0])
    a = step(in_base, 0, wrench=tuple(force))
    in_tool.on_reference(0, '', *REFERENCE, 0.0)
    in_tool.on_wrench(0, 'tool0', tuple(rotation.T @ force), 0.0)
    b = in_tool.on_state(0, Q0, DQ0, 0, 0.0)
    np.testing.assert_allclose(b.efforts, a.efforts, rtol=1e-12)
    assert in_tool.on_wrench(MS, 'world', (1.0, 0.0, 0.0), 0.0) is None and in_tool.rejected_inputs == 1


# ---- references -------------------------------------------------------------------------------------------------

def test_a_reference_in_another_frame_or_not_finite_is_refused():
    core = controller()
    assert core.on_reference(0, 'world', *REFERENCE, 0.0) is None
    assert core.on_reference(0, '', (math.nan, 0.8, 0.0), *REFERENCE[1:], 0.0) is None
    assert core.rejected_inputs == 2 and core.health(0.0)[0] == WARN
    assert step(core, 0, reference=REFERENCE).kind == 'control'


def test_off_sim_time_the_latest_reference_and_wrench_answer_each_new_state():
    resolved = params(mode='hogan')
    core = ImpedanceController(resolved, model_from_parameters(resolved), sim_time=False)
    core.on_reference(123, '', *REFERENCE, 0.0)
    core.on_wrench(456, '', (1.0, 0.0, 0.0), 0.0)
    assert core.on_state(1_000_000_789, Q0, DQ0, 0, 0.0).ns == 1_000_000_789  # stamps need not agree
    assert core.on_state(1_002_000_000, Q0, DQ0, 0, 0.0).mode == 'hogan'


# ---- modes and parameters ---------------------------------------------------------------------------------------

def test_a_switch_to_hogan_while_running_waits_for_the_first_wrench_of_the_new_stream():
    core = controller(mode='force_cancel')
    step(core, 0)
    assert core.reconfigure({**core.params, 'mode': 'hogan'}) is None
    assert core.pending_mode == 'hogan' and core.active_mode == 'force_cancel' and core.wants_wrench
    assert step(core, 1).mode == 'force_cancel'  # no stream yet: the law in use goes on
    core.wrench_stream_started()
    assert step(core, 2, wrench=(3.0, 0.0, 0.0)).mode == 'hogan' and core.mode_switch_ns == 2 * MS
    core.reconfigure({**core.params, 'mode': 'force_cancel'})
    core.wrench_stream_stopped()
    assert step(core, 3).mode == 'force_cancel' and not core.wants_wrench


def test_a_bad_parameter_set_changes_nothing_and_a_good_one_keeps_the_adaptive_weights():
    core = controller(mode='adaptive')
    for k in range(5):
        step(core, k, (0.0022, 1.5019 + 1e-3 * k))
    weights, before = core.weights, core.params
    for bad in ({'impedance.stiffness': [3000.0, -1.0]}, {'impedance.inertia': [1e-6, 0.15]},
                {'effort_limits': [1.0, 2.0, 3.0]}):
        with pytest.raises(ConfigurationError):
            core.reconfigure({**core.params, **bad})
        assert core.params is before
    core.reconfigure({**core.params, 'adaptive.gamma': 0.2, 'impedance.stiffness': [2000.0, 2500.0]})
    np.testing.assert_array_equal(core.weights, weights)
    assert core.laws['adaptive'].gamma == 0.2 and core.laws['hogan'].impedance.stiffness[0, 0] == 2000.0


def test_reset_starts_an_episode_at_t_0_with_the_laws_as_built():
    # The paper's update law (no contact gate): this start's |K e + B e'| would otherwise hold the weights.
    core = controller(mode='adaptive', **{'adaptive.contact_force_n': 0.0, 'adaptive.leak_rate': 0.0})
    for k in range(5):
        step(core, k)
    assert not np.array_equal(core.weights, core.laws['adaptive'].initial_weights)
    core.reset()
    np.testing.assert_array_equal(core.weights, core.laws['adaptive'].initial_weights)
    assert step(core, 0).ns == 0 and core.episodes == 2


def test_a_law_that_fails_answers_with_the_safe_command_and_an_error_until_a_step_works():
    core = controller()
    law = core.laws['force_cancel']
    original = law.torque_values
    law.torque_values = lambda *args: np.array([math.nan, 0.0])
    command = step(core, 0)
    assert command.kind == 'safe' and 'law failed' in core.error and core.health(0.0)[0] == ERROR
    law.torque_values = original
    assert step(core, 1).kind == 'control' and core.error == ''
    assert core.health(100.0)[0] == OK


def test_peak_abs_weight_is_the_largest_weight_any_command_used_and_starts_over_with_an_episode(monkeypatch):
    """Checked against a law stepped beside it; the weights are compared in bulk, so a short bulk (3 steps) puts
    reads in the middle of a bulk and at its end."""
    import fc_impedance.core.controller as controller_module
    monkeypatch.setattr(controller_module, 'PEAK_READ_STEPS', 3)
    gains = {'adaptive.contact_force_n': 0.0, 'adaptive.leak_rate': 0.0, 'adaptive.gamma': 1e-4}
    core = controller(mode='adaptive', **gains)
    law = law_from_parameters(core.params, core.model)
    peaks = []
    for k in range(8):
        q = (0.0022 + 0.02 * k, 1.5019 - 0.03 * k)  # 2 cm to 5 cm away from the reference: the weights move
        peaks.append(float(np.abs(law.weights).max()))  # the weights this command uses
        law.torque(k * 1e-3, q, DQ0, sample())
        law.advance(1e-3)
        step(core, k, q)
        if k in (1, 4):
            assert core.peak_abs_weight == max(peaks)
    assert max(peaks) > peaks[0]  # the test sees the weights grow
    assert core.peak_abs_weight == max(peaks) and core.status_values()['peak_abs_weight'] == max(peaks)
    core.reset()
    assert core.peak_abs_weight == 0.0
    step(core, 0)
    assert core.peak_abs_weight == peaks[0]
