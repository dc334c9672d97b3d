"""Pacing of a lockstep run by the observers that must not lose a message of it (a recorder in another process).

Every stream of the loop is RELIABLE, KEEP_LAST with a depth of 100 (fc_impedance.nodes.qos): a writer keeps the last
100 samples, and a reader that has not taken a sample when the writer overwrites it loses it. The loop itself waits
for the controller at every step, so only observers can fall behind, and only when their process does not get the
CPU (a busy machine). A pacer closes that gap: it acknowledges the latest step that every paced stream has delivered
to it (``PacerProgress``), and the simulator publishes step k only once every pacer has acknowledged step
k - window (``LockstepPacing``), window < 100, so no writer ever holds more than a window of samples a pacer has not
taken. In real time nothing waits: there the pacers are not consulted.

Pacers are told apart by the name they put in their acknowledgements (the node's fully qualified name). A pacer that
stops (a write error, the end of its recording) releases the run; one that goes silent while a step waits for it (a
killed process) is dropped after ``timeout_s`` (wall) and counted, and is taken back once it has caught up.
A pacer acknowledges stamps (it need not know the control rate); the simulator turns them into steps (step k has
the stamp k / rate). A stamp of -1 means 'nothing taken yet', which a pacer sends when it starts: the run waits for
it from the step it has reached (from step 0 at the start), so that it neither leaves the pacer behind before its
first message nor waits for steps published before the pacer existed.
"""

import math

from fc_impedance.core.errors import ConfigurationError

#: The stamp (and the step) a pacer acknowledges before it has taken any (its announcement).
NOTHING_TAKEN = -1
_NOT_PACED = object()


class LockstepPacing:
    """The simulator's side: may step k be published, given what each pacer has acknowledged?

    ``window``: steps a pacer may be behind (1 <= window; below the streams' depth, see the module docstring).
    ``timeout_s``: longest wait for one pacer (wall s) before it is dropped; math.inf waits forever."""

    def __init__(self, window: int, timeout_s: float):
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ConfigurationError(f'pacing window must be an integer number of steps >= 1, got {window!r}')
        if not timeout_s > 0.0:
            raise ConfigurationError(f'pacing timeout must be > 0 s, got {timeout_s!r}')
        self.window = window
        self.timeout_s = timeout_s
        self._acknowledged = {}   # pacer -> latest step it acknowledged
        self._dropped = set()     # pacers that held a step past the timeout: not waited for until they catch up
        self._asked = 0           # the step last asked about (may_publish)
        self._waiting_since = {}  # pacer -> wall time it started holding the step asked about
        self.waits = 0            # steps that waited for a pacer
        self.dropped_total = 0

    @property
    def pacers(self) -> dict:
        """pacer -> latest acknowledged step, of the pacers the run waits for."""
        return {name: step for name, step in self._acknowledged.items() if name not in self._dropped}

    @property
    def dropped(self) -> tuple:
        return tuple(sorted(self._dropped))

    def acknowledge(self, pacer: str, step: int) -> bool:
        """``pacer`` has taken every paced stream up to ``step`` (its latest word: after an episode restart the step
        goes back). NOTHING_TAKEN is a pacer's announcement: it takes the run from the step asked about on (a
        recorder started mid-run gets nothing older; holding the run for what it never receives would stall it).
        True when a dropped pacer is taken back: it has caught up with the window of the step asked."""
        if step == NOTHING_TAKEN:
            step = max(NOTHING_TAKEN, self._asked - 1)
        self._acknowledged[pacer] = step
        if pacer in self._dropped and step >= self._asked - self.window:
            self._dropped.discard(pacer)
            return True
        return False

    def release(self, pacer: str) -> None:
        """``pacer`` stops pacing (its recording ended): never waited for again, unless it acknowledges anew."""
        self._acknowledged.pop(pacer, None)
        self._dropped.discard(pacer)
        self._waiting_since.pop(pacer, None)

    def holding(self, step: int) -> list:
        """The pacers that step ``step`` would wait for (behind step - window), in name order."""
        floor = step - self.window
        return sorted(name for name, taken in self._acknowledged.items()
                      if taken < floor and name not in self._dropped)

    def may_publish(self, step: int, now: float) -> bool:
        """True if step ``step`` may go out now. A False starts (or continues) the wait on the pacers holding it,
        whose time ``overdue`` judges. Called for every step: the common answer (nobody behind) is the cheap one."""
        if step != self._asked:
            self._asked = step
            self._waiting_since = {}
        floor = step - self.window
        if all(taken >= floor or name in self._dropped for name, taken in self._acknowledged.items()):
            self._waiting_since = {}
            return True
        holding = self.holding(step)
        if not self._waiting_since:
            self.waits += 1
        for name in holding:
            self._waiting_since.setdefault(name, now)
        for name in list(self._waiting_since):
            if name not in holding:
                del self._waiting_since[name]
        return False

    def overdue(self, now: float) -> list:
        """Pacers that have held the step asked about for longer than ``timeout_s``: dropped from now on (until they
        catch up); returns their names (to report), each once."""
        late = sorted(name for name, since in self._waiting_since.items() if now - since > self.timeout_s)
        for name in late:
            self._dropped.add(name)
            del self._waiting_since[name]
        self.dropped_total += len(late)
        return late

    def waited(self, now: float) -> float:
        """How long the step asked about has waited for its pacers so far (wall s; 0 when it does not wait)."""
        return max((now - since for since in self._waiting_since.values()), default=0.0)

    def restart(self) -> None:
        """A new episode (the simulator's reset): every pacer counts as having taken nothing of it."""
        for name in self._acknowledged:
            self._acknowledged[name] = NOTHING_TAKEN
        self._dropped.clear()
        self._waiting_since = {}
        self._asked = 0


class PacerProgress:
    """The pacer's side: from the stamps each paced stream delivers, the stamp to acknowledge and when.

    The acknowledged stamp is the lowest of the streams' latest stamps, over the streams that have delivered anything
    (a stream that is recorded but not published, such as a wrench nobody sends, does not hold the run). A stream's
    latest stamp is its last message's, not the highest seen: a stamp that goes back is a new episode. The pacer does
    not know the control rate, so it counts steps by the messages of its lead stream (the first of ``streams``, one
    message a step). An acknowledgement goes out (``take`` returns the stamp):

    - at the first complete stamp, and at once when it goes back;
    - once it has moved, after ``every`` lead messages;
    - from ``due``, called on a wall-clock timer, whenever it has moved: a simulator held by this pacer publishes
      nothing more, so no further lead message would trigger it."""

    def __init__(self, streams, every: int = 10):
        streams = tuple(streams)
        if not streams:
            raise ConfigurationError('a pacer needs at least one paced stream')
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ConfigurationError(f'acknowledgement period must be an integer number of steps >= 1, got {every!r}')
        self._latest = dict.fromkeys(streams)
        self._lead = streams[0]
        self.every = every
        self._lead_since = 0
        self.acknowledged = NOTHING_TAKEN

    @property
    def streams(self) -> tuple:
        return tuple(self._latest)

    def complete(self) -> int:
        """The latest stamp every stream that delivered anything has delivered (NOTHING_TAKEN before any)."""
        taken = [stamp for stamp in self._latest.values() if stamp is not None]
        return min(taken) if taken else NOTHING_TAKEN

    def take(self, stream, stamp_ns: int):
        """Note that ``stream`` delivered ``stamp_ns``; returns the stamp to acknowledge now, or None. Called for every
        message the pacer takes, so the lowest stamp is only worked out when an acknowledgement may be due."""
        latest = self._latest
        previous = latest.get(stream, _NOT_PACED)
        if previous is _NOT_PACED:
            return None
        latest[stream] = stamp_ns
        if stream == self._lead:
            self._lead_since += 1
        acknowledged = self.acknowledged
        if previous is not None and stamp_ns < previous:  # a stream went back: a new episode, maybe
            complete = self.complete()
            if complete < acknowledged:
                return self._acknowledge(complete)
        if acknowledged == NOTHING_TAKEN or self._lead_since >= self.every:
            complete = self.complete()
            if complete > acknowledged:
                return self._acknowledge(complete)
        return None

    def due(self):
        """The stamp to acknowledge if the complete stamp moved since the last acknowledgement, else None."""
        complete = self.complete()
        return self._acknowledge(complete) if complete != self.acknowledged else None

    def _acknowledge(self, complete: int) -> int:
        self.acknowledged = complete
        self._lead_since = 0
        return complete


def step_of_stamp(stamp_ns: int, rate_hz: float) -> int:
    """The step of a stamp (t_k = k / rate), the nearest one; a stamp before 0 is NOTHING_TAKEN."""
    if stamp_ns < 0 or not math.isfinite(rate_hz) or rate_hz <= 0.0:
        return NOTHING_TAKEN
    return round(stamp_ns * rate_hz / 1e9)
