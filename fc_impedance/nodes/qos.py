"""Quality of service per stream, each with its reason.

The lockstep graph answers every step exactly once, so its data streams must lose nothing: RELIABLE, KEEP_LAST.
The loop itself has at most one sample per stream in flight; the depth (100: 0.1 s at 1 kHz) is for observers that
fall behind, such as a recorder in another process (a reliable KEEP_LAST writer drops what a reader has not taken
within its depth). The streams differ where a late subscriber must still see the current value:

- /joint_states: reliable, volatile, depth 100. One state per step; a lost one would stall lockstep (the start-up
  handshake re-sends step 0 until answered).
- /effort_controller/commands: reliable, volatile, depth 100. One command per step; volatile so that a stale command
  never reaches a subscriber that joins later.
- /reference: reliable, volatile, depth 100. One sample per /clock tick, consumed in the same step.
- /wall/wrench: reliable, volatile, depth 100: what ros2_control's force_torque_sensor_broadcaster and F/T drivers
  offer (SystemDefaultsQoS: reliable, volatile, depth 10). A transient-local subscription never matches a volatile
  publisher, so the subscription asks no more than volatile. The controller creates this subscription when it is
  switched to hogan mid-run; it cannot get the wrench of the step in flight (published before it existed), so the
  switch takes effect at the first step whose wrench the new subscription has received (controller_node).
- /clock, published: reliable, volatile, depth 100. A reliable writer serves both rclpy's TimeSource readers (best
  effort, depth 1: rclpy/time_source.py) and the trajectory node's own reliable reader.
- /clock, the trajectory node's trigger: reliable, volatile, depth 100. One reference per tick; a dropped tick would
  stall lockstep, so the node does not rely on the TimeSource's best-effort reader for it.
- ~/status: reliable, TRANSIENT LOCAL, depth 1 ("latched"): a late subscriber gets the latest status (e.g. the
  simulator's 'finished').
- /lockstep/progress (a pacer's acknowledgements, fc_sim.core.pacing): reliable, TRANSIENT LOCAL. A pacer writes
  with depth 1: only its latest acknowledgement matters, and a simulator that matches it late still gets it (its
  announcement, before its first step). The simulator reads with depth 100: the topic has no key, so a reader's
  KEEP_LAST depth counts the samples of all pacers together, and with depth 1 one pacer's acknowledgement arriving
  while the simulator is busy would overwrite another's release (the run would wait for a stopped pacer).

Every stream's QoS can be changed without code, through rclpy's standard parameters
``qos_overrides.<topic>.<publisher|subscription>.<history|depth|reliability|durability>`` (QoSOverridingOptions;
read-only, given at start-up with ``-p`` or in the node's section of the parameter file), e.g.
``qos_overrides./wall/wrench.subscription.reliability: best_effort``. ``create_publisher`` and
``create_subscription`` here do that and turn a bad override into one ConfigurationError line.
"""

from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import InvalidQosOverridesError, QoSOverridingOptions

from fc_impedance.core.errors import ConfigurationError

#: The policies each stream lets a user override (rclpy's default set plus durability, the wrench's interop point).
OVERRIDABLE_POLICIES = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
                        QoSPolicyKind.DURABILITY)

#: Depth of the per-step streams.
STREAM_DEPTH = 100


def _stream(durability=DurabilityPolicy.VOLATILE, depth=STREAM_DEPTH) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


JOINT_STATE_QOS = _stream()
COMMAND_QOS = _stream()
REFERENCE_QOS = _stream()
WRENCH_QOS = _stream()
CLOCK_PUBLISHER_QOS = _stream()
CLOCK_TRIGGER_QOS = _stream()
STATUS_QOS = _stream(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)
PROGRESS_QOS = _stream(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)
PROGRESS_READER_QOS = _stream(DurabilityPolicy.TRANSIENT_LOCAL)


def overridable() -> QoSOverridingOptions:
    """The QoSOverridingOptions of every stream (see the module docstring)."""
    return QoSOverridingOptions(OVERRIDABLE_POLICIES)


def _copy(qos: QoSProfile) -> QoSProfile:
    return QoSProfile(history=qos.history, depth=qos.depth, reliability=qos.reliability, durability=qos.durability,
                      deadline=qos.deadline, lifespan=qos.lifespan, liveliness=qos.liveliness,
                      liveliness_lease_duration=qos.liveliness_lease_duration,
                      avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def _overridden(create, kind: str, topic: str, qos: QoSProfile):
    try:
        return create(_copy(qos))  # rclpy writes the overrides into the profile it is given
    except (RuntimeError, InvalidQosOverridesError, ParameterException, InvalidParameterTypeException,
            ValueError, TypeError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ConfigurationError(f'bad QoS override for the {kind} of {topic} (qos_overrides.{topic}.{kind}.*): '
                                 f'{reason}') from None


def create_publisher(node, msg_type, topic: str, qos: QoSProfile):
    """``node.create_publisher`` with the standard QoS override parameters; ConfigurationError on a bad one."""
    return _overridden(lambda profile: node.create_publisher(msg_type, topic, profile,
                                                             qos_overriding_options=overridable()),
                       'publisher', topic, qos)


def create_subscription(node, msg_type, topic: str, callback, qos: QoSProfile, raw: bool = False):
    """``node.create_subscription`` with the standard QoS override parameters; ConfigurationError on a bad one.
    ``raw``: the callback gets the serialized message (bytes)."""
    return _overridden(lambda profile: node.create_subscription(msg_type, topic, callback, profile,
                                                                qos_overriding_options=overridable(), raw=raw),
                       'subscription', topic, qos)
