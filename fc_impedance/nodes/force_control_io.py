"""The ROS face of force control (fc_impedance/core/pressing.py): the topics and services a user presses with.

On the controller (``ForceControlIO``):
- ``~/target_wrench`` (geometry_msgs/WrenchStamped, as FZI's cartesian_force_controller): the set-point, the force
  the tool should exert on the surface, in ``header.frame_id`` ('' the force_control.frame, the base frame or the
  tool frame); a moment must be zero. On sim time it applies from the step of its stamp (at once if that step was
  answered). A refused one is counted and reported as a rejected input, with the reason;
- ``~/start_force_control``, ``~/stop_force_control`` (std_srvs/Trigger, as UR's force mode): on and off, bump-free;
  refused with the reason (no sound force, already on, ...);
- ``~/calibrate`` (std_srvs/Trigger): a calibration of the sensorless estimate in free space (the reply says how
  long it moves; the result comes in the status and the log, and in calibration.file);
- ``~/force_setpoint`` (WrenchStamped, base frame, latched): the set-point in use, published when it changes,
  stamped with the step it took effect; NaN forces while force control is off. A recorder keeps it, so a bag says
  what the loop pressed for (fc_impedance.bags reads it back).

On the trajectory node (``TargetSchedule``): the set-points of ``target_wrench.schedule``, each published on
``target_wrench.topic`` with the reference sample of its step (the first at or after its time), stamped with it:
a scenario's set-point step goes over the real topic, as a user's node would send it.
"""

import math
import time

from geometry_msgs.msg import WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.core.force_control import parse_target_schedule, scheduled_steps
from fc_impedance.core.stamps import step_stamp_ns

#: A set-point may come from a user's node at any time: reliable, so none is lost; volatile, as FZI's topic.
TARGET_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: The set-point in use: latched (a late subscriber gets the current one), deep enough for a recorder's backlog.
SETPOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
OFF = (math.nan,) * 3


class ForceControlIO:
    """The controller node's force-control topics and services over ``core`` (an ImpedanceController)."""

    def __init__(self, node, core, base_frame: str):
        self._node, self._core, self._base_frame = node, core, base_frame
        node.create_subscription(WrenchStamped, '~/target_wrench', self._on_target, TARGET_QOS)
        node.create_service(Trigger, '~/start_force_control', self._trigger(core.start_force_control))
        node.create_service(Trigger, '~/stop_force_control', self._trigger(core.stop_force_control))
        node.create_service(Trigger, '~/calibrate', self._trigger(core.start_calibration))
        self._setpoint_pub = node.create_publisher(WrenchStamped, '~/force_setpoint', SETPOINT_QOS)
        self._published = None

    @staticmethod
    def _trigger(request):
        def serve(_, response):
            try:
                response.success, response.message = True, request()
            except FcImpedanceError as error:
                response.success, response.message = False, str(error)
            return response
        return serve

    def _on_target(self, msg) -> None:
        force, torque = msg.wrench.force, msg.wrench.torque
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self._core.on_target_wrench(stamp, msg.header.frame_id,
                                    (force.x, force.y, force.z, torque.x, torque.y, torque.z), time.monotonic())

    def after_step(self, ns: int) -> None:
        """Publish the set-point in use when it changed (called after each command, with its stamp)."""
        loop = self._core.force_loop
        value = tuple(loop.base_target().tolist()) if loop.engaged and not loop.releasing else OFF
        if value == self._published or (value == OFF and self._published is None):
            return
        self._published = value
        msg = WrenchStamped()
        msg.header.frame_id = self._base_frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = value
        self._setpoint_pub.publish(msg)


class TargetSchedule:
    """The trajectory node's scheduled set-points (module docstring); ``params`` the trajectory's."""

    def __init__(self, node, params: dict):
        self._entries = parse_target_schedule(params['target_wrench.schedule'])  # ConfigurationError: the reason
        self._rate = params['control_rate_hz']
        self._frame_id = params['target_wrench.frame_id']
        self._steps = dict(scheduled_steps(params['target_wrench.schedule'], self._rate))
        self._publisher = node.create_publisher(WrenchStamped, params['target_wrench.topic'], TARGET_QOS) \
            if self._entries else None
        self._next = 0  # off sim time: the first entry not yet published

    def on_step(self, k: int) -> None:
        """Sim time: the reference of step k goes out; its set-point, if one is scheduled for it, too."""
        if self._publisher is not None and k in self._steps:
            self._publish(step_stamp_ns(k, self._rate), self._steps[k])

    def on_wall(self, ns: int, t: float) -> None:
        """Off sim time: every entry due by t (s since the first tick), stamped now."""
        while self._publisher is not None and self._next < len(self._entries) and self._entries[self._next][0] <= t:
            self._publish(ns, self._entries[self._next][1])
            self._next += 1

    def _publish(self, ns: int, values) -> None:
        msg = WrenchStamped()
        msg.header.frame_id = self._frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = values
        self._publisher.publish(msg)
