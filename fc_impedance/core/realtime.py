"""Real-time scheduling of a loop's thread, as ros2_control's controller_manager offers it.

controller_manager runs its update loop SCHED_FIFO (its ``thread_priority``, 50 by default) when the OS allows it and
warns when it does not; ``cpu`` pins it like its ``cpu_affinity``. Here the same through the standard library
(os.sched_setscheduler, os.sched_setaffinity), applied to every thread the process has when it is called, as
``chrt -f`` would at exec: in a ROS 2 Python node the loop is not one thread, the middleware's receive threads
(Fast DDS) deliver every state and command to the executor, and a SCHED_FIFO executor thread fed by starved
SCHED_OTHER receive threads gains nothing (measured: 75 % missed cycles under load with the main thread alone).
The nodes call it at the end of their construction, when the middleware's threads exist. The OS refuses SCHED_FIFO
without CAP_SYS_NICE or an rtprio limit: that is not an error, the loop runs as before, and the result says why so
the node can warn in one line.
"""

import os
from dataclasses import dataclass

from fc_impedance.core.errors import ConfigurationError


@dataclass(frozen=True)
class SchedulingResult:
    """What was asked and what the OS granted; ``warnings`` are one line each."""

    priority: int
    cpu: int
    fifo: bool
    pinned: bool
    warnings: tuple

    def describe(self) -> str:
        parts = [f'SCHED_FIFO priority {self.priority}' if self.fifo else 'default scheduler']
        if self.pinned:
            parts.append(f'pinned to CPU {self.cpu}')
        return ', '.join(parts)


def _threads() -> list:
    """Thread ids of this process (Linux /proc; the calling thread alone elsewhere)."""
    try:
        return sorted(int(tid) for tid in os.listdir('/proc/self/task'))
    except OSError:
        return [0]


def apply_realtime_scheduling(priority: int, cpu: int = -1) -> SchedulingResult:
    """SCHED_FIFO at ``priority`` (1-99; 0: leave the scheduler) and, if ``cpu`` >= 0, pin to that CPU, for every
    thread of the process."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 99:
        raise ConfigurationError(f'real-time priority must be a whole number in 0..99 (0: off), got {priority!r}')
    if isinstance(cpu, bool) or not isinstance(cpu, int) or cpu < -1:
        raise ConfigurationError(f'real-time cpu must be a CPU index >= 0 or -1 (do not pin), got {cpu!r}')
    warnings = []
    fifo = pinned = False
    if priority > 0:
        try:
            for tid in _threads():
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            fifo = True
        except OSError as error:
            warnings.append(f'SCHED_FIFO priority {priority} refused by the OS ({error.strerror}; needs '
                            'CAP_SYS_NICE or an rtprio limit, e.g. `ulimit -r 99` / limits.conf): running with the '
                            'default scheduler')
    if cpu >= 0:
        available = sorted(os.sched_getaffinity(0))
        if cpu not in available:
            warnings.append(f'CPU {cpu} is not available to this process (CPUs {available}): not pinned')
        else:
            try:
                for tid in _threads():
                    os.sched_setaffinity(tid, {cpu})
                pinned = True
            except OSError as error:
                warnings.append(f'pinning to CPU {cpu} refused by the OS ({error.strerror}): not pinned')
    return SchedulingResult(priority, cpu, fifo, pinned, tuple(warnings))


def current_scheduling() -> tuple:
    """(policy name, priority, cpus) of the calling thread: for reports and tests."""
    policy = os.sched_getscheduler(0)
    name = {os.SCHED_OTHER: 'SCHED_OTHER', os.SCHED_FIFO: 'SCHED_FIFO', os.SCHED_RR: 'SCHED_RR'}.get(policy, policy)
    return name, os.sched_getparam(0).sched_priority, sorted(os.sched_getaffinity(0))


def restore_default_scheduling(cpus=None) -> None:
    """Back to SCHED_OTHER (and the given CPUs): benchmarks that compare both settings in one process."""
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            if cpus is not None:
                os.sched_setaffinity(tid, set(cpus))
        except OSError:  # a thread that ended meanwhile
            pass
