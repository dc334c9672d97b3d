"""Real-time scheduling (fc_impedance.core.realtime): SCHED_FIFO and CPU pinning for every thread of the process, a
warning (not an error) when the OS refuses, and the default scheduler back afterwards."""

import os
import threading

import pytest

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.realtime import apply_realtime_scheduling, current_scheduling, restore_default_scheduling


@pytest.fixture
def restored():
    cpus = sorted(os.sched_getaffinity(0))
    yield cpus
    restore_default_scheduling(cpus)


def test_off_changes_nothing(restored):
    before = current_scheduling()
    result = apply_realtime_scheduling(0, -1)
    assert not result.fifo and not result.pinned and not result.warnings
    assert current_scheduling() == before and result.describe() == 'default scheduler'


def test_fifo_and_pinning_reach_every_thread_or_say_why_not(restored):
    started, stop = threading.Event(), threading.Event()

    def other_thread():
        started.set()
        stop.wait()
        other['scheduling'] = current_scheduling()
    other = {}
    thread = threading.Thread(target=other_thread)
    thread.start()
    started.wait()
    try:
        result = apply_realtime_scheduling(20, restored[-1])
    finally:
        stop.set()
        thread.join()
    if result.fifo:  # root or CAP_SYS_NICE, as here
        assert current_scheduling()[:2] == ('SCHED_FIFO', 20) and other['scheduling'][:2] == ('SCHED_FIFO', 20)
        assert 'SCHED_FIFO priority 20' in result.describe()
    else:
        assert any('refused by the OS' in warning for warning in result.warnings)
    if result.pinned:
        assert other['scheduling'][2] == [restored[-1]] and f'pinned to CPU {restored[-1]}' in result.describe()
    restore_default_scheduling(restored)
    assert current_scheduling() == ('SCHED_OTHER', 0, restored)


def test_a_cpu_the_process_may_not_use_is_a_warning(restored):
    result = apply_realtime_scheduling(0, 4095)
    assert not result.pinned and 'CPU 4095 is not available' in result.warnings[0]


@pytest.mark.parametrize('priority, cpu, text', [(-1, -1, 'priority'), (100, -1, 'priority'), (True, -1, 'priority'),
                                                 (10, -2, 'cpu'), (10, 1.5, 'cpu')])
def test_bad_settings_are_refused_with_the_reason(priority, cpu, text):
    with pytest.raises(ConfigurationError, match=text):
        apply_realtime_scheduling(priority, cpu)
