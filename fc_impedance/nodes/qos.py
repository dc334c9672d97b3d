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
- /wall/wrench: reliable, TRANSIENT LOCAL, depth 100. The controller creates this subscription when it is switched
  to hogan mid-run; transient local hands it the wrench of the step it is about to answer, which was published
  before the subscription existed.
- /clock, published: reliable, volatile, depth 100. A reliable writer serves both rclpy's TimeSource readers (best
  effort, depth 1: rclpy/time_source.py) and the trajectory node's own reliable reader.
- /clock, the trajectory node's trigger: reliable, volatile, depth 100. One reference per tick; a dropped tick would
  stall lockstep, so the node does not rely on the TimeSource's best-effort reader for it.
- ~/status: reliable, TRANSIENT LOCAL, depth 1 ("latched"): a late subscriber gets the latest status (e.g. the
  simulator's 'finished').
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Depth of the per-step streams.
STREAM_DEPTH = 100


def _stream(durability=DurabilityPolicy.VOLATILE, depth=STREAM_DEPTH) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


JOINT_STATE_QOS = _stream()
COMMAND_QOS = _stream()
REFERENCE_QOS = _stream()
WRENCH_QOS = _stream(DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_PUBLISHER_QOS = _stream()
CLOCK_TRIGGER_QOS = _stream()
STATUS_QOS = _stream(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)
