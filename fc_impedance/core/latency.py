"""Judging the state -> command delay the way the sampled-stability analysis models it (fc_impedance.core.sampling).

The analysis (fc_impedance.core.sampling.tolerated_delay_steps) asks whether the loop is stable when *every* command
is computed from a state d periods old. With the paper's gains at 1 kHz it is for d = 1 and it is not for d = 2: a
*sustained* 2 ms delay diverges within 0.2 s. One late state is something else: it is one command computed from
older data, like a dropped state with the last command held, and 10-30 % of states dropped at random left the
peaks and errors unchanged. So one late state must not stop the arm, and a sustained or growing delay must.

``LatencyJudge`` keeps the ages of the last ``window`` states and compares their mean with the bound (the tolerated
delay plus a margin): the mean is the delay the loop acted on over the window, which is what the analysis' constant
delay stands for. A sustained delay of d periods brings the mean to d within one window; a growing delay crosses the
bound as soon as its mean does; one late state moves the mean by age / window only, and random late states (30 %
of them two periods old) leave it well below. Before a window is full the missing ages count as 0 (no evidence of
delay yet), so a late state at start-up is not a verdict either. A single state older than ``max_age_ns`` is a
broken loop, not jitter: that judges at once. The judge is plain data (no ROS, no clock): the controller feeds it
ages and acts on its verdicts.
"""

from collections import deque
from dataclasses import dataclass

from fc_impedance.core.errors import ConfigurationError


@dataclass(frozen=True)
class Verdict:
    """What one age means: ``fault`` is '' when the delay is acceptable, else the reason (one line)."""

    fault: str
    late: bool
    mean_age_ns: float


class LatencyJudge:
    """Sliding-window mean of state ages (integer ns) against a bound (see the module docstring)."""

    def __init__(self, bound_ns: int, window: int = 20, max_age_ns: int | None = None):
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ConfigurationError(f'latency window must be a whole number of states >= 1, got {window!r}')
        if bound_ns < 0:
            raise ConfigurationError(f'latency bound must be >= 0 ns, got {bound_ns!r}')
        if max_age_ns is not None and max_age_ns <= bound_ns:
            raise ConfigurationError(f'latency max age ({max_age_ns / 1e6:g} ms) must exceed the bound '
                                     f'({bound_ns / 1e6:g} ms)')
        self.bound_ns = int(bound_ns)
        self.window = window
        self.max_age_ns = max_age_ns
        self._ages = deque(maxlen=window)
        self._sum = 0
        self.late_states = 0  # states older than the bound, in all (statistics)

    def reset(self) -> None:
        """Forget the window (a new episode, or leaving the safe state)."""
        self._ages.clear()
        self._sum = 0

    @property
    def mean_age_ns(self) -> float:
        """Mean age over the window, the missing ages of a window not yet full counted as 0."""
        return self._sum / self.window

    def judge(self, age_ns: int) -> Verdict:
        """Add the age of one state and say whether the delay is now beyond what the gains tolerate."""
        age_ns = max(int(age_ns), 0)
        ages = self._ages
        if len(ages) == self.window:
            self._sum -= ages[0]
        ages.append(age_ns)
        self._sum += age_ns
        late = age_ns > self.bound_ns
        self.late_states += late
        mean = self.mean_age_ns
        if self.max_age_ns is not None and age_ns > self.max_age_ns:
            return Verdict(f'a state {age_ns / 1e6:.3g} ms old (beyond the {self.max_age_ns / 1e6:.3g} ms at which '
                           'one state is a broken loop)', late, mean)
        if mean > self.bound_ns:
            return Verdict(f'mean age {mean / 1e6:.3g} ms over the last {self.window} states, beyond '
                           f'{self.bound_ns / 1e6:.3g} ms (sustained delay; the last {age_ns / 1e6:.3g} ms)', late,
                           mean)
        return Verdict('', late, mean)
