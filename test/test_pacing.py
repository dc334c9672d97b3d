"""Lockstep pacing (fc_sim.core.pacing): which steps a simulator may publish given its pacers' acknowledgements, and
what a pacer acknowledges. Hand-worked cases, then a simulated run against a model of the writers' histories: with a
pacer that takes messages at random moments, no stream ever has more than window + one acknowledgement period of
samples the pacer has not taken (the writers keep 100), and a pacer that acknowledges only its lead stream (a
deliberate mistake) lets the command stream's backlog pass the writers' depth."""

import math
import random

import pytest

from fc_impedance.core.errors import ConfigurationError
from fc_sim.core.pacing import NOTHING_TAKEN, LockstepPacing, PacerProgress, step_of_stamp

MS = 1_000_000


def test_without_pacers_every_step_may_go_out():
    pacing = LockstepPacing(window=5, timeout_s=1.0)
    assert all(pacing.may_publish(k, 0.0) for k in range(1000))
    assert pacing.waits == 0


def test_a_step_waits_until_the_pacer_has_taken_the_step_a_window_before():
    pacing = LockstepPacing(window=5, timeout_s=1.0)
    pacing.acknowledge('/recorder', 10)
    assert pacing.may_publish(15, 0.0)          # 10 >= 15 - 5
    assert not pacing.may_publish(16, 0.0)      # 10 < 16 - 5
    assert pacing.holding(16) == ['/recorder']
    pacing.acknowledge('/recorder', 11)
    assert pacing.may_publish(16, 0.1)
    assert pacing.waits == 1


def test_an_announcement_lets_the_first_window_out_and_holds_the_next_step():
    pacing = LockstepPacing(window=50, timeout_s=1.0)
    pacing.acknowledge('/recorder', NOTHING_TAKEN)
    assert all(pacing.may_publish(k, 0.0) for k in range(50))  # -1 >= k - 50 for k <= 49
    assert not pacing.may_publish(50, 0.0)


def test_a_pacer_announced_mid_run_is_waited_for_from_the_step_reached():
    pacing = LockstepPacing(window=50, timeout_s=1.0)
    assert pacing.may_publish(700, 0.0)
    pacing.acknowledge('/late_recorder', NOTHING_TAKEN)   # it gets nothing older than step 700
    assert pacing.pacers == {'/late_recorder': 699}
    assert pacing.may_publish(749, 0.0) and not pacing.may_publish(750, 0.0)


def test_the_slowest_pacer_holds_and_a_released_one_no_longer_does():
    pacing = LockstepPacing(window=10, timeout_s=1.0)
    pacing.acknowledge('/fast', 100)
    pacing.acknowledge('/slow', 40)
    assert pacing.may_publish(50, 0.0) and not pacing.may_publish(51, 0.0)
    assert pacing.holding(51) == ['/slow']
    pacing.release('/slow')
    assert pacing.may_publish(51, 0.0) and pacing.may_publish(110, 0.0) and not pacing.may_publish(111, 0.0)
    assert pacing.pacers == {'/fast': 100}


def test_a_silent_pacer_is_dropped_after_the_timeout_and_taken_back_once_it_caught_up():
    pacing = LockstepPacing(window=10, timeout_s=2.0)
    pacing.acknowledge('/recorder', 20)
    assert not pacing.may_publish(31, 5.0)      # starts waiting at t = 5 s
    assert not pacing.may_publish(31, 6.9)
    assert pacing.overdue(6.9) == []            # 1.9 s
    assert math.isclose(pacing.waited(6.9), 1.9)
    assert pacing.overdue(7.1) == ['/recorder']  # 2.1 s: dropped, reported once
    assert pacing.overdue(9.0) == []
    assert pacing.may_publish(31, 7.1) and pacing.may_publish(60, 7.2)
    assert pacing.dropped == ('/recorder',) and pacing.dropped_total == 1 and pacing.pacers == {}
    assert not pacing.acknowledge('/recorder', 40)   # 40 < 60 - 10: still behind, still dropped
    assert pacing.may_publish(61, 7.3)
    assert pacing.acknowledge('/recorder', 51)       # 51 >= 61 - 10: taken back
    assert pacing.dropped == () and pacing.may_publish(61, 7.4) and not pacing.may_publish(62, 7.4)


def test_the_timeout_runs_per_step_and_restarts_with_a_new_wait():
    pacing = LockstepPacing(window=1, timeout_s=1.0)
    pacing.acknowledge('/recorder', 0)
    assert not pacing.may_publish(2, 0.0)
    pacing.acknowledge('/recorder', 1)
    assert pacing.may_publish(2, 0.9)
    assert not pacing.may_publish(3, 0.9)      # a new wait, from 0.9 s
    assert pacing.overdue(1.5) == []           # 0.6 s of this wait (1.5 s since the first)
    assert pacing.overdue(2.0) == ['/recorder']
    assert pacing.waits == 2


def test_a_restart_sends_every_pacer_back_to_nothing_taken():
    pacing = LockstepPacing(window=5, timeout_s=1.0)
    pacing.acknowledge('/recorder', 900)
    pacing.restart()
    assert pacing.pacers == {'/recorder': NOTHING_TAKEN}
    assert pacing.may_publish(4, 0.0) and not pacing.may_publish(5, 0.0)
    pacing.acknowledge('/recorder', 3)  # the new episode's steps: lower than before, taken as they are
    assert pacing.may_publish(8, 0.0) and not pacing.may_publish(9, 0.0)


@pytest.mark.parametrize('window, timeout_s', [(0, 1.0), (2.5, 1.0), (True, 1.0), (5, 0.0), (5, -1.0),
                                               (5, math.nan)])
def test_a_bad_window_or_timeout_is_refused(window, timeout_s):
    with pytest.raises(ConfigurationError) as error:
        LockstepPacing(window=window, timeout_s=timeout_s)
    assert isinstance(error.value, ValueError) and ('window' in str(error.value) or 'timeout' in str(error.value))


def test_a_pacer_acknowledges_the_lowest_latest_stamp_of_the_streams_that_delivered():
    progress = PacerProgress(['/joint_states', '/effort_controller/commands', '/wall/wrench'], every=3)
    assert progress.complete() == NOTHING_TAKEN
    assert progress.take('/joint_states', 0) == 0           # the first complete stamp: at once
    assert progress.take('/effort_controller/commands', 0) is None
    assert progress.take('/joint_states', 1 * MS) is None   # 1 lead message since
    assert progress.take('/joint_states', 2 * MS) is None   # 2
    assert progress.take('/joint_states', 3 * MS) is None   # 3: due, but the commands are still at 0: nothing moved
    assert progress.acknowledged == 0
    assert progress.take('/effort_controller/commands', 2 * MS) == 2 * MS  # moved, and 3 lead messages since
    assert progress.complete() == 2 * MS   # the wrench never came: it holds nothing
    assert progress.take('/chatter', 9 * MS) is None        # not a paced stream


def test_a_pacer_acknowledges_every_few_lead_messages_and_at_once_when_the_stamps_go_back():
    progress = PacerProgress(['/joint_states'], every=10)
    sent = [stamp for k in range(35) if (stamp := progress.take('/joint_states', k * MS)) is not None]
    assert sent == [0, 10 * MS, 20 * MS, 30 * MS]
    assert progress.take('/joint_states', 30 * MS) is None  # a re-sent step
    assert progress.take('/joint_states', 0) == 0           # a new episode
    assert progress.take('/joint_states', 1 * MS) is None


def test_the_wall_clock_trigger_acknowledges_what_moved_since_the_last_acknowledgement():
    progress = PacerProgress(['/joint_states', '/effort_controller/commands'], every=10)
    assert progress.due() is None                            # nothing taken yet
    assert progress.take('/joint_states', 0) == 0
    progress.take('/effort_controller/commands', 0)
    for k in range(1, 5):  # the simulator stops at step 4, held: fewer than 10 lead messages since
        assert progress.take('/joint_states', k * MS) is None
        assert progress.take('/effort_controller/commands', k * MS) is None
    assert progress.due() == 4 * MS
    assert progress.due() is None                            # nothing moved since


@pytest.mark.parametrize('streams, every', [([], 10), (['/joint_states'], 0), (['/joint_states'], 1.5)])
def test_a_pacer_without_streams_or_with_a_bad_period_is_refused(streams, every):
    with pytest.raises(ConfigurationError):
        PacerProgress(streams, every)


def test_stamps_become_the_nearest_step():
    assert step_of_stamp(0, 1000.0) == 0
    assert step_of_stamp(999_999, 1000.0) == 1
    assert step_of_stamp(1_000_000_000, 250.0) == 250
    assert step_of_stamp(-1, 1000.0) == NOTHING_TAKEN


STREAMS = ('/joint_states', '/wall/wrench', '/clock', '/reference', '/effort_controller/commands')


def _largest_backlog(progress_class, window=50, every=10, steps=3000, seed=7) -> int:
    """A lockstep run against a pacer that runs at random moments, slower on the commands: the largest number of
    samples of one stream published and not yet taken by the pacer (a writer of depth 100 overwrites beyond 100).

    Per tick the simulator publishes the next step if the pacing lets it (state, wrench, clock and the reference of
    the next step; the controller's command of the step at once); the pacer, when it runs (30 % of the ticks, a burst
    of 1-4 takes per stream), takes what is queued, the commands at half that rate: slower than the loop, so without
    pacing the queues would grow without end. Its acknowledgements reach the simulator at the next tick; every
    20 ticks its wall-clock trigger (``due``) runs. A run that stops making progress (a pacer that never
    acknowledges while the simulator waits for it) fails on the bound of ticks."""
    rng = random.Random(seed)
    pacing, progress = LockstepPacing(window, timeout_s=math.inf), progress_class(STREAMS, every)
    pacing.acknowledge('/recorder', NOTHING_TAKEN)
    queues = {stream: [] for stream in STREAMS}
    in_flight, k, largest, now, tick = [], 0, 0, 0.0, 0
    while k < steps:
        assert tick < 100 * steps, f'no progress at step {k}: the simulator waits for an acknowledgement never sent'
        now += 1e-3
        for stamp in in_flight:
            pacing.acknowledge('/recorder', step_of_stamp(stamp, 1000.0))
        in_flight = []
        if pacing.may_publish(k, now):
            for stream in STREAMS:
                queues[stream].append((k + 1 if stream == '/reference' else k) * MS)
            k += 1
        largest = max(largest, *(len(queue) for queue in queues.values()))
        tick += 1
        if tick % 20 == 0 and (due := progress.due()) is not None:  # the pacer's wall-clock timer
            in_flight.append(due)
        if rng.random() < 0.3:
            for _ in range(rng.randint(1, 4)):
                for stream in STREAMS:
                    if queues[stream] and (stream != '/effort_controller/commands' or rng.random() < 0.5):
                        acknowledgement = progress.take(stream, queues[stream].pop(0))
                        if acknowledgement is not None:
                            in_flight.append(acknowledgement)
    return largest


def test_in_a_simulated_run_no_stream_falls_more_than_a_window_and_a_period_behind():
    largest = _largest_backlog(PacerProgress)
    print(f'largest backlog with pacing: {largest} samples (window 50, period 10)')
    assert largest <= 50 + 10 + 1 < 100


def test_a_pacer_that_acknowledges_its_lead_stream_only_would_let_the_commands_overflow():
    class LeadOnly(PacerProgress):
        def complete(self):
            return self._latest[self._lead] if self._latest[self._lead] is not None else NOTHING_TAKEN

    largest = _largest_backlog(LeadOnly)
    print(f'largest backlog, lead stream only: {largest} samples')
    assert largest > 100
