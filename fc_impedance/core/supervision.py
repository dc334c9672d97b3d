"""The controller's supervisor: what every joint state must pass, the faults, the fallbacks and their ends.

``Supervisor`` is the part of ``fc_impedance.core.controller.ImpedanceController`` that judges its inputs; it is a
base class of it (they share the controller's state) so that the step and its guards read as two files.

States (``on_state``; the node's codec has already refused unreadable ones, see ``reject_state``):
- a stamp older than the last one answered is refused ('stamp_back'; t = 0 too: an episode begins only through
  ``reset``, never from a stamp); one that leads the clock by more than ``joint_states.max_lead_s`` (at least two
  periods) is refused ('stamp_jump');
- the stamp last answered again: the same state is a duplicate (its answer is sent again once, RESEND_AFTER_S after
  it: the answer was evidently lost, e.g. discovery had matched one direction only), a different one is a second
  source;
- on sim time, a stamp off the control-rate grid is a second source too. A second source of our joints is never
  used, counted and reported with the topic's publishers; ``joint_states.second_source`` fault (the default: safe
  state until ``reset_fault``) or ignore.
- the age of a state (clock - stamp) against the delay the gains tolerate, judged over a window (LatencyJudge): a
  sustained or growing delay latches the safe state (``safe_state`` hold: the model's gravity minus joint damping;
  zero: no effort) until ``reset_fault`` or ``latency.recover_steps`` young states in a row; ``latency.check`` false
  only reports.
- no valid state for ``state_timeout_s`` (wall, ``tick``): stale, no command until states return; the laws then start
  over from them (one period of integration, the rate limit from the first new command).
Hogan's sensor: a step that waits longer than ``wrench.timeout_s`` (wall, ``tick``) for the wrench with its stamp, or
a non-finite wrench, switches to ``wrench.fallback`` (force_cancel: the paper's sensorless law; none: no command) at
that very step; with ``wrench.recover`` the step after a valid wrench is Hogan's again, else ``reset_fault`` or a
mode change ends the fallback. The wait counts only the wall time this process was running: a gap between two
``tick`` calls counts as TICK_CREDIT_S at most, because a process that was not scheduled (a busy machine) could not
have received the wrench either, and the wrench it then finds waiting is not late.
"""

import math
from dataclasses import dataclass

#: A repeated stamp this long (wall s) after its answer means the answer was lost: send it again.
RESEND_AFTER_S = 0.5
#: References and wrenches kept for states still to come (sim time).
REFERENCE_BUFFER = 64
#: The laws integrate at most this many periods at once (a longer gap in the states is not time they have seen).
MAX_ADVANCE_PERIODS = 5.0
#: Before the first wrench of a stream arrives, a step waits at least this long for it (wall s): discovery may still
#: be matching the sensor's publisher (a mode switch to hogan, another process).
WRENCH_FIRST_TIMEOUT_S = 2.0
#: A gap between two ``tick`` calls counts this long at most (wall s) in the wait for a wrench: the node ticks every
#: 10 ms, so a longer gap means the process itself was not running.
TICK_CREDIT_S = 0.02
#: Rejections, saturations and singular steps keep the health at WARN this long after the last one (wall s).
HEALTH_MEMORY_S = 2.0
#: Joint-state rejection kinds (the counters in the status).
REJECTION_KINDS = ('names', 'partial', 'length', 'non_finite', 'unreadable', 'stamp_back', 'stamp_jump',
                   'second_source')


@dataclass(slots=True)
class Command:
    """What to publish for one step: the efforts answering the state stamped ``ns``.

    ``kind``: 'control' (a law's), 'safe' (the safe state's) or 'resend' (the last answer again); ``mode`` the law
    that computed it; ``estimate`` the sensorless wrench estimate of the step (force and moment, base frame) when
    one was asked for and the mode has one."""

    ns: int
    efforts: tuple
    kind: str
    mode: str
    estimate: tuple | None = None


class Throttle:
    """At most one report per ``period_s`` of the wall time it is given."""

    def __init__(self, period_s: float = 1.0):
        self.period_s = period_s
        self._last = -float('inf')

    def ready(self, now: float) -> bool:
        if now - self._last < self.period_s:
            return False
        self._last = now
        return True

    def reset(self) -> None:
        self._last = -float('inf')


def trim(table: dict) -> None:
    """Keep the newest half of a buffer keyed by stamp."""
    for old in sorted(table)[:-REFERENCE_BUFFER // 2]:
        del table[old]


class Supervisor:
    """The guards of the step (see the module docstring). Needs the controller's state; not used on its own."""

    wrench_first_timeout_s = WRENCH_FIRST_TIMEOUT_S

    def _init_supervision(self) -> None:
        self.rejected_states = 0
        self.rejections = dict.fromkeys(REJECTION_KINDS, 0)
        self.last_rejection = ''
        self.rejected_inputs = 0      # references and wrenches
        self.foreign_states = 0       # states with none of our joints (a shared topic): ignored
        self.second_source_states = 0
        self._last_reject_wall = -float('inf')
        self.fault = ''               # reason of the latched safe state ('' when none)
        self._fault_kind = ''         # 'latency' (recovers with young states) or 'second_source' (reset_fault)
        self._fault_detail = ''
        self.fault_since_ns = None
        self.latency_faults = 0
        self.safe_steps = 0
        self._young_streak = 0
        self.late_states = 0
        self.last_age_ns = 0
        self.max_age_ns = 0
        self.stale = False
        self.stale_episodes = 0
        self._last_valid_wall = None
        self.run_is_finished = False
        self.pending_mode = ''        # a switch to a wrench mode waiting for the first wrench of its stream
        self._pending_since = 0.0
        self.mode_switch_ns = None
        self.wrench_fallback = False
        self.wrench_fallbacks = 0
        self.wrench_fallback_since_ns = None
        self.wrench_fallback_reason = ''
        self.wrench_fallback_steps = 0
        self._wrench_back = False
        self._wrench_seen = False     # a wrench arrived on the current stream
        self._wrench_waited = 0.0     # the wall time the waiting state's step has run without its wrench (tick)
        self._last_tick_wall = None

    @property
    def tolerated_delay_steps(self) -> int:
        """Whole periods of state delay the gains of the law in use tolerate (the hogan fallback's when in it)."""
        return self.config.latency.tolerated['force_cancel' if self.wrench_fallback else self.active_mode]

    def _judge(self):
        return self.config.latency.judges['force_cancel' if self.wrench_fallback else self.active_mode]

    # ---- states ---------------------------------------------------------------------------------------------------
    def screen_stamp(self, ns: int, wall: float) -> bool:
        """The rules a stamp alone decides (stamp back, off the grid), for a state not yet read in full: False when
        it is refused (counted and reported here). Cheap: a flood of foreign stamps costs little."""
        last = self._last_ns
        if last is not None and ns < last:
            self._reject_stamp_back(ns, last, wall)
            return False
        if self.sim_time and self._grid_time(ns) is None:
            self._second_source(f'stamp {ns / 1e9:.9f} s is off the {self.config.rate:g} Hz grid of the state '
                                'source', wall)
            return False
        return True

    def on_state(self, ns: int, q, dq, clock_ns: int, wall: float):
        """A well-formed joint state of our joints (q, q' in joint order): the stamp rules, the latency check, then
        the step. Returns the Command to publish, or None."""
        last = self._last_ns
        if last is not None:
            if ns == last:
                state = (ns, q, dq)
                if self._answered_state is not None and state != self._answered_state:
                    self._second_source(f'a second, different state for t = {ns / 1e9:.6f} s, already answered',
                                        wall)
                    return None
                return self._duplicate(wall)
            if ns < last:
                self._reject_stamp_back(ns, last, wall)
                return None
        t = self._grid_time(ns)
        if t is None and self.sim_time:  # off the grid
            self._second_source(f'stamp {ns / 1e9:.9f} s is off the {self._rate:g} Hz grid of the state source',
                                wall)
            return None
        if clock_ns > 0 and ns - clock_ns > self.config.max_lead_ns:  # clock 0: no clock yet, nothing to compare
            self.reject_state('stamp_jump', f'joint state stamp {ns / 1e9:.6f} s is {(ns - clock_ns) / 1e9:.6g} s '
                                            f'ahead of the clock ({clock_ns / 1e9:.6f} s; at most '
                                            f'{self.config.max_lead_ns / 1e9:g} s)', wall)
            return None
        if self.stale:
            self._end_stale(ns)
        self._hold_state((ns, q, dq), t, wall)
        if clock_ns > 0 and (self._last_ns is not None or self.episodes == 1):  # after a reset the clock may still
            self._check_age(clock_ns - ns, ns)                                   # be the old episode's
        return self._try_step(wall)

    def _hold_state(self, state, t: float | None, wall: float) -> None:
        """Keep ``state`` (ns, q, q') as the one waiting for its step, at its grid time ``t`` (None: off the grid)."""
        self._last_valid_wall = wall
        if self._state is None or self._state[0] != state[0]:  # a copy of the waiting state (a lockstep re-send)
            self._state_wall = wall                             # keeps the wait for its wrench running from the first
            self._wrench_waited = 0.0
        self._state = state
        self._state_t = state[0] / 1e9 if t is None else t

    def _duplicate(self, wall: float):
        if wall - self._last_answer_wall >= RESEND_AFTER_S:
            self._last_answer_wall = wall
            self.resent_commands += 1
            return self._resend()
        self.ignored_duplicates += 1
        return None

    def _resend(self):
        return Command(self._last_ns, self._last_tau, 'resend', self.active_mode)

    def _reject_stamp_back(self, ns: int, last: int, wall: float) -> None:
        self.reject_state('stamp_back', f'joint state stamp {ns / 1e9:.6f} s is older than the last one answered '
                                        f'({last / 1e9:.6f} s); a new episode needs {self.name}/reset', wall)

    def reject_state(self, kind: str, reason: str, wall: float) -> None:
        """A joint state refused (``kind``: a key of REJECTION_KINDS): counted, reported once a second."""
        self.rejected_states += 1
        self.rejections[kind] += 1
        self.last_rejection = reason
        self._last_reject_wall = wall
        if self._throttles['state'].ready(wall):
            self._log('warn', f'rejected joint state ({kind}, {self.rejected_states} in all): {reason}')

    def foreign_state(self) -> None:
        """A state naming none of our joints: another broadcaster's on a shared topic, not an error."""
        self.foreign_states += 1

    def reject_input(self, what: str, reason: str, wall: float) -> None:
        """A reference or wrench refused: counted, reported once a second."""
        self.rejected_inputs += 1
        self._last_reject_wall = wall
        if self._throttles['input'].ready(wall):
            self._log('warn', f'rejected {what} ({self.rejected_inputs} inputs in all): {reason}')

    def _second_source(self, reason: str, wall: float) -> None:
        """Our joints from another publisher than the state source: never used; a fault unless told to ignore. A
        flood of them is counted; the text, the graph query and the report come once a second."""
        self.second_source_states += 1
        self.rejections['second_source'] += 1
        self.rejected_states += 1
        self._last_reject_wall = wall
        if not self._throttles['second_source'].ready(wall):
            return
        self.last_rejection = self._second_source_text(reason)
        if self._fault_kind == 'second_source':  # the latched reason, with the names as discovery gives them now
            self.fault = self._second_source_text(self._fault_detail, fault=True)
        if self.params['joint_states.second_source'] == 'ignore':
            self._log('warn', f'ignored joint state ({self.second_source_states} in all): {self.last_rejection}')
            return
        if not self.fault:
            self._fault_detail = reason
            self.fault = self._second_source_text(reason, fault=True)
            self._fault_kind = 'second_source'
            self.fault_since_ns = self._last_ns
            self._log('error', self.fault)
            self.status_changed = True

    def _second_source_text(self, reason: str, fault: bool = False) -> str:
        text = f'second source of {", ".join(self.model.joint_names)} on {self._describe_source()}: {reason}'
        return f'{text}: safe state ({self.params["safe_state"]}) until {self.name}/reset_fault' if fault else text

    # ---- latency --------------------------------------------------------------------------------------------------
    def _check_age(self, age_ns: int, ns: int) -> None:
        """The ages of the last states against the delay the gains tolerate (a sustained or growing delay goes to
        the safe state, one late state does not)."""
        age_ns = max(age_ns, 0)  # lockstep: /clock t_k follows state k
        self.last_age_ns = age_ns
        if age_ns > self.max_age_ns:
            self.max_age_ns = age_ns
        judge = self._judge()
        verdict = judge.judge(age_ns)
        self.late_states += verdict.late
        if not verdict.late:
            if self.fault and self.params['latency.recover_steps'] > 0 and self._fault_kind == 'latency':
                self._young_streak += 1
                if self._young_streak >= self.params['latency.recover_steps']:
                    self._clear_fault(f'{self._young_streak} states in a row younger than '
                                      f'{judge.bound_ns / 1e6:.3g} ms')
        else:
            self._young_streak = 0
        if not verdict.fault:
            return
        tolerated = self.tolerated_delay_steps
        reason = (f'joint state delay at t = {ns / 1e9:.4f} s: {verdict.fault}; the gains tolerate {tolerated} '
                  f'period(s) ({tolerated * self.period * 1e3:.3g} ms) at {self.config.rate:g} Hz')
        if not self.params['latency.check']:
            if self._throttles['behind'].ready(self._state_wall):
                self._log('warn', f'{reason} (latency.check is off: not acting)')
            return
        if not self.fault:
            recover = self.params['latency.recover_steps']
            until = f'{recover} young states in a row' if recover > 0 else f'{self.name}/reset_fault'
            self.fault = f"{reason}: safe state ({self.params['safe_state']}) until {until}"
            self._fault_kind = 'latency'
            self.fault_since_ns = ns
            self.latency_faults += 1
            self._log('error', self.fault)
            self.status_changed = True

    def _clear_fault(self, why: str) -> None:
        self._log('info', f'leaving the safe state ({why}): control resumes from the next state')
        self.fault = ''
        self._fault_kind = ''
        self._throttles['second_source'].reset()  # a second source still there faults again, at once
        self.fault_since_ns = None
        self._young_streak = 0
        self._restart = True
        for judge in self.config.latency.judges.values():
            judge.reset()

    def reset_fault(self) -> str:
        """Leave the latched safe state and the wrench fallback; what was cleared, in words."""
        cleared = []
        if self.fault:
            self._clear_fault('~/reset_fault')
            cleared.append('latency safe state')
        if self.wrench_fallback:
            self._end_wrench_fallback('~/reset_fault')
            cleared.append('wrench fallback')
        self.error = ''
        return f"cleared: {', '.join(cleared)}" if cleared else 'no fault to clear'

    # ---- the wrench -----------------------------------------------------------------------------------------------
    def on_wrench(self, ns: int, frame: str, values, wall: float):
        """A measured wrench (force and moment, 6 values, or the force alone) in the base frame or the tool frame
        (''/no frame: the base frame). A non-finite one is kept: the step it belongs to falls back at once."""
        if frame and frame not in (self.model.base_frame, self.model.tool_frame):
            self.reject_input('wrench', f'frame {frame!r} is neither the base frame {self.model.base_frame!r} nor '
                                        f'the tool frame {self.model.tool_frame!r}', wall)
            return None
        if len(values) != 6:
            values = (*values, *(0.0,) * (6 - len(values)))
        self._wrench_seen = True
        wrenches = self._wrenches
        self._wrench = wrenches[ns] = (frame, values)
        if len(wrenches) > REFERENCE_BUFFER:
            trim(wrenches)
        if (self.wrench_fallback and not self._wrench_back and ns > self.wrench_fallback_since_ns
                and math.isfinite(sum(values))):
            self._wrench_back = True
            if self.params['wrench.recover']:
                self._log('info', f'the wrench is back (t = {ns / 1e9:.6f} s): hogan again from its step')
        return self._try_step(wall) if self._state is not None else None

    def _start_wrench_fallback(self, ns: int, reason: str, wall: float) -> bool:
        """The force sensor failed for step ``ns``: fall back (True) or, with wrench.fallback none, do not (False)."""
        if self.params['wrench.fallback'] == 'none':
            if self.error != reason:
                self._log('error', f'{reason}; wrench.fallback is none: no command')
            self.error = reason
            return False
        self.wrench_fallback = True
        self.wrench_fallbacks += 1
        self.wrench_fallback_since_ns = ns
        self.wrench_fallback_reason = reason
        self._wrench_back = False
        self.config.estimator.reset()
        self._log('warn', f'{reason}: hogan falls back to force_cancel from t = {ns / 1e9:.6f} s'
                          f"{' until the wrench is back' if self.params['wrench.recover'] else ''}")
        self.status_changed = True
        return True

    def _end_wrench_fallback(self, why: str) -> None:
        if self.wrench_fallback:
            self._log('info', f'wrench fallback ends ({why})')
        self.wrench_fallback = False
        self._wrench_back = False
        self.wrench_fallback_since_ns = None
        self.wrench_fallback_reason = ''

    # ---- wall-clock checks ----------------------------------------------------------------------------------------
    def run_finished(self) -> None:
        """The plant finished its scenario: no states are expected, so their absence is not staleness (until the
        next episode)."""
        self.run_is_finished = True

    def tick(self, wall: float):
        """Wall-clock checks (lockstep time stands still while a step waits): the wrench a step waits for, stale
        states. Returns the Command of a step that falls back, or None."""
        command = None
        state = self._state
        timeout = self.params['wrench.timeout_s']
        if not self._wrench_seen:
            timeout = max(timeout, self.wrench_first_timeout_s)
        since = self._state_wall if self._last_tick_wall is None else max(self._last_tick_wall, self._state_wall)
        self._last_tick_wall = wall
        self._wrench_waited += min(max(wall - since, 0.0), TICK_CREDIT_S)
        if (state is not None and self._law.needs_wrench and not self.wrench_fallback and not self.fault
                and self._wrench_waited > timeout):
            ns = state[0]
            has_reference = (ns in self._references) if self.sim_time else self._reference is not None
            if has_reference and self._start_wrench_fallback(
                    ns, f'no wrench for t = {ns / 1e9:.6f} s within {timeout:g} s', wall):
                command = self._try_step(wall)
        limit = self.params['state_timeout_s']
        if (limit > 0.0 and not self.stale and not self.run_is_finished and self._last_valid_wall is not None
                and wall - self._last_valid_wall > limit):
            self._go_stale(wall - self._last_valid_wall)
        return command

    def _go_stale(self, idle_s: float) -> None:
        self.stale = True
        self.stale_episodes += 1
        self._state = None
        last = '' if self._last_ns is None else f' (last answered t = {self._last_ns / 1e9:.6f} s)'
        self._log('warn', f'no valid joint state for {idle_s:.3g} s{last}: not commanding until they return')
        self.status_changed = True

    def _end_stale(self, ns: int) -> None:
        self.stale = False
        if self.sim_time and self._last_ns is not None and (round(ns * self._steps_per_ns)
                                                            == round(self._last_ns * self._steps_per_ns) + 1):
            # The next step of the plant's time: only the wall clock moved (a lockstep run on a stalled machine);
            # the laws go on as if nothing had happened, as the offline run does.
            self._log('info', f'joint states are back (t = {ns / 1e9:.6f} s), the step after the last answered: '
                              'control goes on')
            return
        self._restart = self._restart_limiter = True
        self._log('info', f'joint states are back (t = {ns / 1e9:.6f} s): control starts over from them')
