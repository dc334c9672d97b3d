"""Health of a node on /diagnostics (diagnostic_msgs/DiagnosticArray), the topic diagnostic_aggregator and
rqt_robot_monitor read.

``DiagnosticsPublisher(node, hardware_id, health)`` publishes, every ``period_s`` of wall time (default 1 s) and on
``publish()``, an array with one DiagnosticStatus named 'fc_impedance: <node name>': level OK / WARN / ERROR, a
message with the reason, and the node's key-values. ``health()`` returns (level, message, values dict); levels are
the DiagnosticStatus bytes (``OK``, ``WARN``, ``ERROR`` below).

QoS: reliable, volatile, depth 10, like rclcpp's diagnostic_updater: health is a stream of snapshots, a late
subscriber waits for the next one (at most a period).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DIAGNOSTICS_TOPIC = '/diagnostics'
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_PERIOD_S = 1.0
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', DiagnosticStatus.STALE: 'STALE'}


def key_values(values: dict) -> list:
    return [KeyValue(key=str(key), value=str(value)) for key, value in values.items()]


class DiagnosticsPublisher:
    """One node's DiagnosticStatus on /diagnostics, on a steady wall timer."""

    def __init__(self, node, hardware_id: str, health, period_s: float = DIAGNOSTICS_PERIOD_S):
        self._node = node
        self._health = health
        self._publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._status = DiagnosticStatus(name=f'fc_impedance: {node.get_name()}', hardware_id=hardware_id)
        self._wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.published = 0
        node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        level, message, values = self._health()
        status = self._status
        status.level, status.message, status.values = level, message, key_values(values)
        # Stamped with the wall clock: /diagnostics is read by people and tools, not by the sim-time loop.
        self._publisher.publish(DiagnosticArray(header=self._header(), status=[status]))
        self.published += 1

    def _header(self):
        array = DiagnosticArray()
        array.header.stamp = self._wall.now().to_msg()
        return array.header
