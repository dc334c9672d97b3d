"""Read rosbag2 bags back — with rosbags' AnyReader, a code path independent of the writer's.

AnyReader rebuilds every message type from the definitions stored in the bag and checks each against the stored
type hash, so a bag that reads here is self-describing for Foxglove, PlotJuggler and ``ros2 bag``. Messages come
back deserialised as rosbags dataclasses whose fields are named as in the .msg files.

Receive order: the recorder writes each message as its callback runs and stamps it with the node clock, which never
runs backwards, so the bag's log-time order (ties kept in file order) is the order the recorder received them.
``TopicMessages.order`` is each message's position in that order across all topics.

Errors are :class:`~fc_impedance.bags.BagError` with one line saying what to do.
"""

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError

from fc_impedance.bags import BagError
from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.timeseries import TimeSeries

JOINT_STATES = '/joint_states'
WRENCH = '/wall/wrench'
COMMANDS = '/effort_controller/commands'
REFERENCE = '/reference'
STATUS = '/impedance_controller/status'
#: Force control's set-point in use and the sensorless estimate (read when the bag has them).
FORCE_SETPOINT = '/impedance_controller/force_setpoint'
WRENCH_ESTIMATE = '/impedance_controller/wrench_estimate'
#: The topics a TimeSeries is built from, with the types the graph publishes them as (docs/architecture.md).
GRAPH_TOPIC_TYPES = {
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    WRENCH: 'geometry_msgs/msg/WrenchStamped',
    COMMANDS: 'std_msgs/msg/Float64MultiArray',
    REFERENCE: 'trajectory_msgs/msg/MultiDOFJointTrajectory',
}
STATUS_TYPE = 'diagnostic_msgs/msg/DiagnosticStatus'
JOINT_NAMES = ('joint1', 'joint2')
_NS_PER_S = 1_000_000_000


@dataclass
class TopicMessages:
    """The messages of one topic, in receive order."""

    topic: str
    msgtype: str
    log_time_ns: np.ndarray  # (n,) int64, receive time on the recorder's node clock
    order: np.ndarray        # (n,) int64, position in the bag's receive order over all topics read
    messages: list           # (n,) deserialised messages

    def __len__(self) -> int:
        return len(self.messages)

    def header_stamps_ns(self) -> np.ndarray:
        """(n,) int64 ``header.stamp`` of each message (ns)."""
        return np.array([m.header.stamp.sec * _NS_PER_S + m.header.stamp.nanosec for m in self.messages],
                        dtype=np.int64)

    def field(self, getter, dtype=float) -> np.ndarray:
        """np.array of ``getter(message)`` for each message, e.g. ``field(lambda m: m.wrench.force.x)``."""
        return np.array([getter(m) for m in self.messages], dtype=dtype)


@contextlib.contextmanager
def open_bag(path):
    """AnyReader on the bag directory ``path``, with rosbags' errors turned into one-line BagErrors."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {path}')
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path} has no metadata.yaml: an unfinished bag (recorder killed?); recover it with '
                       f'python -m fc_impedance.bags.recover {path}')
    try:
        reader = AnyReader([path])
        reader.open()
    except (AnyReaderError, ReaderError, OSError, KeyError, ValueError) as error:
        detail = ' '.join(str(error).split()) or type(error).__name__
        raise BagError(f'cannot read bag {path}: {detail}; if its recorder was killed, recover it with '
                       f'python -m fc_impedance.bags.recover {path}') from None
    try:
        yield reader
    finally:
        reader.close()


def bag_summary(path) -> dict:
    """{'topics': {topic: {'type', 'count'}}, 'message_count', 'start_ns', 'duration_ns'} from the bag's index."""
    with open_bag(path) as reader:
        topics = {}
        for connection in reader.connections:
            entry = topics.setdefault(connection.topic, {'type': connection.msgtype, 'count': 0})
            entry['count'] += connection.msgcount
        return {'topics': topics, 'message_count': reader.message_count,
                'start_ns': reader.start_time if reader.message_count else 0, 'duration_ns': reader.duration}


def read_bag(path, topics=None, expected_types=None) -> dict:
    """Topic -> :class:`TopicMessages` of the bag at ``path``, deserialised, in receive order.

    ``topics``: the topics to read (default: all); each must be in the bag. ``expected_types``: topic -> type that
    the bag must hold for it. Topics listed but without messages come back empty.
    """
    path = Path(path)
    expected_types = dict(expected_types or {})
    with open_bag(path) as reader:
        available = {}
        for connection in reader.connections:
            available.setdefault(connection.topic, []).append(connection)
        wanted = list(available) if topics is None else list(dict.fromkeys(topics))
        missing = [topic for topic in wanted if topic not in available]
        if missing:
            raise BagError(f'bag {path} has no topic {", ".join(missing)}; it holds {", ".join(sorted(available))}')
        for topic in wanted:
            types = {c.msgtype for c in available[topic]}
            if topic in expected_types and types != {expected_types[topic]}:
                raise BagError(f'{topic} in bag {path} is {", ".join(sorted(types))}, expected '
                               f'{expected_types[topic]}')
        connections = [c for topic in wanted for c in available[topic]]
        collected = {topic: ([], [], []) for topic in wanted}
        try:
            for index, (connection, timestamp, raw) in enumerate(reader.messages(connections=connections)):
                times, orders, messages = collected[connection.topic]
                times.append(timestamp)
                orders.append(index)
                messages.append(reader.deserialize(raw, connection.msgtype))
        except (AnyReaderError, ReaderError, OSError, ValueError) as error:
            raise BagError(f'bag {path} is damaged: {" ".join(str(error).split())}; recover what it holds with '
                           f'python -m fc_impedance.bags.recover {path}') from None
        return {topic: TopicMessages(topic, available[topic][0].msgtype, np.array(times, dtype=np.int64),
                                     np.array(orders, dtype=np.int64), messages)
                for topic, (times, orders, messages) in collected.items()}


def _require_messages(data: dict, path) -> None:
    empty = [topic for topic, messages in data.items() if topic in GRAPH_TOPIC_TYPES and not len(messages)]
    if empty:
        raise BagError(f'bag {path} has no messages on {", ".join(empty)}: was the graph running while recording?')


def _joint_arrays(states: TopicMessages, joint_names) -> tuple[np.ndarray, np.ndarray]:
    """(q, dq), each (messages, joints), read by joint name from every JointState."""
    q = np.empty((len(states), len(joint_names)))
    dq = np.empty((len(states), len(joint_names)))
    index_of = {}
    for k, msg in enumerate(states.messages):
        names = tuple(msg.name)
        if names not in index_of:
            try:
                index_of[names] = [names.index(n) for n in joint_names]
            except ValueError:
                raise BagError(f'{JOINT_STATES} message {k} names joints {list(names)}, expected '
                               f'{list(joint_names)}') from None
        index = index_of[names]
        if len(msg.position) <= max(index) or len(msg.velocity) <= max(index):
            raise BagError(f'{JOINT_STATES} message {k} lacks positions or velocities for {list(joint_names)}')
        q[k] = [msg.position[i] for i in index]
        dq[k] = [msg.velocity[i] for i in index]
    return q, dq


def _joint_efforts(states: TopicMessages, joint_names) -> np.ndarray:
    """(messages, joints) effort of the joints, read by name, from every JointState."""
    efforts = np.empty((len(states), len(joint_names)))
    for k, msg in enumerate(states.messages):
        names = tuple(msg.name)
        try:
            efforts[k] = [msg.effort[names.index(n)] for n in joint_names]
        except (ValueError, IndexError):
            raise BagError(f'{JOINT_STATES} message {k} has no effort for {list(joint_names)}') from None
    return efforts


def _hold_index(source_stamps: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """Per row, the last source sample stamped at or before t (zero-order hold); rows before the first: the first."""
    return np.clip(np.searchsorted(source_stamps, t_ns, side='right') - 1, 0, None)


def _mode_from_status(status: TopicMessages | None) -> str | None:
    if status is None:
        return None
    for msg in reversed(status.messages):
        for pair in msg.values:
            if pair.key == 'mode':
                return pair.value
    return None


def answering_commands(state_order: np.ndarray, command_order: np.ndarray) -> np.ndarray:
    """Index of the command answering each state (-1: none), from their positions in the receive order.

    In lockstep every state gets exactly one command, published after the controller received that state, and
    per topic the order is kept; across topics the recorder may receive command k only after state k+1, or, on a
    busy machine, after several later states (up to the simulator's pacing window of a paced recorder). So command
    j answers state a0 + j, and the window of command j (the last state received before it) is a0 + j or later:
    a0 is the smallest window less its command's index, and the commands are one per state from there (the last
    state may be unanswered). a0 is not 0 when the command stream was recorded from later on (a late discovery
    match): the states before have no answer. When the commands are not one per state (free-running real-time
    mode, lost commands), each state takes the first command received in its own window, else holds the one
    before (what the simulator applies).
    """
    answers = np.full(len(state_order), -1, dtype=np.int64)
    window = np.searchsorted(state_order, command_order, side='right') - 1
    valid = np.nonzero(window >= 0)[0]  # commands received before the first state answer nothing recorded
    if not valid.size:
        return answers
    offset = window[valid] - np.arange(valid.size)
    answerable = len(state_order) - int(offset.min())  # the states from the first answered one on
    if offset.min() >= 0 and valid.size in (answerable, answerable - 1):  # one command per state: lockstep
        first_state = int(offset.min())
        states = first_state + np.arange(valid.size)
        keep = states < len(state_order)
        answers[states[keep]] = valid[keep]
        return answers
    first_in_window = np.searchsorted(command_order, state_order, side='right')
    next_state = np.append(state_order[1:], np.iinfo(np.int64).max)
    has_own = (first_in_window < len(command_order)) & (
        command_order[np.minimum(first_in_window, len(command_order) - 1)] < next_state)
    held = -1
    for k in range(len(state_order)):
        if has_own[k]:
            held = int(first_in_window[k])
        answers[k] = held
    return answers


def timeseries_from_bag(path, *, name: str | None = None, mode: str | None = None, model=None,
                        joint_names=JOINT_NAMES, wall_position_x: float = math.nan,
                        torque_source: str = 'commands', task_dims: int = 2,
                        wall_normal=(1.0, 0.0)) -> TimeSeries:
    """The run recorded in the bag at ``path`` as a TimeSeries: one row per /joint_states stamp.

    - t, q, dq: the joint state with header stamp t_k (s; duplicates of a stamp, e.g. start-up re-sends, count once:
      the first received), joints read by name; x = the tool position of ``model`` at q (a model of
      fc_impedance.core.model, the plant's, as the offline runner logs it; default: the paper's arm).
    - torque (``torque_source='commands'``): the /effort_controller/commands message answering that state, matched
      in receive order by :func:`answering_commands`; NaN for states with no recorded answer (the command stream
      matched late); the last state is dropped when nothing answered it. ``torque_source='effort'``: the effort of
      the next state, i.e. the torque the simulator reports it applied over [t_k, t_k+1) (exact whatever the
      timing mode or the recorder's reception order; the last state is dropped).
    - x_d (/reference transforms[0].translation) and wrench (/wall/wrench force x, y): the sample stamped t_k, or
      the latest before it (zero-order hold; rows before the first sample take the first).
    - x_d, x and the wrench keep ``task_dims`` coordinates (2: the arm's plane, 3: space); ``joint_names`` any n.
    - mode: ``mode`` if given, else the last 'mode' value of /impedance_controller/status, else 'unknown'.
      h_hat and weights are not recorded on the graph's topics and stay None.
    - force_target (/impedance_controller/force_setpoint, held from its stamp; NaN before the first and while it
      says off) and force_estimate (/impedance_controller/wrench_estimate of that very stamp, NaN where none), when
      the bag has the set-point topic: a run with force control.
    """
    path = Path(path)
    topics = list(GRAPH_TOPIC_TYPES)
    with open_bag(path) as reader:
        present = {c.topic for c in reader.connections}
    has_status = STATUS in present
    if has_status:
        topics.append(STATUS)
    pressing = FORCE_SETPOINT in present
    if pressing:
        topics += [topic for topic in (FORCE_SETPOINT, WRENCH_ESTIMATE) if topic in present]
    wrench_type = GRAPH_TOPIC_TYPES[WRENCH]
    data = read_bag(path, topics, expected_types={**GRAPH_TOPIC_TYPES, STATUS: STATUS_TYPE,
                                                   FORCE_SETPOINT: wrench_type, WRENCH_ESTIMATE: wrench_type})
    _require_messages(data, path)
    states, commands = data[JOINT_STATES], data[COMMANDS]

    stamps = states.header_stamps_ns()
    _, first = np.unique(stamps, return_index=True)  # sorted by stamp, first received of each stamp
    q, dq = _joint_arrays(states, joint_names)
    if torque_source == 'commands':
        joints = len(joint_names)
        efforts = [tuple(m.data) for m in commands.messages]
        if any(len(v) != joints for v in efforts):
            raise BagError(f'{COMMANDS} in bag {path} must carry {joints} efforts per message '
                           f'({", ".join(joint_names)})')
        answer = answering_commands(states.order[first], commands.order)
        if answer[-1] < 0:
            first, answer = first[:-1], answer[:-1]
        table = np.vstack([np.array(efforts, dtype=float).reshape(-1, joints), [math.nan] * joints])
        torque = table[answer]  # -1 picks the NaN row
    elif torque_source == 'effort':
        torque = _joint_efforts(states, joint_names)[first[1:]]
        first = first[:-1]
    else:
        raise BagError(f"torque_source must be 'commands' or 'effort', got {torque_source!r}")
    rows = first
    if not rows.size:
        raise BagError(f'bag {path} has too few {JOINT_STATES} messages for one row')
    t_ns = stamps[rows]

    def held(topic, getter):
        messages = data[topic]
        source = messages.header_stamps_ns()
        sort = np.argsort(source, kind='stable')
        values = messages.field(getter)[sort]
        return values[_hold_index(source[sort], t_ns)]

    def reference_xy(msg):
        if not msg.points or not msg.points[0].transforms:
            raise BagError(f'{REFERENCE} in bag {path} has a message without points[0].transforms[0]')
        translation = msg.points[0].transforms[0].translation
        return (translation.x, translation.y, translation.z)[:task_dims]

    q_rows = q[rows]
    model = TwoLinkArm() if model is None else model
    force_target = force_estimate = None
    if pressing:
        force_target, force_estimate = _pressing_rows(data, t_ns)
    return TimeSeries(
        name=name or path.name,
        mode=mode or _mode_from_status(data.get(STATUS)) or 'unknown',
        t=t_ns / 1e9, q=q_rows, dq=dq[rows],
        x=model.tool_positions(q_rows)[:, :task_dims],
        x_d=held(REFERENCE, reference_xy),
        wrench=held(WRENCH, lambda m: (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z)[:task_dims]),
        torque=torque, wall_position_x=float(wall_position_x), wall_normal=tuple(wall_normal)[:task_dims],
        force_target=force_target, force_estimate=force_estimate)


def _pressing_rows(data, t_ns):
    """(set-point, estimate) per row (N × 3 each, NaN where none) from the force-control topics."""
    def force(m):
        return (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z)

    target = np.full((len(t_ns), 3), math.nan)
    setpoints = data[FORCE_SETPOINT]
    if len(setpoints):
        stamps = setpoints.header_stamps_ns()
        sort = np.argsort(stamps, kind='stable')
        values = setpoints.field(force)[sort]
        index = np.searchsorted(stamps[sort], t_ns, side='right') - 1
        target[index >= 0] = values[index[index >= 0]]
    estimate = np.full((len(t_ns), 3), math.nan)
    if WRENCH_ESTIMATE in data and len(data[WRENCH_ESTIMATE]):
        by_stamp = dict(zip(data[WRENCH_ESTIMATE].header_stamps_ns().tolist(),
                            data[WRENCH_ESTIMATE].field(force), strict=True))
        for row, ns in enumerate(t_ns.tolist()):
            if ns in by_stamp:
                estimate[row] = by_stamp[ns]
    return target, estimate
