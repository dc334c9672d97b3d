"""The latency judge (fc_impedance.core.latency): one late state is jitter, a sustained or growing delay is not."""

import random

import pytest

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.latency import LatencyJudge

PERIOD_NS = 1_000_000
BOUND_NS = 1_500_000  # one tolerated period plus half a period of margin, at 1 kHz


def first_fault(judge, ages):
    """Index of the first age the judge calls a fault, or None."""
    for index, age in enumerate(ages):
        if judge.judge(age).fault:
            return index
    return None


def test_single_late_states_are_not_a_fault():
    judge = LatencyJudge(BOUND_NS, window=20)
    ages = [0] * 1000
    for index in range(5, 1000, 7):
        ages[index] = 2 * PERIOD_NS  # one state two periods old now and then
    assert first_fault(judge, ages) is None
    assert judge.late_states == len(range(5, 1000, 7))


def test_random_late_states_at_thirty_percent_are_not_a_fault():
    draw = random.Random(7)
    judge = LatencyJudge(BOUND_NS, window=20)
    ages = [2 * PERIOD_NS if draw.random() < 0.3 else 0 for _ in range(20_000)]
    assert first_fault(judge, ages) is None


def test_a_sustained_two_period_delay_is_a_fault_within_the_window():
    judge = LatencyJudge(BOUND_NS, window=20)
    ages = [0] * 100 + [2 * PERIOD_NS] * 100
    index = first_fault(judge, ages)
    assert index == 100 + 15  # 16 states of 2 ms in the window: mean 1.6 ms > 1.5 ms
    assert 'mean age 1.7 ms over the last 20 states, beyond 1.5 ms' in judge.judge(2 * PERIOD_NS).fault


def test_a_growing_delay_is_a_fault():
    judge = LatencyJudge(BOUND_NS, window=20)
    ages = [k * 20_000 for k in range(1000)]  # 20 us more every state
    index = first_fault(judge, ages)
    assert index is not None
    assert ages[index] < 2 * BOUND_NS  # caught soon after the bound is crossed, not when it is far beyond it


def test_one_state_beyond_the_hard_limit_is_a_fault_at_once():
    judge = LatencyJudge(BOUND_NS, window=20, max_age_ns=20 * PERIOD_NS)
    assert first_fault(judge, [0, 0, 25 * PERIOD_NS]) == 2


def test_a_late_state_at_start_up_is_not_a_fault():
    judge = LatencyJudge(BOUND_NS, window=20)
    assert first_fault(judge, [2 * PERIOD_NS, 0, 2 * PERIOD_NS, 3 * PERIOD_NS] + [0] * 50) is None


def test_window_one_is_the_strict_per_state_check():
    judge = LatencyJudge(BOUND_NS, window=1)
    assert first_fault(judge, [0, 0, 2 * PERIOD_NS]) == 2


def test_reset_forgets_the_window():
    judge = LatencyJudge(BOUND_NS, window=4)
    assert not judge.judge(5 * PERIOD_NS).fault  # mean 1.25 ms
    judge.reset()
    assert judge.mean_age_ns == 0
    assert not judge.judge(5 * PERIOD_NS).fault
    assert judge.judge(2 * PERIOD_NS).fault  # 7 ms over 4 states


@pytest.mark.parametrize('kwargs, text', [
    (dict(window=0), 'window'), (dict(window=2.5), 'window'), (dict(window=True), 'window'),
    (dict(max_age_ns=BOUND_NS), 'max age')])
def test_bad_settings_are_refused_with_the_reason(kwargs, text):
    with pytest.raises(ConfigurationError, match=text):
        LatencyJudge(BOUND_NS, **kwargs)
