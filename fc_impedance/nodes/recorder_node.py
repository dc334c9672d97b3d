"""The ``recorder`` node: records topics of the graph into a rosbag2 bag (metadata.yaml v9 + MCAP), losing nothing.

Messages are taken raw (the serialized CDR bytes), stamped with the receive time on the node clock (sim time when
``use_sim_time`` is set) and appended to the bag in the subscription callback; nothing is deserialised. Writing costs
about 3 µs a message, so there is no queue or writer thread; the whole path, middleware included, costs about 30 µs
of CPU a message: 20 000 messages/s over five topics used half a core, without loss (bench/bench_recorder.py).

Topic types come from the ROS contract (the graph's topics, fc_impedance.nodes), so those subscriptions exist from the
start and the first messages are not lost waiting for discovery; any other configured topic is subscribed when the
graph shows it (polled on a wall-clock timer, also under sim time). Each topic's connection is added to the bag at
its first message, with the QoS its publishers offer.

QoS of the subscriptions, per topic: KEEP_LAST with ``queue_depth`` (1000) slots; RELIABLE unless a publisher offers
only BEST_EFFORT (then BEST_EFFORT, what that publisher sends anyway); VOLATILE unless every publisher is
TRANSIENT_LOCAL (rosbag2's rule). The middleware stores arriving samples in the reader's history and acknowledges
them independently of the Python thread, so the depth is what absorbs a stall of the recorder: 1000 slots are one
second at 1 kHz per topic. The publishers' own depth (10 in the graph) does not limit this: bursts of 900 messages
at 57 000 messages/s from a depth-10 writer were all recorded. A subscription made RELIABLE before its publisher
appeared and then found to face a best-effort one is made again BEST_EFFORT. Losses the middleware reports (gaps
seen by a best-effort reader) are counted, logged and written to ``custom_data``; an overflow of a reader history
is not reported by Fast DDS, hence the deep queue.

Start-up order: the simulator starts the run once /joint_states has the subscribers it waits for. Subscribed first,
as before, /joint_states opened that gate while the recorder's other subscriptions were still being made (about
25 ms each here): with the recorder started after the simulator, 36-38 messages per topic were missing at the start.
So the topics in START_GATE_TOPICS are subscribed last: once the graph shows a publisher of the gate topic and every
other subscription has matched every publisher the graph shows for its topic (or after GATE_TIMEOUT_S, with a
warning). When the simulator sees the recorder, the recorder is already listening on everything else.

Pacing a lockstep run (``pace_lockstep``, fc_sim.core.pacing): a reader history absorbs a stall of the recorder,
but the writers keep only 100 samples (the loop's QoS), and a recorder in another process that does not get the CPU
for 100 steps loses what the writers overwrote (measured: up to 406 messages per topic under a loaded ``make
test``). So the recorder acknowledges on /lockstep/progress the stamp of the latest step every recorded stream of
the loop has delivered (/joint_states, /wall/wrench, /clock, /reference, /effort_controller/commands; the stamps
read from the bytes), every ``progress_every`` steps and on a 20 ms wall-clock timer, and a lockstep simulator
publishes no step more than its ``pacing_window`` ahead of it: the run goes at the recorder's pace and nothing is
lost however busy the machine. It announces itself at start-up (nothing taken yet) and releases the run when it
stops (the end, a signal, a write error). In real time the simulator does not wait: losses are counted as below.

Losses: the middleware's message-lost events are counted from their cumulative total; an event that adds nothing
(Fast DDS sends many 'lost 0') is not reported, nor, on a latched topic joined late, the messages its publisher no
longer kept when the recorder joined (reported with its first messages; logged at INFO).

Write errors (disk full, file too large, I/O error): the recording stops at once with ONE error line, the bag is
sealed as it is on disk (the MCAP file ends after its last complete record; metadata.yaml is written for what is
there, rebuilt from the records as ``fc_impedance.bags.recover`` does; BagWriter keeps RESERVE_BYTES free for this),
the subscriptions are dropped and the process exits with EXIT_WRITE_FAILED (3). The other nodes are not affected;
in fc-bringup the run goes on to its end and fc-bringup then exits 3 with the reason. An output that cannot be
created (under /proc or /sys, a read-only file system, a file in the way, an existing bag): one line, exit 2.

Readiness: ``~/status`` (latched DiagnosticStatus) says 'waiting' until every configured topic has a matched
publisher, then 'recording' (``all_matched()`` in process), and 'closed' at the end. Data published before the
recorder has matched a publisher is not in the bag (DDS discovery took up to a second here): start the run when the
recorder says 'recording'.

Closing: ``close()`` (also from ``destroy_node()`` and on context shutdown) flushes the bag and writes the summary
and metadata.yaml. ``main()`` (``run_node``) closes it on SIGINT and SIGTERM (the loop ends, then destroy_node), an
exception in a callback, and after ``duration_s`` of node-clock time. After kill -9
the bag lacks at most its last unwritten chunk (1 MiB); ``python -m fc_impedance.bags.recover`` rebuilds the rest.
"""

import importlib
import json
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import TimeReference

from fc_impedance.bags import BagWriteError
from fc_impedance.bags.writer import COMPRESSIONS, STORAGES, BagWriter, message_definition, qos_from_profile
from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.nodes import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    JOINT_STATES_TOPIC,
    PROGRESS_TOPIC,
    REFERENCE_TOPIC,
    WRENCH_TOPIC,
    clock_now_ns,
    run_node,
)
from fc_impedance.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from fc_impedance.nodes.progress import ProgressWriter, read_header_stamp_ns, read_serialized_command_tag
from fc_impedance.nodes.qos import PROGRESS_QOS
from fc_sim.core.pacing import NOTHING_TAKEN, PacerProgress

#: Types of the graph's topics, subscribed at start-up without waiting for discovery.
CONTRACT_TOPIC_TYPES = {
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/wall/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
    '/reference': 'trajectory_msgs/msg/MultiDOFJointTrajectory',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/impedance_controller/status': 'diagnostic_msgs/msg/DiagnosticStatus',
    # force control's set-point and the sensorless estimate: known too, so a bag holds them from the first step
    '/impedance_controller/force_setpoint': 'geometry_msgs/msg/WrenchStamped',
    '/impedance_controller/wrench_estimate': 'geometry_msgs/msg/WrenchStamped',
}
#: Recorded unless ``topics`` says otherwise: the loop, the clock and the controller's status.
DEFAULT_TOPICS = ['/joint_states', '/wall/wrench', '/effort_controller/commands', '/reference', '/clock',
                  '/impedance_controller/status']
#: Default of ``start_gate_topics``: topics whose subscribers gate the start of a run (the simulator waits for
#: /joint_states), subscribed last.
START_GATE_TOPICS = ('/joint_states',)
#: Longest the gate topics wait for the other subscriptions to match (wall s) once the graph shows their publisher.
GATE_TIMEOUT_S = 10.0
#: Exit code of the recorder process after a write error stopped the recording (2 is bad input, as for every node).
EXIT_WRITE_FAILED = 3
#: ~/status: reliable, transient local, depth 1 ("latched", as the graph's other status topics): 'waiting' until every
#: topic has a matched publisher, then 'recording', then 'closed'; values: publishers and messages per topic.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _command_stamp_ns(raw: bytes):
    """The stamp of the state a tagged command answers (None: untagged, or not a whole message)."""
    tag = read_serialized_command_tag(raw)
    return None if tag is None else tag[1]


#: The loop's streams a recorder paces a lockstep run on, each with the reader of its step's stamp; the first one
#: recorded is the lead stream (one message a step) by which the acknowledgements are counted.
PACED_STREAMS = {
    JOINT_STATES_TOPIC: read_header_stamp_ns,
    WRENCH_TOPIC: read_header_stamp_ns,
    CLOCK_TOPIC: read_header_stamp_ns,  # Clock begins with its time as a header with its stamp
    REFERENCE_TOPIC: read_header_stamp_ns,
    COMMAND_TOPIC: _command_stamp_ns,
}
#: Wall-clock period of the acknowledgement timer (s): a simulator held by the recorder sends nothing new, so no
#: message would trigger the acknowledgement that lets it go on.
PROGRESS_PERIOD_S = 0.02
#: Longest wait for the simulator to take the release (s), at the end: a release it never gets costs it its
#: pacing_timeout_s.
RELEASE_WAIT_S = 1.0


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Type'."""
    package, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        raise ConfigurationError(f'message type {msgtype} is not installed: install the {package} '
                                 'interface package') from None


class Recorder(Node):
    """Records ``topics`` into the new bag directory ``output``. Node name ``recorder``."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        self._declare_parameters()
        output = self.get_parameter('output').value
        if not output:
            raise ConfigurationError('parameter output is empty: set it to the bag directory to create, e.g. '
                                     '--ros-args -p output:=runs/bag1')
        topics = list(self.get_parameter('topics').value)
        if not topics or not all(topics):
            raise ConfigurationError(f'parameter topics must name at least one topic and no empty ones, got {topics}')
        self._depth = self.get_parameter('queue_depth').value
        duration = self.get_parameter('duration_s').value
        self._duration_ns = int(duration * 1e9) if duration > 0.0 else None
        self._stop_at_ns = None
        self._last_write = time.monotonic()
        self.finished = False
        self.write_error = ''      # why the recording stopped early (a write error), '' while all is well
        self._closed = False
        self._gated = []           # gate topics (START_GATE_TOPICS) not yet subscribed
        self._gate_seen_at = None  # wall time the graph first showed a publisher of a gate topic
        self._progress = None      # PacerProgress while this recorder paces a lockstep run
        self._stamp_readers = {}   # paced topic -> reader of its step's stamp

        self._node_clock = self.get_clock()
        self._lock = threading.RLock()  # close() may come from another thread (a context shutdown) than callbacks
        self._connections = {}     # topic -> bag connection, made at the first message
        self._types = {}           # topic -> 'pkg/msg/Type' once subscribed
        self._subs = {}   # topic -> Subscription
        self._lost = {}            # topic -> messages the middleware reported lost
        self._best_effort = set()  # topics with a BEST_EFFORT publisher
        self._matched = {}         # topic -> publishers matched, as last polled
        self._pending = []         # configured topics not yet subscribed
        resolved = list(dict.fromkeys(self.resolve_topic_name(t) for t in topics))
        known = {t: message_class(CONTRACT_TOPIC_TYPES[t]) for t in resolved if t in CONTRACT_TOPIC_TYPES}
        self._writer = BagWriter(output, storage=self.get_parameter('storage').value,
                                 compression=self.get_parameter('compression').value).open()
        try:
            sim_time = self.get_parameter('use_sim_time').value
            self._writer.set_custom_data('fc_impedance.recorder', 'log time = receive time on the node clock '
                                         f'(use_sim_time {str(sim_time).lower()})')
            gate = {self.resolve_topic_name(t) for t in self.get_parameter('start_gate_topics').value if t}
            for topic in resolved:
                if topic in known and topic in gate and len(resolved) > 1:
                    self._gated.append(topic)
                elif topic in known:
                    self._subscribe(topic, CONTRACT_TOPIC_TYPES[topic], known[topic])
                else:
                    self._pending.append(topic)
            self._known_classes = known
            self._start_pacing(resolved)
            self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
            self._phase = None
            self._discovery = self.create_timer(self.get_parameter('discovery_period_s').value, self._discover,
                                                clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.diagnostics = DiagnosticsPublisher(self, 'fc_impedance', self.health)
        except BaseException:
            self._writer.close()
            raise
        self.context.on_shutdown(self.close)
        self._publish_status()
        self.get_logger().info(f'recording {len(resolved)} topics into {self._writer.path} ({self._writer.storage}, '
                               f'compression {self._writer.compression})'
                               + (f'; waiting for {", ".join(self._pending)}' if self._pending else ''))

    def _declare_parameters(self) -> None:
        def fixed(description, **extra):
            return ParameterDescriptor(description=description, read_only=True, **extra)

        self.declare_parameter('output', '', fixed(
            'bag directory to create; refused if it exists', type=ParameterType.PARAMETER_STRING))
        self.declare_parameter('topics', DEFAULT_TOPICS, fixed(
            'topics to record', type=ParameterType.PARAMETER_STRING_ARRAY))
        self.declare_parameter('storage', 'mcap', fixed(
            f'storage plugin: {", ".join(STORAGES)}', type=ParameterType.PARAMETER_STRING,
            additional_constraints=f'one of {sorted(STORAGES)}'))
        self.declare_parameter('compression', 'zstd', fixed(
            'MCAP chunk compression (ignored for sqlite3)', type=ParameterType.PARAMETER_STRING,
            additional_constraints=f'one of {list(COMPRESSIONS)}'))
        self.declare_parameter('queue_depth', 1000, fixed(
            'KEEP_LAST depth of each subscription (messages)', type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=1, to_value=1_000_000, step=1)]))
        self.declare_parameter('discovery_period_s', 0.2, fixed(
            'wall-clock period of the search for configured topics not yet subscribed (s)',
            type=ParameterType.PARAMETER_DOUBLE))
        self.declare_parameter('start_gate_topics', list(START_GATE_TOPICS), fixed(
            'topics subscribed last, once every other subscription matched the publishers the graph shows (another '
            'process waits for their subscribers before it starts); empty: all at once (in-process bring-up)',
            type=ParameterType.PARAMETER_STRING_ARRAY))
        self.declare_parameter('pace_lockstep', True, fixed(
            'acknowledge the steps recorded on /lockstep/progress, so that a lockstep simulator never runs more than '
            'its pacing_window ahead of this recorder (nothing is lost however busy the machine)',
            type=ParameterType.PARAMETER_BOOL))
        self.declare_parameter('progress_every', 10, fixed(
            'steps between two acknowledgements (keep it well below the simulator\'s pacing_window)',
            type=ParameterType.PARAMETER_INTEGER, integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)]))
        self.declare_parameter('duration_s', 0.0, fixed(
            'stop after this much node-clock time from the first message (s); 0: until stopped',
            type=ParameterType.PARAMETER_DOUBLE))
        period = self.get_parameter('discovery_period_s').value
        if not period > 0.0:
            raise ConfigurationError(f'discovery_period_s must be > 0, got {period}')
        duration = self.get_parameter('duration_s').value
        if not duration >= 0.0:
            raise ConfigurationError(f'duration_s must be >= 0 (0: record until stopped), got {duration}')

    # ---- pacing ----------------------------------------------------------------------------------------------------
    def _start_pacing(self, topics) -> None:
        """Acknowledge the recorded steps of the loop's streams (module docstring), if asked and any is recorded."""
        paced = [topic for topic in PACED_STREAMS if topic in topics]
        if not paced or not self.get_parameter('pace_lockstep').value:
            return
        self._progress = PacerProgress(paced, self.get_parameter('progress_every').value)
        self._stamp_readers = {topic: PACED_STREAMS[topic] for topic in paced}
        self._progress_pub = self.create_publisher(TimeReference, PROGRESS_TOPIC, PROGRESS_QOS)
        self._progress_writer = ProgressWriter(self.get_fully_qualified_name())
        self._progress_pub.publish(self._progress_writer.fill(NOTHING_TAKEN))
        self.create_timer(PROGRESS_PERIOD_S, self._progress_due, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _take(self, topic: str, data: bytes) -> None:
        reader = self._stamp_readers.get(topic)
        if reader is None:
            return
        stamp = reader(data)
        if stamp is not None:
            acknowledged = self._progress.take(topic, stamp)
            if acknowledged is not None:
                self._progress_pub.publish(self._progress_writer.fill(acknowledged))

    def _progress_due(self) -> None:
        with self._lock:
            if self._progress is None or self.finished:
                return
            acknowledged = self._progress.due()
            if acknowledged is not None:
                self._progress_pub.publish(self._progress_writer.fill(acknowledged))

    def _release_pacing(self) -> None:
        """The recording ends: the simulator must not wait for this recorder any more."""
        progress, self._progress, self._stamp_readers = self._progress, None, {}
        if progress is None or not self.context.ok():
            return
        self._progress_pub.publish(self._progress_writer.fill(progress.acknowledged, released=True))
        self._progress_pub.wait_for_all_acked(Duration(seconds=RELEASE_WAIT_S))

    # ---- subscriptions ---------------------------------------------------------------------------------------------
    def _qos_for(self, topic: str) -> QoSProfile:
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
        best_effort = topic in self._best_effort or any(
            q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
        latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                          reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _subscribe(self, topic: str, msgtype: str, cls=None) -> None:
        reported = [0]  # this subscription's cumulative lost count, as last reported
        qos = self._qos_for(topic)
        # A latched topic joined late: its publisher keeps only its last messages, and the middleware reports the
        # ones before them as lost with the first it delivers (before or just after it, by the executor's order).
        # Those were published before this recorder existed: not a loss of the recording.
        latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL

        def on_lost(info) -> None:
            newly_lost = info.total_count - reported[0]
            reported[0] = max(reported[0], info.total_count)
            if latched and self._writer.counts.get(topic, 0) < 2:
                if newly_lost > 0:
                    self.get_logger().info(f'{topic}: joined after {newly_lost} earlier message(s) its publisher '
                                           'no longer keeps')
                return
            self._on_lost(topic, newly_lost)

        events = SubscriptionEventCallbacks(
            message_lost=on_lost,
            incompatible_qos=lambda info, t=topic: self._on_incompatible_qos(t, info))
        message_definition(msgtype)  # fails here, not at the first message, for a type without a definition
        self._subs[topic] = self.create_subscription(
            cls or message_class(msgtype), topic, self._callback(topic), qos, event_callbacks=events, raw=True)
        self._types[topic] = msgtype
        self.get_logger().info(f'subscribed {topic} [{msgtype}] ({qos.reliability.name.lower()}, '
                               f'{qos.durability.name.lower()}, depth {qos.depth})')

    def _callback(self, topic: str):
        record = self._record

        def on_message(data: bytes) -> None:
            record(topic, data)

        return on_message

    def _record(self, topic: str, data: bytes) -> None:
        """The hot path: stamp and append the serialized message. Nothing is decoded."""
        stamp = clock_now_ns(self._node_clock)
        with self._lock:
            if self.finished:
                return
            if self._stop_at_ns is not None and stamp >= self._stop_at_ns:
                self.finished = True
                return
            try:
                connection = self._connections.get(topic)
                if connection is None:
                    connection = self._open_connection(topic, stamp)
                self._writer.write(connection, stamp, data)
            except BagWriteError as error:
                self._stop_on_write_error(str(error), seal=True)
                return
            self._last_write = time.monotonic()
            self._take(topic, data)

    def _stop_on_write_error(self, reason: str, seal: bool) -> None:
        """Stop recording, seal what is on disk, say so in one line. Never raises: the node and the graph go on."""
        self.finished = True
        self._closed = True
        self._release_pacing()
        try:
            if seal:
                self._writer.seal_after_write_error(reason)
            counts = self._writer.counts
            if not self._writer.sealed:
                raise BagWriteError(reason)
            outcome = (f'the bag keeps the {sum(counts.values())} messages that reached the disk ('
                       + ', '.join(f'{topic}={count}' for topic, count in counts.items())
                       + '), metadata.yaml written')
        except BagWriteError as error:
            reason, outcome = str(error), ('the bag has no metadata.yaml: python -m fc_impedance.bags.recover '
                                           'rebuilds it')
        self.write_error = reason
        logger = self.get_logger() if self.context.ok() else get_logger('recorder.bag')
        logger.error(f'recording stopped: {reason}; {outcome}; exit code {EXIT_WRITE_FAILED}')

    def _offered_qos(self, topic: str) -> list:
        try:
            return [qos_from_profile(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        except Exception:  # the context is shut down already (SIGTERM): no graph to ask any more
            return []

    def _open_connection(self, topic: str, stamp: int):
        if self._stop_at_ns is None and self._duration_ns is not None:
            self._stop_at_ns = stamp + self._duration_ns
        connection = self._writer.add_connection(topic, self._types[topic], offered_qos=self._offered_qos(topic))
        self._connections[topic] = connection
        return connection

    def _on_lost(self, topic: str, newly_lost: int) -> None:
        """Only a real loss is counted and reported: events whose cumulative total did not grow are not."""
        if newly_lost <= 0:
            return
        self._lost[topic] = self._lost.get(topic, 0) + newly_lost
        self.get_logger().error(f'{topic}: the middleware lost {newly_lost} messages ({self._lost[topic]} so far): '
                                'deepen the publisher history or queue_depth')

    def _on_incompatible_qos(self, topic: str, info) -> None:
        """A publisher offers BEST_EFFORT to our RELIABLE reader: the housekeeping timer subscribes again."""
        if topic in self._subs and topic not in self._best_effort:
            self.get_logger().warning(f'{topic}: a publisher offers only best effort; subscribing again best effort')
            self._best_effort.add(topic)

    def _discover(self) -> None:
        """Wall-clock housekeeping: follow the matched publishers, adapt QoS, subscribe newly seen topics.

        Polled rather than event-driven: with the EventsExecutor the 'matched' events of several subscriptions are
        often never delivered (seen here with rclpy 7.1.6), and incompatible-QoS events may go the same way.
        """
        if self.write_error:  # stopped: the graph's writers need not send to this node any more
            for subscription in self._subs.values():
                self.destroy_subscription(subscription)
            self._subs.clear()
            self._pending.clear()
            self._gated.clear()
            self._publish_status('stopped')
            return
        for topic, subscription in list(self._subs.items()):
            matched = subscription.get_publisher_count()
            before = self._matched.get(topic, 0)
            if matched != before:
                self._matched[topic] = matched
                change = 'publisher matched' if matched > before else 'publisher left'
                self.get_logger().info(f'{topic}: {change} ({matched} now)')
            if (subscription.qos_profile.reliability == ReliabilityPolicy.RELIABLE and topic not in self._best_effort
                    and self.count_publishers(topic) > matched and any(
                        info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                        for info in self.get_publishers_info_by_topic(topic))):
                self._on_incompatible_qos(topic, None)
            if topic in self._best_effort and subscription.qos_profile.reliability != ReliabilityPolicy.BEST_EFFORT:
                self.destroy_subscription(subscription)
                self._subscribe(topic, self._types[topic])
        self._open_gate()
        self._publish_status()
        if not self._pending:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in list(self._pending):
            types = graph.get(topic)
            if not types:
                continue
            self._pending.remove(topic)
            if len(types) > 1:
                self.get_logger().error(f'{topic} is published with several types {types}: not recorded')
                continue
            try:
                self._subscribe(topic, types[0])
            except FcImpedanceError as error:
                self.get_logger().error(f'{topic} not recorded: {error}')

    def _open_gate(self) -> None:
        """Subscribe the gate topics once every other subscription has matched what the graph shows (see module)."""
        if not self._gated:
            return
        if not any(self.count_publishers(topic) for topic in self._gated):
            return
        now = time.monotonic()
        if self._gate_seen_at is None:
            self._gate_seen_at = now
        behind = [topic for topic, subscription in self._subs.items()
                  if subscription.get_publisher_count() < self.count_publishers(topic)]
        if behind and now - self._gate_seen_at < GATE_TIMEOUT_S:
            return
        if behind:
            self.get_logger().warning(f'{", ".join(behind)} not matched to every publisher after {GATE_TIMEOUT_S:g} s;'
                                      f' subscribing {", ".join(self._gated)} anyway')
        for topic in self._gated:
            self._subscribe(topic, CONTRACT_TOPIC_TYPES[topic], self._known_classes[topic])
        self._gated = []

    # ---- status ----------------------------------------------------------------------------------------------------
    def all_matched(self) -> bool:
        """Every configured topic is subscribed and has a matched publisher: from now on nothing published is missed.

        Start the graph's run only then (fc-bringup: spin until this is true; other processes: wait for
        ``/recorder/status`` to say 'recording'), or the first messages of a late-matched topic are not in the bag.
        """
        return (not self._pending and not self._gated
                and all(self._matched.get(topic, 0) > 0 for topic in self._subs))

    def _publish_status(self, phase: str | None = None) -> None:
        phase = phase or ('recording' if self.all_matched() else 'waiting')
        matched = tuple(sorted(self._matched.items()))
        if (phase, matched) == self._phase:
            return
        self._phase = (phase, matched)
        counts = self._writer.counts
        values = [KeyValue(key='bag', value=str(self._writer.path))]
        for topic in list(self._subs) + self._pending + self._gated:
            values.append(KeyValue(key=f'{topic} publishers', value=str(self._matched.get(topic, 0))))
            values.append(KeyValue(key=f'{topic} messages', value=str(counts.get(topic, 0))))
        level = DiagnosticStatus.WARN if self._lost else DiagnosticStatus.OK
        self._status_pub.publish(DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), message=phase,
                                                  hardware_id='fc_impedance', values=values))

    def health(self):
        """(level, message, values) for /diagnostics: WARN while waiting for publishers or after a reported loss."""
        values = {'bag': self._writer.path, 'messages': sum(self._writer.counts.values()),
                  'lost': sum(self._lost.values())}
        if self.write_error:
            return ERROR, f'recording stopped: {self.write_error}', values
        if self._closed:
            return OK, 'closed', values
        if self._lost:
            return WARN, f'messages lost on {", ".join(sorted(self._lost))}', values
        if not self.all_matched():
            return WARN, 'waiting for publishers of every recorded topic', values
        return OK, 'recording', values

    # ---- closing ---------------------------------------------------------------------------------------------------
    @property
    def counts(self) -> dict:
        """Topic -> messages recorded so far."""
        return self._writer.counts

    def publisher_counts(self) -> dict:
        """Topic -> publishers matched by its subscription, as the recorder's side of discovery sees them."""
        return {topic: subscription.get_publisher_count() for topic, subscription in self._subs.items()}

    def quiet_for(self, seconds: float) -> bool:
        """No message recorded for ``seconds`` (wall): at the end of a run, spin until this is true before close(),
        so that what is still in flight (the last state, /clock) reaches the bag."""
        return time.monotonic() - self._last_write >= seconds

    @property
    def lost(self) -> dict:
        """Topic -> messages the middleware reported lost (should stay empty)."""
        return dict(self._lost)

    @property
    def bag_path(self):
        return self._writer.path

    def close(self) -> None:
        """Write the bag's last chunk, summary and metadata.yaml. Idempotent; the node stops recording."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self.finished = True
            self._release_pacing()
            try:
                self._close_bag()
            except BagWriteError as error:  # the disk filled up at the very end: sealed as it is on disk
                self._stop_on_write_error(str(error), seal=False)
                return
        if self.context.ok():
            self._publish_status('closed')
        counts = self._writer.counts
        # After a signal the context is gone and the node logger's /rosout publisher with it: log to the console only.
        logger = self.get_logger() if self.context.ok() else get_logger('recorder.bag')
        logger.info(
            f'closed bag {self._writer.path}: {sum(counts.values())} messages: '
            + ', '.join(f'{topic}={count}' for topic, count in counts.items())
            + (f'; LOST {self._lost}' if self._lost else '; no loss reported')
            + (f'; never seen: {", ".join(self._pending)}' if self._pending else ''))

    def _close_bag(self) -> None:
        for topic in self._gated:  # a gate topic no publisher ever showed up for is listed too, with 0 messages
            self._types[topic] = CONTRACT_TOPIC_TYPES[topic]
        try:
            for topic in self._types:
                if topic not in self._connections:  # listed with 0 messages, as rosbag2 lists subscribed topics
                    self._connections[topic] = self._writer.add_connection(
                        topic, self._types[topic], offered_qos=self._offered_qos(topic))
            if self._lost:
                self._writer.set_custom_data('fc_impedance.lost_messages', json.dumps(self._lost, sort_keys=True))
        finally:
            self._writer.close()

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args=None) -> int:
    # EventsExecutor (the default): about 4x less CPU per message than SingleThreadedExecutor, callbacks in arrival
    # order. A signal ends the loop; the bag is closed before the middleware's teardown, which is bounded, and a
    # second signal does not cut it short.
    return run_node(Recorder, 'recorder', 'Records topics of the loop into a rosbag2 bag (MCAP).', args,
                    keep_going=lambda recorder: not recorder.finished, before_teardown=Recorder.close, freeze_gc=False,
                    exit_code=lambda recorder: EXIT_WRITE_FAILED if recorder.write_error else 0)


if __name__ == '__main__':
    raise SystemExit(main())
