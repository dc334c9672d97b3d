"""Fault injection for one message stream of the loop: the pure logic of the ``fault_injector`` node.

``FaultInjector.push(sample)`` takes the stream's messages in arrival order (one joint state or one wrench per
control step) and returns what to forward in their place. Faults, each with its own rate and its own random stream
(so that changing one rate does not change where the others strike), all inside the window [start, end) of message
stamps:

- drop: the message is not forwarded.
- delay: forwarded ``delay_steps`` messages later, with its own (old) stamp, so the consumer can measure its age.
  The first ``delay_steps`` messages of the window have no predecessor that old: nothing is forwarded for them.
  Leaving the window, the messages still held are dropped (they are stale) and the current one goes through.
- reorder: held back one message, then forwarded after the next one (which the consumer sees first).
- duplicate: forwarded twice.
- corrupt: forwarded with one defect drawn from ``corruptions``: ``nan`` (a position / the force), ``inf`` (a velocity
  / the force), ``length`` (one position fewer than names), ``names`` (an unknown joint instead of the second one),
  ``stamp_back`` (older than the last forwarded stamp, but not t = 0, which means a restart), ``stamp_jump``
  (1000 s in the future). Wrench samples know only ``nan`` and ``inf``.
- noise: Gaussian noise of ``noise_std`` on the positions (joint states, rad) or on the force (wrenches, N).

``Output.hold`` is True when no valid new message goes out for this step (dropped, still in the delay line, held
for a reorder, or corrupted): in lockstep nothing would answer the simulator for this step, so the node publishes
the command the simulator applied last (zero-order hold, what a real actuator does without a new command; what the
simulator itself does in real time). A message with the stamp of the previous one (the simulator's start-up
re-sends) is not a new step: ``push`` returns the previous decision again with ``repeat`` set.
"""

import math
import random
from collections import deque
from dataclasses import dataclass, field, replace

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import JOINT_NAMES_SPEC, JOINTS_ALIAS_SPEC, ParameterSpec

STATE_CORRUPTIONS = ('nan', 'inf', 'length', 'names', 'stamp_back', 'stamp_jump')
WRENCH_CORRUPTIONS = ('nan', 'inf')
#: Name put in place of a joint by the ``names`` corruption.
UNKNOWN_JOINT = 'unknown_joint'
#: How far ahead the ``stamp_jump`` corruption puts a stamp (ns).
STAMP_JUMP_NS = 1000 * 1_000_000_000


@dataclass(frozen=True)
class StateSample:
    """A sensor_msgs/JointState as plain data: stamp (ns) and the per-joint sequences."""

    ns: int
    names: tuple
    position: tuple
    velocity: tuple
    effort: tuple = ()


@dataclass(frozen=True)
class WrenchSample:
    """A geometry_msgs/WrenchStamped as plain data: stamp (ns), force and torque (x, y, z)."""

    ns: int
    force: tuple
    torque: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FaultConfig:
    """Rates are probabilities per message in [0, 1]; times are stamps (s); ``end_s`` None: no end."""

    drop_rate: float = 0.0
    delay_steps: int = 0
    duplicate_rate: float = 0.0
    reorder_rate: float = 0.0
    corrupt_rate: float = 0.0
    corruptions: tuple = STATE_CORRUPTIONS
    noise_std: float = 0.0
    seed: int = 0
    start_s: float = 0.0
    end_s: float | None = None

    def __post_init__(self):
        for name in ('drop_rate', 'duplicate_rate', 'reorder_rate', 'corrupt_rate'):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigurationError(f'fault {name} must be a probability in [0, 1], got {value!r}')
        if isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, int) or self.delay_steps < 0:
            raise ConfigurationError(f'fault delay_steps must be a whole number of steps >= 0, got '
                                     f'{self.delay_steps!r}')
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise ConfigurationError(f'fault noise_std must be >= 0, got {self.noise_std!r}')
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ConfigurationError(f'fault start_s must be >= 0 s, got {self.start_s!r}')
        if self.end_s is not None and not self.end_s > self.start_s:
            raise ConfigurationError(f'fault end_s ({self.end_s!r}) must be after start_s ({self.start_s!r})')
        if self.corrupt_rate > 0.0 and not self.corruptions:
            raise ConfigurationError('fault corrupt_rate > 0 needs at least one kind in corruptions')

    @property
    def start_ns(self) -> int:
        return round(self.start_s * 1e9)

    @property
    def end_ns(self):
        return None if self.end_s is None else round(self.end_s * 1e9)


@dataclass
class Output:
    """What to publish for one incoming message, in order, and whether this step got no valid new message."""

    emit: list = field(default_factory=list)
    hold: bool = False
    events: tuple = ()
    repeat: bool = False


class FaultInjector:
    """Applies a FaultConfig to a stream of StateSample or WrenchSample (see the module docstring)."""

    def __init__(self, config: FaultConfig, kind: str = 'joint_states'):
        if kind not in ('joint_states', 'wrench'):
            raise ConfigurationError(f"fault stream must be joint_states or wrench, got {kind!r}")
        allowed = STATE_CORRUPTIONS if kind == 'joint_states' else WRENCH_CORRUPTIONS
        unknown = [name for name in config.corruptions if name not in allowed]
        if unknown and config.corrupt_rate > 0.0:
            raise ConfigurationError(f"unknown corruption(s) {', '.join(unknown)} for a {kind} stream; choose from "
                                     f"{', '.join(allowed)}")
        self.config = config
        self.kind = kind
        self._random = {name: random.Random(f'{config.seed}:{name}')
                        for name in ('drop', 'duplicate', 'reorder', 'corrupt', 'noise')}
        self._line = deque()      # the delay line
        self._swapped = None      # a message held back for a reorder
        self._last_in = None      # stamp of the last message received
        self._last_out = None     # the Output for it
        self._last_valid_ns = None  # stamp of the last valid message forwarded
        self.counts = {'received': 0, 'forwarded': 0, 'dropped': 0, 'delay_fill': 0, 'duplicated': 0,
                       'reordered': 0, 'corrupted': 0, 'noised': 0, 'holds': 0, 'flushed': 0, 'repeats': 0}
        self.corrupted_kinds = {}

    def active(self, ns: int) -> bool:
        end = self.config.end_ns
        return ns >= self.config.start_ns and (end is None or ns < end)

    def push(self, sample) -> Output:
        """The messages to publish for ``sample`` (see the module docstring)."""
        if sample.ns == self._last_in and self._last_out is not None:
            self.counts['repeats'] += 1
            return replace(self._last_out, repeat=True)
        self._last_in = sample.ns
        self.counts['received'] += 1
        output = self._faulted(sample) if self.active(sample.ns) else self._passed(sample)
        self.counts['forwarded'] += len(output.emit)
        self.counts['holds'] += output.hold
        self._last_out = output
        return output

    def _passed(self, sample) -> Output:
        flushed = len(self._line) + (self._swapped is not None)
        self._line.clear()
        self._swapped = None
        self.counts['flushed'] += flushed
        self._last_valid_ns = sample.ns
        return Output([sample], events=('flushed',) if flushed else ())

    def _chance(self, name: str, rate: float) -> bool:
        return rate > 0.0 and self._random[name].random() < rate

    def _faulted(self, sample) -> Output:
        config = self.config
        events = []
        self._line.append(sample)
        if len(self._line) <= config.delay_steps:
            self.counts['delay_fill'] += 1
            return Output(hold=True, events=('delay_fill',))
        candidate = self._line.popleft()
        if self._chance('drop', config.drop_rate):
            self.counts['dropped'] += 1
            return Output(hold=True, events=('dropped',))
        if self._chance('corrupt', config.corrupt_rate):
            corruption = self._random['corrupt'].choice(config.corruptions)
            bad = self._corrupt(candidate, corruption)
            if bad is not None:
                self.counts['corrupted'] += 1
                self.corrupted_kinds[corruption] = self.corrupted_kinds.get(corruption, 0) + 1
                return Output([bad], hold=True, events=(f'corrupted:{corruption}',))
        if config.noise_std > 0.0:
            candidate = self._noisy(candidate)
            self.counts['noised'] += 1
        emit = [candidate]
        if self._swapped is not None:
            emit.append(self._swapped)  # the older one after the newer
            self._swapped = None
            events.append('reordered')
        elif self._chance('reorder', config.reorder_rate):
            self._swapped = candidate
            self.counts['reordered'] += 1
            return Output(hold=True, events=('held_for_reorder',))
        if self._chance('duplicate', config.duplicate_rate):
            emit.insert(1, candidate)
            self.counts['duplicated'] += 1
            events.append('duplicated')
        self._last_valid_ns = candidate.ns
        return Output(emit, events=tuple(events))

    def _noisy(self, sample):
        gauss, std = self._random['noise'].gauss, self.config.noise_std
        if isinstance(sample, WrenchSample):
            return replace(sample, force=tuple(f + gauss(0.0, std) for f in sample.force))
        return replace(sample, position=tuple(p + gauss(0.0, std) for p in sample.position))

    def _corrupt(self, sample, corruption):
        """``sample`` with the defect ``corruption``, or None if it cannot have it (stamp_back before any stamp)."""
        if isinstance(sample, WrenchSample):
            bad = math.nan if corruption == 'nan' else math.inf
            return replace(sample, force=(bad, *sample.force[1:]))
        if corruption == 'nan':
            return replace(sample, position=(math.nan, *sample.position[1:]))
        if corruption == 'inf':
            return replace(sample, velocity=(*sample.velocity[:-1], math.inf))
        if corruption == 'length':
            return replace(sample, position=sample.position[:-1])
        if corruption == 'names':
            return replace(sample, names=(*sample.names[:-1], UNKNOWN_JOINT))
        if corruption == 'stamp_back':
            last = self._last_valid_ns
            if last is None or last < 2:
                return None
            return replace(sample, ns=last // 2)  # before the last one, after t = 0 (which would mean a restart)
        if corruption == 'stamp_jump':
            return replace(sample, ns=sample.ns + STAMP_JUMP_NS)
        raise ConfigurationError(f'unknown corruption {corruption!r}')


#: Parameters of the fault_injector node (fc_impedance.nodes.fault_injector_node).
FAULT_INJECTOR_SPECS = [
    ParameterSpec('stream', 'joint_states', 'the stream to disturb: joint_states (sensor_msgs/JointState) or '
                  'wrench (geometry_msgs/WrenchStamped)', choices=('joint_states', 'wrench'), read_only=True),
    ParameterSpec('input_topic', '', "topic to read ('' : /joint_states or /wall/wrench)", read_only=True),
    ParameterSpec('output_topic', '', "topic to publish the disturbed stream on ('' : the input topic + "
                  "'_faulty'); remap the consumer onto it", read_only=True),
    JOINT_NAMES_SPEC,
    JOINTS_ALIAS_SPEC,
    ParameterSpec('drop_rate', 0.0, 'probability that a message is not forwarded', 0.0, 1.0, read_only=True),
    ParameterSpec('delay_steps', 0, 'messages are forwarded this many messages (control steps) later, with '
                  'their own stamps', 0, 100000, read_only=True),
    ParameterSpec('duplicate_rate', 0.0, 'probability that a message is forwarded twice', 0.0, 1.0,
                  read_only=True),
    ParameterSpec('reorder_rate', 0.0, 'probability that a message is held back and forwarded after the next',
                  0.0, 1.0, read_only=True),
    ParameterSpec('corrupt_rate', 0.0, 'probability that a message is forwarded with a defect from corruptions',
                  0.0, 1.0, read_only=True),
    ParameterSpec('corruptions', list(STATE_CORRUPTIONS), 'defects to draw from: nan, inf, length, names, '
                  'stamp_back, stamp_jump (wrench streams: nan, inf)', choices=STATE_CORRUPTIONS,
                  read_only=True),
    ParameterSpec('noise_std', 0.0, 'standard deviation of Gaussian noise on the positions (rad) or on the '
                  'force (N)', 0.0, 1e6, read_only=True),
    ParameterSpec('seed', 0, 'seed of the random draws (each fault has its own stream)', 0, 2**31 - 1,
                  read_only=True),
    ParameterSpec('start_s', 0.0, 'faults act on messages stamped from this time on (s)', 0.0, 1e9,
                  read_only=True),
    ParameterSpec('end_s', 0.0, 'and before this time (s); 0: no end', 0.0, 1e9, read_only=True),
    ParameterSpec('lockstep_hold', True, 'joint_states: when a step gets no valid new state (dropped, delayed, '
                  'held for a reorder, corrupted), publish the command the simulator applied last, so that '
                  'lockstep goes on (zero-order hold); false in real time, where the simulator holds itself',
                  read_only=True),
    ParameterSpec('wait_for_subscribers', 1, 'read the input only once the output topic has this many matched '
                  'subscriptions (and the hold command a subscriber): nothing is lost at start-up', 0, 1000,
                  read_only=True),
]


def fault_config_from_parameters(params: dict) -> FaultConfig:
    """FaultConfig from the fault_injector's parameters (ConfigurationError with the reason)."""
    return FaultConfig(drop_rate=params['drop_rate'], delay_steps=params['delay_steps'],
                       duplicate_rate=params['duplicate_rate'], reorder_rate=params['reorder_rate'],
                       corrupt_rate=params['corrupt_rate'], corruptions=tuple(params['corruptions']),
                       noise_std=params['noise_std'], seed=params['seed'], start_s=params['start_s'],
                       end_s=params['end_s'] if params['end_s'] > 0.0 else None)
