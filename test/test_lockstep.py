"""The simulator's step protocol without ROS: start-up, pairing, re-sends, timeouts, real time, pause."""

import math

import pytest

from fc_impedance.core.parameters import resolve_parameters
from fc_impedance.core.stamps import step_stamp_ns
from fc_sim.core.lockstep import (
    FAILED,
    FINISHED,
    HANDSHAKE,
    PENDING_RESEND_S,
    RESEND_PERIOD_S,
    RUNNING,
    START_ACK_TIMEOUT_S,
    WAITING,
    StepProtocol,
)
from fc_sim.core.scenario import SIMULATOR_SPECS

MS = 1_000_000


def protocol(**values):
    params = resolve_parameters(SIMULATOR_SPECS, {key.replace('__', '.'): value for key, value in values.items()},
                                'simulator')
    return StepProtocol(params, now=0.0)


def acked():
    return True


def answer(k):
    return ('answer', step_stamp_ns(k, 1000.0))


def step_out(p, tau, now=0.0):
    """Apply ``tau`` and publish the next step (no pacer holds it): (finished, start_ticks)."""
    assert p.stepped(tau, now) is True
    return p.going_out(now)


def started(p, now=0.0):
    """A protocol through its handshake: step 0 out and answered (step 1 pending)."""
    assert p.supervise(now, 1, 1, acked) == 'publish'
    assert p.judge_command((1.0, 2.0), answer(0), now, acked, lambda: 1) == 'apply' and p.started
    p.stepped((1.0, 2.0), now)
    return p


def test_it_waits_for_a_controller_then_publishes_step_0_until_it_is_answered():
    p = protocol(startup_timeout_s=2.0)
    assert p.supervise(0.5, 0, 1, acked) == '' and p.phase == WAITING  # no subscriber of /joint_states
    assert p.supervise(1.0, 1, 1, acked) == 'publish' and p.phase == HANDSHAKE
    assert p.supervise(1.0 + RESEND_PERIOD_S / 2, 1, 1, acked) == ''
    assert p.supervise(1.0 + RESEND_PERIOD_S, 1, 1, acked) == 'publish' and p.resends == 1
    assert p.judge_command((0.5, 0.5), None, 1.2, acked, lambda: 1) == 'apply' and p.phase == RUNNING


def test_no_controller_or_no_first_command_fails_the_run_with_the_reason():
    lonely = protocol(startup_timeout_s=2.0)
    assert lonely.supervise(2.5, 0, 0, acked) == 'fail' and lonely.phase == FAILED
    assert 'no controller matched within 2 s' in lonely.error
    silent = protocol(lockstep_timeout_s=3.0)
    silent.supervise(0.0, 1, 1, acked)
    assert silent.supervise(3.5, 1, 1, acked) == 'fail' and 'for step 0 (t = 0 s) within 3 s' in silent.error


def test_the_first_command_waits_until_every_subscriber_has_step_0():
    p = protocol()
    p.supervise(0.0, 2, 1, lambda: False)
    assert p.judge_command((1.0, 2.0), answer(0), 0.1, lambda: False, lambda: 1) == 'gate' and p.gated_command
    assert p.supervise(0.2, 2, 1, lambda: False) != 'start'
    assert p.supervise(0.3, 2, 1, acked) == 'start'
    assert p.judge_command(*p.gated_command, 0.3, acked, lambda: 1) == 'apply'
    late = protocol()
    late.supervise(0.0, 2, 1, lambda: False)
    late.judge_command((1.0, 2.0), answer(0), 0.1, lambda: False, lambda: 1)
    assert late.supervise(START_ACK_TIMEOUT_S + 0.1, 2, 1, lambda: False) == 'start' and late.gate_warned


def test_tagged_answers_pair_and_anything_else_is_stale_or_foreign():
    p = started(protocol())
    assert p.paired and p.k == 1
    assert p.judge_command((9.0, 9.0), answer(0), 0.0, acked, lambda: 1) == 'stale'           # the answer to 0 again
    assert p.judge_command((9.0, 9.0), answer(5), 0.0, acked, lambda: 1) == 'foreign'         # a step not yet published
    assert p.judge_command((9.0, 9.0), None, 0.0, acked, lambda: 1) == 'foreign'              # untagged, once paired
    assert p.judge_command((9.0, 9.0), ('hold', step_stamp_ns(0, 1000.0)), 0.0, acked, lambda: 1) == 'stale'
    assert p.judge_command((3.0, 4.0), ('hold', step_stamp_ns(1, 1000.0)), 0.0, acked, lambda: 1) == 'apply'  # a hold
    assert (p.foreign_commands, p.stale_commands) == (2, 2)


def test_malformed_commands_are_rejected_and_the_step_still_waits():
    p = started(protocol())
    for bad, reason in (((1.0,), '1 values'), ((1.0, 2.0, 3.0), '3 values'), ((math.nan, 0.0), 'non-finite'),
                        ((0.0, -math.inf), 'non-finite')):
        assert p.judge_command(bad, answer(1), 0.0, acked, lambda: 1) == 'reject' and reason in p.last_rejection
    assert p.rejected_commands == 4 and p.k == 1


def test_an_unanswered_step_is_published_again_until_the_lockstep_timeout():
    p = started(protocol(lockstep_timeout_s=2.0))
    p.published(0.0, 0)
    assert p.supervise(PENDING_RESEND_S / 2, 1, 1, acked) == ''
    assert p.supervise(PENDING_RESEND_S, 1, 1, acked) == 'publish' and p.pending_resends == 1
    p.published(PENDING_RESEND_S, 0)
    assert p.supervise(PENDING_RESEND_S + 0.1, 1, 1, acked) == ''  # not before another PENDING_RESEND_S
    assert p.supervise(2.5, 1, 1, acked) == 'fail' and 'for step 1' in p.error and 'stopped answering' in p.error


def test_an_untagging_controller_gets_a_step_again_only_after_its_publisher_left_and_came_back():
    p = protocol()
    p.supervise(0.0, 1, 1, acked)
    p.judge_command((1.0, 2.0), None, 0.0, acked, lambda: 1)
    p.stepped((1.0, 2.0), 0.0)
    assert not p.paired
    assert p.supervise(1.0, 1, 1, acked) == ''      # slow, not gone: it must not get the step twice
    assert p.supervise(1.1, 1, 0, acked) == ''      # its publisher left
    assert p.supervise(1.2, 1, 1, acked) == 'publish'  # and a new one joined


def test_the_run_finishes_at_its_duration():
    p = started(protocol(duration_s=0.003))
    assert step_out(p, (0.0, 0.0)) == (False, False)
    assert step_out(p, (0.0, 0.0)) == (True, False) and p.phase == FINISHED and p.done
    assert p.judge_command((0.0, 0.0), answer(3), 0.0, acked, lambda: 1) == 'ignore'


def test_pause_holds_the_command_that_comes_meanwhile_and_resume_applies_it():
    p = started(protocol())
    p.pause(True, 1.0)
    assert p.judge_command((5.0, 6.0), answer(1), 1.0, acked, lambda: 1) == 'hold'
    assert p.supervise(100.0, 1, 1, acked) == ''  # paused: no timeout
    assert p.pause(False, 100.0) == (5.0, 6.0)


def test_real_time_holds_the_last_command_and_times_out_once_per_episode():
    p = protocol(timing='realtime', realtime_warmup_s=0.0, command_timeout_s=0.02)
    p.supervise(0.0, 1, 1, acked)
    assert p.judge_command((1.0, 2.0), answer(0), 0.0, acked, lambda: 1) == 'store' and p.ticks_from_now
    p.start_ticks(0.0)
    p.store((1.0, 2.0), 0.0, 0)
    assert p.tick(0.001) == 'command' and p.command == (1.0, 2.0)
    assert p.tick(0.002) == 'command' and p.missed_cycles == 1  # no fresh command for that period
    assert p.tick(0.05) == 'timeout' and p.command_timeouts == 1 and p.in_timeout
    assert p.tick(0.051) == 'fallback' and p.command_timeouts == 1
    p.published(0.06, 1_000)
    assert p.store((3.0, 4.0), 0.06, 251_000) is True and not p.in_timeout  # commands are back
    assert p.latency_stats_us()['max'] == pytest.approx(250.0)


def test_real_time_warm_up_steps_on_commands_first():
    p = protocol(timing='realtime', realtime_warmup_s=0.002)
    assert p.warmup_steps == 2
    p.supervise(0.0, 1, 1, acked)
    assert p.judge_command((1.0, 2.0), answer(0), 0.0, acked, lambda: 1) == 'apply' and not p.ticks_from_now
    assert step_out(p, (1.0, 2.0)) == (False, False)
    assert p.judge_command((1.0, 2.0), answer(1), 0.0, acked, lambda: 1) == 'apply'
    assert step_out(p, (1.0, 2.0)) == (False, True)  # the wall-clock timer takes over now
    assert p.judge_command((1.0, 2.0), answer(2), 0.0, acked, lambda: 1) == 'store'


def test_reset_goes_back_to_waiting_and_drops_commands_for_a_moment():
    p = started(protocol())
    p.reset(10.0)
    assert p.phase == WAITING and p.k == 0 and not p.paired
    assert p.supervise(10.05, 1, 1, acked) == '' and p.supervise(10.2, 1, 1, acked) == 'publish'


def test_the_health_says_the_worst_condition_first():
    from fc_sim.core.lockstep import ERROR, OK, REPORT_MEMORY_S, WARN
    p = started(protocol())
    assert p.health(1.0)[:2] == (OK, 'running')
    p.judge_command((1.0,), answer(1), 1.0, acked, lambda: 1)
    assert p.health(1.0)[0] == WARN and 'rejected' in p.health(1.0)[1]
    p.judge_command((1.0, 2.0), answer(9), 1.5, acked, lambda: 1)
    level, message, values = p.health(1.5, '2 publisher(s): /a, /b')
    assert level == WARN and 'foreign' in message and values['last_foreign_command'].endswith('/a, /b')
    assert p.health(1.5 + REPORT_MEMORY_S)[0] == OK
    p.fail('the plant diverged')
    assert p.health(10.0)[:2] == (ERROR, 'failed: the plant diverged')
    realtime = protocol(timing='realtime')
    assert realtime.health(0.0)[2]['ticks'] == 0


@pytest.mark.parametrize('kind', ['hold', 'position', 'zero'])
def test_the_fallback_holds_the_plant_against_its_own_gravity(kind):
    p = protocol(command_fallback=kind, command_fallback_damping=2.0, command_fallback_stiffness=50.0)
    tau = p.fallback_torque((0.1, 1.6), (0.5, -1.0), (4.0, 1.0), posture=(0.0, 1.5))
    expected = {'hold': (4.0 - 1.0, 1.0 + 2.0), 'position': (4.0 - 1.0 - 5.0, 1.0 + 2.0 - 5.0), 'zero': (0.0, 0.0)}
    assert tau == pytest.approx(expected[kind])
    assert kind.split()[0] in p.fallback_text()


def test_a_pacer_behind_holds_the_step_until_it_catches_up_or_its_silence_drops_it():
    """Lockstep with a pacer (a recorder): step k goes out once the pacer took step k - window; while held the step
    is not timed for the controller; a pacer silent for pacing_timeout_s is dropped (and reported), one that
    releases is never waited for again."""
    p = started(protocol(pacing_window=2, pacing_timeout_s=1.0))
    assert p.on_progress('/recorder', -1, released=False) is False  # announced: waited for from step 1 on
    assert step_out(p, (0.0, 0.0)) == (False, False)  # step 2: the pacer has step 0 (2 - window) at hand
    assert p.stepped((0.0, 0.0), 0.0) is False and p.held_for_pacers  # step 3 needs step 1 taken
    assert p.supervise(50.0, 1, 1, acked) == 'pacers'  # no controller timeout while held (50 s > 30 s)
    assert p.health(0.5)[0] == 'ok' and p.health(1.5)[0] == 'warn' and '/recorder' in p.health(1.5)[1]
    p.on_progress('/recorder', step_stamp_ns(1, 1000.0), released=False)
    assert p.release_held(0.6) == ([], True) and not p.held_for_pacers and p.step_since == 0.6
    assert p.going_out(0.6) == (False, False)
    assert p.stepped((0.0, 0.0), 1.0) is False  # step 4 needs step 2: the pacer goes silent
    assert p.release_held(1.5) == ([], False)
    assert p.release_held(2.1) == (['/recorder'], True)  # silent for more than 1 s: dropped, the step goes out
    assert p.status_values(2.1)['pacers_dropped'] == 1 and p.pacing_text().startswith('; 2 step(s) waited')
    p.going_out(2.1)
    assert p.on_progress('/recorder', step_stamp_ns(4, 1000.0), released=False) is True  # caught up: back
    p.on_progress('/recorder', 0, released=True)  # stops pacing: never waited for again
    for _ in range(5, 10):
        assert p.stepped((0.0, 0.0), 3.0) is True
        p.going_out(3.0)


def test_real_time_waits_for_no_pacer():
    assert protocol(timing='realtime').pacing is None


def test_the_protocol_reports_what_the_run_does_and_throttles_a_flood():
    """What the node logs comes from the protocol's ``log``: a re-send, the answer after it, the end, a command
    timeout, and foreign commands (a flood of them reported once a second)."""
    lines = []
    p = StepProtocol(resolve_parameters(SIMULATOR_SPECS, {'duration_s': 0.003}, 'simulator'), 0.0,
                     log=lambda level, text: lines.append((level, text)), describe_publishers=lambda: '2 publishers')
    started(p)
    assert lines[-1] == ('info', 'first command after 0 re-send(s) of step 0: running')
    assert p.supervise(PENDING_RESEND_S, 1, 1, acked) == 'publish'
    assert lines[-1][0] == 'warn' and 're-sending it' in lines[-1][1] and 'step 1' in lines[-1][1]
    step_out(p, (0.0, 0.0), PENDING_RESEND_S + 0.01)
    assert lines[-1] == ('info', 'step 1 answered after 1 re-send(s): running')
    for now in (1.0, 1.1, 1.2, 2.5):
        assert p.judge_command((0.0, 0.0), answer(9), now, acked, 2) == 'foreign'
    foreign = [text for level, text in lines if 'foreign' in text]
    assert len(foreign) == 2 and '2 publishers' in foreign[0]  # at 1.0 and 2.5 s, not at 1.1 and 1.2
    step_out(p, (0.0, 0.0))
    assert lines[-1][0] == 'info' and lines[-1][1].startswith('finished at t = 0.003 s after 3 steps')
    lines.clear()
    p = StepProtocol(resolve_parameters(SIMULATOR_SPECS, {'timing': 'realtime', 'realtime_warmup_s': 0.0},
                                        'simulator'), 0.0, log=lambda level, text: lines.append((level, text)))
    p.supervise(0.0, 1, 1, acked)
    p.judge_command((1.0, 2.0), answer(0), 0.0, acked, lambda: 1)
    p.start_ticks(0.0)
    assert p.tick(1.0) == 'timeout' and lines[-1][0] == 'error' and 'fallback' in lines[-1][1]
    p.store((1.0, 2.0), 1.0, 0)
    assert lines[-1] == ('info', 'commands are back')
