"""The simulator's side of the loop without ROS: when to publish a step, which command to apply, when to give up.

``StepProtocol`` decides; the simulator node (``fc_sim.nodes.simulator_node``) publishes, steps the plant and reports.
Time is given (``now``: monotonic wall seconds), never read, so every rule is testable without a graph.

Start-up, both timings: WAITING until /joint_states has ``wait_for_subscribers`` matched subscriptions and the command
topic a matched publisher; then HANDSHAKE: step 0 is published and re-sent every RESEND_PERIOD_S until a command
arrives (discovery may have matched one direction only). The first command is held until every subscriber has
acknowledged step 0 (a reader that matches late loses what came before it), at most START_ACK_TIMEOUT_S after step 0
first went out. No controller within ``startup_timeout_s``, or no command for step 0 within ``lockstep_timeout_s``,
fails the run.

Lockstep (and the first ``realtime_warmup_s`` of real time): each step applies one command and publishes the next. A
step unanswered for PENDING_RESEND_S is re-sent, as often, until ``lockstep_timeout_s``: a controller restarted
mid-run, or a state lost in a flood, gets it again. That is safe once the controller tags its answers (it never gets
a step applied twice); for a controller that does not tag, only after its publisher left and came back.

Commands from one controller: the controller tags each command with the stamp of the state it answers. A step applies
one answer newer than the last one applied (the pending step's own; an older state's under an injected delay) or
a fault injector's hold for the pending step; an answer applied already is stale (a re-sent one); an untagged command
once paired, or one tagged for a step not yet published, is another publisher's: foreign, never applied. A controller
that tags nothing is applied as it comes (nothing tells two such publishers apart).

Pacing (lockstep): a step is published only once every pacer (a recorder that must lose nothing) has taken the
step ``pacing_window`` before it (``fc_sim.core.pacing``); the step then waits, "held for pacers", and its wait for
the controller starts when it goes out. A pacer silent for ``pacing_timeout_s`` while it holds a step is dropped.

Real time: a wall-clock timer steps the plant with the last command held; a command older than ``command_timeout_s``
is stale, and the plant then gets ``command_fallback`` (reported once per timeout episode).
"""

import math
from collections import deque

import numpy as np

from fc_impedance.core.stamps import step_stamp_ns
from fc_impedance.core.supervision import Throttle
from fc_sim.core.pacing import LockstepPacing, step_of_stamp

#: Re-send period of step 0 during the start-up handshake (wall s).
RESEND_PERIOD_S = 0.1
#: Lockstep, running: a step unanswered this long (wall s) is re-sent, as often, until lockstep_timeout_s.
PENDING_RESEND_S = 0.25
#: The run starts once every subscriber acknowledged step 0, or this long (wall s) after it was first published.
START_ACK_TIMEOUT_S = 5.0
#: After a reset, commands arriving within this time are from the old episode and are dropped (wall s).
RESET_QUIET_S = 0.1
#: Latency samples kept (the most recent; real time).
LATENCY_SAMPLES = 100_000
#: How long a foreign command or a rejection keeps the health at WARN (ERROR for a foreign one in real time), wall s.
REPORT_MEMORY_S = 2.0
#: Health levels (the node maps them onto diagnostic_msgs/DiagnosticStatus).
OK, WARN, ERROR = 'ok', 'warn', 'error'

WAITING, HANDSHAKE, RUNNING, FINISHED, FAILED = 'waiting', 'handshake', 'running', 'finished', 'failed'


class StepProtocol:
    """See the module docstring. ``params``: the simulator's resolved parameters (SIMULATOR_SPECS); ``log(level,
    text)`` (level 'info', 'warn' or 'error') takes what the run reports, throttled where a flood could repeat it;
    ``describe_publishers()`` names the command topic's publishers for those reports."""

    def __init__(self, params: dict, now: float, log=None, describe_publishers=None):
        self._log = log or (lambda level, text: None)
        self._describe_publishers = describe_publishers or (lambda: '')
        self._throttles = {'reject': Throttle(), 'foreign': Throttle()}
        self.params = params
        self.timing = params['timing']
        self.lockstep = self.timing == 'lockstep'
        self.rate = params['control_rate_hz']
        self.period = 1.0 / self.rate
        self.joints = len(params['joint_names'])
        self.warmup_steps = 0 if self.lockstep else int(round(params['realtime_warmup_s'] * self.rate))
        #: Lockstep: no step more than pacing_window ahead of a pacer; real time waits for none.
        self.pacing = (LockstepPacing(params['pacing_window'], params['pacing_timeout_s']) if self.lockstep
                       else None)
        self.reset(now, quiet=False)

    @property
    def steps(self) -> int:
        """Steps of the scenario (0: unlimited)."""
        return int(round(self.params['duration_s'] * self.rate))

    def reset(self, now: float, quiet: bool = True) -> None:
        """Back to step 0 and the handshake (an episode over); commands of the old one are dropped for a moment."""
        self.k = 0
        self.phase = WAITING
        self.paused = False
        self.error = ''
        self.applied = (0.0,) * self.joints
        self.held = None               # lockstep: a command received while paused
        self.created = now
        self.not_before = now + RESET_QUIET_S if quiet else 0.0
        self.first_sent = self.last_sent = self.last_publish = self.step_since = 0.0
        self.pending_resends = 0       # re-sends of the current step (a controller restarted mid-run)
        self.held_for_pacers = False   # step k is advanced to but not published: a pacer is behind
        if self.pacing is not None:
            self.pacing.restart()
        self.waiting_episodes = 0
        self.resends = 0
        self._command_publishers = 0   # matched on the command topic at the last check
        self._controller_left = False  # they changed since the last answered step
        # Real time.
        self.command = (0.0,) * self.joints
        self.command_time = 0.0
        self.fresh = False
        self.answered = True
        self.in_timeout = False
        self.timeout_since_k = 0
        self.ticks = self.missed_cycles = self.command_timeouts = 0
        self.latencies_ns = deque(maxlen=LATENCY_SAMPLES)
        self.last_publish_ns = 0
        # Commands.
        self.commands = self.ignored_commands = self.rejected_commands = 0
        self.last_rejection = ''
        self.paired = False            # a tagged command was applied
        self.gated_command = None      # the first command, held until every subscriber has step 0
        self.gate_warned = False
        self.start_gate_waits = 0
        self.last_answer_ns = -1       # stamp the last applied answer was tagged with
        self.foreign_commands = 0
        self.stale_commands = 0
        self.last_foreign = None       # (tag, pending stamp) of the last foreign command
        self.foreign_reported = False  # the last one was reported (the reports of a flood are throttled)
        self.last_reject_wall = self.last_foreign_wall = -math.inf
        self.started_wall = self.finished_wall = None
        self.started = self.ticks_from_now = False

    # ---- phases ---------------------------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.phase in (FINISHED, FAILED)

    @property
    def finished(self) -> bool:
        return self.phase == FINISHED

    @property
    def failed(self) -> bool:
        return self.phase == FAILED

    @property
    def steps_on_commands(self) -> bool:
        """Each step waits for its command (lockstep, and the real-time warm-up)."""
        return self.lockstep or self.k < self.warmup_steps

    def fail(self, message: str) -> None:
        self.error = message
        self.phase = FAILED

    def published(self, now: float, now_ns: int) -> None:
        """Step k went out (state, wrench, clock)."""
        self.last_publish = now
        self.last_publish_ns = now_ns
        self.answered = False

    def stepped(self, tau, now: float) -> bool:
        """Step k was applied with ``tau``: on to the next. True when that step may go out now; False when it is
        held for the pacers (``on_progress`` and ``supervise`` release it)."""
        self.applied = tau
        self.k += 1
        self.step_since = now  # a new step: its wait (lockstep timeout, re-sends) starts now
        self._controller_left = False
        if self.pending_resends:
            self._log('info', f'step {self.k - 1} answered after {self.pending_resends} re-send(s): running')
        self.pending_resends = 0
        if self.pacing is not None and not self.pacing.may_publish(self.k, now):
            self.held_for_pacers = True
            return False
        return True

    def going_out(self, now: float) -> tuple:
        """Step k goes out now. Returns (finished, start_ticks): the run reached its end (its final state is this
        step's); the real-time warm-up just ended (the wall-clock timer takes over)."""
        finished = bool(self.steps and self.k >= self.steps)
        if finished:
            self.phase = FINISHED
            self.finished_wall = now
            self._log('info', f'finished at t = {self.k * self.period:.6g} s after {self.k} steps{self.pacing_text()}')
        return finished, (not finished and self.warmup_steps > 0 and self.k == self.warmup_steps)

    # ---- pacing ---------------------------------------------------------------------------------------------------
    def on_progress(self, pacer: str, stamp_ns: int, released: bool) -> bool:
        """A pacer's acknowledgement (or its release). True when a dropped pacer has caught up (to report)."""
        if released:
            self.pacing.release(pacer)
            return False
        caught_up = self.pacing.acknowledge(pacer, step_of_stamp(stamp_ns, self.rate))
        if caught_up:
            self._log('info', f'pacer {pacer} has caught up: the run waits for it again')
        return caught_up

    def release_held(self, now: float) -> tuple:
        """(pacers dropped now for their silence, True if the held step may go out now)."""
        dropped = self.pacing.overdue(now)
        for name in dropped:
            self._log('warn', f'pacer {name} took no step for {self.pacing.timeout_s:g} s while step {self.k} waited '
                              'for it: going on without it (it may lose messages)')
        if self.held_for_pacers and self.pacing.may_publish(self.k, now):
            self.held_for_pacers = False
            self.step_since = now  # the wait for the controller starts now
            return dropped, True
        return dropped, False

    def pacing_text(self) -> str:
        """'' or what the run waited for pacers, for the final log line."""
        pacing = self.pacing
        if pacing is None or not pacing.waits:
            return ''
        return (f'; {pacing.waits} step(s) waited for pacers ({", ".join(pacing.pacers) or "none left"}, '
                f'{pacing.dropped_total} dropped)')

    def start_running(self, now: float, command_publishers: int) -> bool:
        """The first command arrived: RUNNING. True when the wall-clock timer starts now (real time, no warm-up)."""
        self.phase = RUNNING
        self.started_wall = now
        self._command_publishers = command_publishers
        return self.timing == 'realtime' and not self.warmup_steps

    def start_ticks(self, now: float) -> None:
        """Real time from here: the last command applied is held until the next one arrives."""
        self.command = self.applied
        self.command_time = now
        self.fresh = True

    # ---- the supervisor (a wall-clock timer) ----------------------------------------------------------------------
    def supervise(self, now: float, subscribers: int, command_publishers: int, step_zero_acked) -> str:
        """What the start-up, the handshake and a waiting lockstep step need now: 'publish' (step k, first time or
        again), 'start' (apply the gated first command), 'pacers' (step k is held for the pacers: ``release_held``),
        'fail' (``error`` says why) or ''."""
        params = self.params
        if self.phase == WAITING:
            if now < self.not_before:
                return ''
            if subscribers >= params['wait_for_subscribers'] and command_publishers >= 1:
                self.phase = HANDSHAKE
                self.first_sent = self.last_sent = now
                return 'publish'
            limit = params['startup_timeout_s']
            if limit > 0.0 and now - self.created > limit:
                self.fail(f"no controller matched within {limit:g} s: /joint_states has {subscribers} of the "
                          f"{params['wait_for_subscribers']} subscriber(s) it waits for, /effort_controller/commands "
                          f'{command_publishers} publisher(s)')
                return 'fail'
            return ''
        limit = params['lockstep_timeout_s']
        if self.phase == HANDSHAKE:
            if self.gated_command is not None and self.step_zero_delivered(now, step_zero_acked):
                return 'start'
            if now - self.first_sent > limit:
                self.fail(f'no command on /effort_controller/commands for step 0 (t = 0 s) within {limit:g} s of '
                          f'publishing it ({self.resends} re-sends): is the controller running and getting '
                          '/joint_states and /reference?')
                return 'fail'
            if now - self.last_sent >= RESEND_PERIOD_S:
                self.last_sent = now
                self.resends += 1
                return 'publish'
            return ''
        if self.phase == RUNNING and self.held_for_pacers:
            return 'pacers'  # not timed while a pacer holds the step: release_held judges the pacers
        if self.phase == RUNNING and self.steps_on_commands and not self.paused:
            waited = now - self.step_since
            if waited > limit:
                self.fail(f'no command on /effort_controller/commands for step {self.k} (t = '
                          f'{self.k * self.period:.6g} s) within {limit:g} s ({self.pending_resends} re-sends): the '
                          'controller stopped answering')
                return 'fail'
            if ((self._rejoined(command_publishers) or self.paired) and waited >= PENDING_RESEND_S
                    and now - self.last_publish >= PENDING_RESEND_S):
                if not self.pending_resends:
                    self.waiting_episodes += 1
                    self._log('warn', f'no command for step {self.k} (t = {self.k * self.period:.6g} s) for '
                                      f'{waited:.2f} s: re-sending it until a controller answers (at most {limit:g} s)')
                self.pending_resends += 1
                self.resends += 1
                return 'publish'
        return ''

    def _rejoined(self, command_publishers: int) -> bool:
        """True once a command publisher joined since the last answered step, or they dropped and came back (a
        controller restarted: after kill -9 the old one stays matched until its DDS lease ends, so a change of the
        count is the sign that counts)."""
        if command_publishers != self._command_publishers:
            self._controller_left = True
        self._command_publishers = command_publishers
        return self._controller_left and command_publishers > 0

    def step_zero_delivered(self, now: float, acked) -> bool:
        """Every matched subscriber acknowledged step 0 (``acked()``), or the start gate timed out."""
        if acked():
            return True
        if now - self.first_sent < START_ACK_TIMEOUT_S:
            self.start_gate_waits += 1
            return False
        self.gate_warned = True
        return True

    # ---- commands -------------------------------------------------------------------------------------------------
    def judge_command(self, data: tuple, tag, now: float, step_zero_acked, command_publishers) -> str:
        """What to do with a command: 'apply' (step k now), 'hold' (paused: applied on resume), 'store' (real time:
        held from the next tick), 'gate' (kept until step 0 is delivered), 'reject' (``last_rejection``), 'foreign',
        'stale' or 'ignore'. ``started`` tells that this command started the run (and ``ticks_from_now`` that the
        wall-clock timer starts with it). ``step_zero_acked()`` and ``command_publishers()`` ask the graph, only
        when the handshake needs them (not for every command of the run)."""
        self.started = self.ticks_from_now = False
        if len(data) != self.joints:
            return self.reject(f'{len(data)} values on /effort_controller/commands (need {self.joints}, joint order '
                               'of joint_names)', now)
        if not math.isfinite(sum(data)):
            return self.reject(f'non-finite effort {list(data)} on /effort_controller/commands', now)
        if self.phase == HANDSHAKE and not self.step_zero_delivered(now, step_zero_acked):
            self.gated_command = (data, tag)
            return 'gate'
        if tag is not None or self.paired:
            expected = step_stamp_ns(self.k, self.rate)
            if tag is None or tag[1] > expected:
                self.foreign_commands += 1
                self.last_foreign = (tag, expected)
                self.last_foreign_wall = now
                self.foreign_reported = self._throttles['foreign'].ready(now)
                if self.foreign_reported:
                    text = self.foreign_text(self._describe_publishers())
                    if self.lockstep:
                        self._log('warn', f'ignored {self.foreign_commands} foreign command(s): {text}')
                    else:
                        self._log('error', f'fault: a second publisher commands the arm ({self.foreign_commands} '
                                           f'foreign command(s) ignored): {text}')
                return 'foreign'
            kind, stamp = tag
            if self.steps_on_commands and ((stamp <= self.last_answer_ns) if kind == 'answer' else
                                           (stamp != expected)):
                self.stale_commands += 1
                return 'stale'
            if kind == 'answer':
                self.last_answer_ns = stamp
            self.paired = True
        if self.phase == HANDSHAKE:
            self.started = True
            self.ticks_from_now = self.start_running(now, command_publishers())
            if self.gate_warned:
                self._log('warn', 'step 0 not acknowledged by every subscriber of /joint_states within the start '
                                  'gate: starting; a late subscriber may miss the first steps')
            warmup = (f' (the first {self.warmup_steps} steps on their commands, then on the wall clock)'
                      if self.warmup_steps else '')
            self._log('info', f'first command after {self.resends} re-send(s) of step 0: running{warmup}')
        elif self.phase != RUNNING:
            self.ignored_commands += 1
            return 'ignore'
        self.commands += 1
        if self.steps_on_commands:
            if self.paused:
                self.held = data
                return 'hold'
            return 'apply'
        return 'store'

    def reject(self, reason: str, now: float) -> str:
        """A command refused (malformed, or bytes nothing can read): counted, remembered for the health."""
        self.rejected_commands += 1
        self.last_rejection = reason
        self.last_reject_wall = now
        if self._throttles['reject'].ready(now):
            then = f'still waiting for the command of step {self.k}' if self.steps_on_commands else 'holding the last'
            self._log('warn', f'rejected command ({self.rejected_commands} in all): {reason}; {then}')
        return 'reject'

    def store(self, data: tuple, now: float, now_ns: int) -> bool:
        """Real time: the command to hold from the next tick. True when it ends a command timeout."""
        if not self.answered:
            self.latencies_ns.append(now_ns - self.last_publish_ns)
            self.answered = True
        self.command = data
        self.command_time = now
        self.fresh = True
        ended, self.in_timeout = self.in_timeout, False
        if ended:
            self._log('info', 'commands are back')
        return ended

    def tick(self, now: float) -> str:
        """Real time, one period: 'command' (apply ``command``), 'timeout' (the command just went stale: apply the
        fallback, report once), 'fallback' (still stale) or '' (paused, or not running)."""
        if self.paused or self.phase != RUNNING:
            return ''
        self.ticks += 1
        if not self.fresh:
            self.missed_cycles += 1
        self.fresh = False
        if now - self.command_time <= self.params['command_timeout_s']:
            return 'command'
        if self.in_timeout:
            return 'fallback'
        self.in_timeout = True
        self.command_timeouts += 1
        self.timeout_since_k = self.k
        self._log('error', f"no command on /effort_controller/commands since step {self.k} (t = "
                           f"{self.k * self.period:.6g} s; timeout {self.params['command_timeout_s']:g} s): fallback "
                           f'{self.fallback_text()} active until commands return')
        return 'timeout'

    def pause(self, pause: bool, now: float):
        """Pause or resume; on resume, the command held meanwhile (lockstep) to apply, else None."""
        self.paused = pause
        if pause:
            return None
        self.last_publish = self.step_since = now  # the lockstep timeout restarts
        self.command_time = now  # real time: the held command is not stale
        held, self.held = self.held, None
        return held

    # ---- when the commands stop (real time) ------------------------------------------------------------------------
    def fallback_text(self) -> str:
        kind = self.params['command_fallback']
        if kind == 'zero':
            return 'zero (no torque, on request)'
        text = (f"{kind} (the plant's gravity minus {self.params['command_fallback_damping']:g} N m s/rad of joint "
                'damping')
        if kind == 'position':
            text += f", a {self.params['command_fallback_stiffness']:g} N m/rad spring to the posture at the timeout"
        return text + ')'

    def fallback_torque(self, q, dq, holding, posture) -> tuple:
        """What a real arm's controller does when its commands stop: hold it against its own gravity (``holding``,
        the plant's), damped, and with ``position`` also sprung to ``posture`` (where the commands stopped)."""
        params = self.params
        if params['command_fallback'] == 'zero':
            return (0.0,) * self.joints
        tau = np.asarray(holding, dtype=float) - params['command_fallback_damping'] * np.asarray(dq, dtype=float)
        if params['command_fallback'] == 'position':
            tau = tau - params['command_fallback_stiffness'] * (np.asarray(q) - np.asarray(posture))
        return tuple(tau.tolist())

    # ---- status ---------------------------------------------------------------------------------------------------
    def foreign_text(self, publishers: str) -> str:
        """The last foreign command ('' before any), with the command topic's ``publishers`` as the graph names them."""
        if self.last_foreign is None:
            return ''
        tag, expected = self.last_foreign
        what = ('a command without the step tag while paired with a controller that tags them' if tag is None
                else f'a command for t = {tag[1] / 1e9:.6g} s, a step not yet published (now {expected / 1e9:.6g} s)')
        return f'{what}; /effort_controller/commands has {publishers}'

    def status_values(self, now: float, publishers: str = '') -> dict:
        values = {
            'state': 'paused' if self.paused and not self.done else self.phase, 'timing': self.timing,
            'step': self.k, 'sim_time_s': self.k * self.period, 'steps': self.steps, 'commands': self.commands,
            'ignored_commands': self.ignored_commands, 'rejected_commands': self.rejected_commands,
            'last_rejection': self.last_rejection, 'resends': self.resends, 'start_gate_waits': self.start_gate_waits,
            'pending_resends': self.pending_resends, 'waiting_episodes': self.waiting_episodes,
            'paired': self.paired, 'foreign_commands': self.foreign_commands, 'stale_commands': self.stale_commands,
            'last_foreign_command': self.foreign_text(publishers),
        }
        if self.pacing is not None:
            values.update(pacers=len(self.pacing.pacers), pacing_waits=self.pacing.waits,
                          pacers_dropped=self.pacing.dropped_total)
        if self.timing == 'realtime':
            values.update(ticks=self.ticks, missed_cycles=self.missed_cycles, command_timeouts=self.command_timeouts,
                          in_command_timeout=self.in_timeout)
            if self.done:  # percentiles sort every sample: only once, at the end
                latency = self.latency_stats_us()
                values.update(latency_p50_us=round(latency['p50'], 1), latency_p99_us=round(latency['p99'], 1),
                              latency_max_us=round(latency['max'], 1))
        if self.started_wall is not None:
            end = self.finished_wall if self.finished_wall is not None else now
            values['steps_per_s'] = round(self.k / max(end - self.started_wall, 1e-9), 1)
        return values

    def health(self, now: float, publishers: str = ''):
        """(level, message, values): the worst current condition first."""
        if self.phase == FAILED:
            level, message = ERROR, f'failed: {self.error}'
        elif self.in_timeout:
            level, message = WARN, (f'no command since step {self.timeout_since_k}: fallback {self.fallback_text()} '
                                    'active')
        elif self.held_for_pacers and self.pacing.waited(now) > 1.0:
            level, message = WARN, (f'step {self.k} waits for pacer(s) {", ".join(self.pacing.holding(self.k))} '
                                    f'({self.pacing.waited(now):.1f} s)')
        elif self.pending_resends and self.phase == RUNNING:
            level, message = WARN, (f'waiting for the command of step {self.k} (t = {self.k * self.period:.6g} s): '
                                    f're-sent {self.pending_resends} time(s)')
        elif now - self.last_foreign_wall < REPORT_MEMORY_S:
            level = WARN if self.lockstep else ERROR  # real time: another node is trying to command the arm
            message = f'{self.foreign_commands} foreign command(s) ignored; last: {self.foreign_text(publishers)}'
        elif now - self.last_reject_wall < REPORT_MEMORY_S:
            level, message = WARN, f'{self.rejected_commands} command(s) rejected; last: {self.last_rejection}'
        else:
            level, message = OK, 'paused' if self.paused and not self.done else self.phase
        return level, message, self.status_values(now, publishers)

    # ---- statistics -----------------------------------------------------------------------------------------------
    def latency_stats_us(self) -> dict:
        """p50, p99 and max of the state -> command latency (real time), microseconds."""
        values = sorted(self.latencies_ns)
        if not values:
            return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'samples': 0}

        def pick(fraction):
            return values[min(len(values) - 1, int(round(fraction * (len(values) - 1))))] / 1000.0
        return {'p50': pick(0.5), 'p99': pick(0.99), 'max': values[-1] / 1000.0, 'samples': len(values)}
