"""``trajectory``: streams the reference x_d, x_d', x_d'' (fc_impedance.core.reference) on /reference.

On sim time it publishes one sample per /clock message, each stamped with the time it is sampled at, one step
ahead: with ``lookahead_steps`` n (default 1) the tick t_k brings the sample for t_k + n T (and, on the first tick or
after a jump of the clock, those from t_k on). So the reference for a step is at the controller before the
simulator's state for it, and the trajectory node is off the state -> command path: in lockstep still one reference
per step, across processes one hop less per step, and in real time the simulator can publish /clock t_k after the
command for t_k is in. (Publishing the sample for t_k on the tick t_k would put the trajectory node on the path.)
It listens to /clock with its own reliable subscription (qos.CLOCK_TRIGGER_QOS); rclpy's TimeSource
reader is best effort. Off sim time it publishes on a wall timer at control_rate_hz, stamped with the wall clock and
sampled at the time since its first tick.

Health on /diagnostics (1 Hz wall): OK while samples go out, WARN when no /clock tick came for CLOCK_SILENCE_S (sim
time: the simulator is paused, finished or gone).

Parameters: TRAJECTORY_SPECS (kind, center, radius, period_s, start_phase, control_rate_hz, lookahead_steps); the
shape can be changed while running (validated by building the new reference with the core builder; a rejected set
changes nothing).
"""

import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.builders import pose_reference_from_parameters
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import TRAJECTORY_SPECS
from fc_impedance.core.realtime import apply_realtime_scheduling
from fc_impedance.core.stamps import step_index, step_stamp_ns
from fc_impedance.nodes import CLOCK_TOPIC, REFERENCE_TOPIC, run_node
from fc_impedance.nodes.diagnostics import OK, WARN, DiagnosticsPublisher
from fc_impedance.nodes.force_control_io import TargetSchedule
from fc_impedance.nodes.qos import CLOCK_TRIGGER_QOS, REFERENCE_QOS
from fc_impedance.nodes.ros_parameters import candidate_values, declare_specs, read_specs
from fc_impedance.nodes.wire import ClockCodec, InvalidMessageError, ReferenceCodec

#: On sim time, no /clock tick for this long (wall s) is reported (WARN).
CLOCK_SILENCE_S = 2.0


class TrajectoryNode(Node):
    """Publishes the reference sample for every tick of the clock."""

    def __init__(self, node_name: str = 'trajectory', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_specs(self, TRAJECTORY_SPECS)
        self._params = read_specs(self, TRAJECTORY_SPECS)
        self._reference = self._build(self._params)
        self._writer = ReferenceCodec(self._params['base_frame'])
        self._clock_codec = ClockCodec()
        self._publisher = self.create_publisher(MultiDOFJointTrajectory, REFERENCE_TOPIC, REFERENCE_QOS)
        self._targets = TargetSchedule(self, self._params)  # set-points of target_wrench.schedule, if any
        self.samples = 0
        self._on_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._rate = self._params['control_rate_hz']
        self._lookahead = self._params['lookahead_steps']
        self.scheduling = apply_realtime_scheduling(self._params['realtime.sched_priority'],
                                                    self._params['realtime.cpu'])
        for warning in self.scheduling.warnings:
            self.get_logger().warning(warning)
        #: Stamp ns -> x_d (3 floats) of every sample published, when a bring-up asks for it (None: not kept).
        self.sample_log = None
        self._published_up_to = None  # step index of the latest sample published on sim time
        self._last_tick = None        # step index of the latest /clock tick
        self._last_tick_wall = None   # monotonic time of it
        if self._on_sim_time:
            # Serialized: the tick's stamp is read from its bytes (rclpy's conversion of a Clock: ~5 us,
            # bench/bench_state_screen.py).
            self.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_serialized_clock, CLOCK_TRIGGER_QOS, raw=True)
        else:
            self._wall = Clock(clock_type=ClockType.SYSTEM_TIME)
            self._start_ns = None
            self.create_timer(1.0 / self._params['control_rate_hz'], self._on_timer,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.diagnostics = DiagnosticsPublisher(self, 'fc_impedance', self.health)

    def health(self):
        """(level, message, values) for /diagnostics."""
        values = {'kind': self._params['kind'], 'samples': self.samples,
                  'timing': 'sim time (/clock)' if self._on_sim_time else 'wall timer'}
        if self._on_sim_time:
            if self._last_tick is None:
                return OK, 'waiting for /clock', values
            values['last_tick_s'] = self._last_tick / self._rate
            silent = time.monotonic() - self._last_tick_wall
            if silent > CLOCK_SILENCE_S:
                return WARN, f'no /clock tick for {silent:.1f} s (simulator paused, finished or gone)', values
        return OK, f'{self.samples} reference samples published', values

    @staticmethod
    def _build(params):
        try:
            return pose_reference_from_parameters(params)
        except ConfigurationError:
            raise
        except ValueError as error:
            raise ConfigurationError(str(error)) from None

    def _validate_parameters(self, parameters) -> SetParametersResult:
        try:
            self._build(candidate_values(self._params, TRAJECTORY_SPECS, parameters))
        except ConfigurationError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        params = candidate_values(self._params, TRAJECTORY_SPECS, parameters)
        if params != self._params:
            self._reference, self._params = self._build(params), params

    def publish_sample(self, ns: int, t: float) -> None:
        """Publish the reference at time ``t`` (s) stamped ``ns``."""
        position, quaternion, velocity, acceleration = self._reference.sample_message(t)
        self._publisher.publish(self._writer.write(ns, position, quaternion, velocity, acceleration))
        self.samples += 1
        if self.sample_log is not None:
            self.sample_log[ns] = position

    def _on_serialized_clock(self, raw: bytes) -> None:
        try:
            ns = self._clock_codec.read(raw)
        except InvalidMessageError:
            return  # not a whole Clock: nothing to tick on
        self._on_clock(ns)

    def _on_clock(self, ns: int) -> None:
        """Publish the samples up to t_k + lookahead periods that no earlier tick covered (one in steady state)."""
        rate = self._rate
        k = step_index(ns, rate)
        last = self._published_up_to
        if last is None or last < k or last > k + self._lookahead or k == self._last_tick:
            first = k  # start, skipped ticks, a jump back (reset), or a repeated tick: the simulator's start-up
            # handshake re-sends step 0 until answered, and the samples may have gone out before discovery matched
        else:
            first = last + 1
        self._last_tick = k
        self._last_tick_wall = time.monotonic()
        period = 1.0 / rate
        for j in range(first, k + self._lookahead + 1):
            self._targets.on_step(j)
            self.publish_sample(step_stamp_ns(j, rate), j * period)  # t_j as the offline runner computes it
        self._published_up_to = k + self._lookahead

    def _on_timer(self) -> None:
        ns = self._wall.now().nanoseconds
        if self._start_ns is None:
            self._start_ns = ns
        self._targets.on_wall(ns, (ns - self._start_ns) / 1e9)
        self.publish_sample(ns, (ns - self._start_ns) / 1e9)


def main(args=None) -> int:
    return run_node(TrajectoryNode, 'trajectory', 'Reference trajectory node (circle or fixed point).', args)


if __name__ == '__main__':
    raise SystemExit(main())
