"""A flood of foreign joint states, as a misconfigured or hostile node puts on a shared /joint_states.

    python -m fc_impedance.tools.state_flood [--rate 8000] [--stamps offgrid|zero|foreign] [--from-clock 0.2]

Publishes JointState messages at ``--rate`` per second (in batches each millisecond) with ros2_control's QoS
(reliable, keep last 10), from when ``--subscribers`` matched and /clock reached ``--from-clock``, until SIGINT or
SIGTERM (a stall of the process is not made up for), then prints how many it sent and exits 0:
- ``offgrid``: the controller's own joints, stamped half a period after the latest /clock (near-current, off the
  state source's grid: what a second driver of the same joints looks like on sim time);
- ``zero``: the same joints stamped 0 (what several tools publish);
- ``foreign``: other joints (a gripper's broadcaster on the shared topic).
Test equipment for test/test_ros_processes.py and bench/bench_flood.py; DDS settings come from the environment.
"""

import argparse
import signal
import sys
import time

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from fc_impedance.core.stamps import NS_PER_S
from fc_impedance.nodes import JOINT_STATES_TOPIC, TEARDOWN_LIMIT_S
from fc_impedance.nodes.wire import JointStateCodec
from fc_impedance.stop import TeardownWatchdog

#: rclcpp::SystemDefaultsQoS() as Fast DDS resolves it (joint_state_broadcaster's publisher).
ROS2_CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
STAMP_KINDS = ('offgrid', 'zero', 'foreign')
#: The most the flood owes (s of its rate) when the process was stopped for longer.
BACKLOG_S = 0.01


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=8000.0, help='messages per second (default 8000)')
    parser.add_argument('--stamps', choices=STAMP_KINDS, default='offgrid')
    parser.add_argument('--joints', nargs='+', default=['joint1', 'joint2'])
    parser.add_argument('--control-rate', type=float, default=1000.0, help='the state source grid (Hz)')
    parser.add_argument('--subscribers', type=int, default=1, help='start once this many subscriptions matched')
    parser.add_argument('--from-clock', type=float, default=0.0, help='flood once /clock reached this (s); 0: at once')
    parser.add_argument('--topic', default=JOINT_STATES_TOPIC, help='where to flood (another topic: the cost of the '
                        'flooding process alone)')
    args = parser.parse_args(argv)
    if args.rate <= 0.0 or len(args.joints) != 2:
        parser.error('--rate must be > 0 and --joints name two joints')
    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('state_flood', context=context)
    latest_clock = [0]
    node.create_subscription(Clock, '/clock', lambda msg: latest_clock.__setitem__(
        0, msg.clock.sec * NS_PER_S + msg.clock.nanosec), 10)
    publisher = node.create_publisher(JointState, args.topic, ROS2_CONTROL_QOS)
    names = args.joints if args.stamps != 'foreign' else ['gripper_left', 'gripper_right']
    writer = JointStateCodec(names)
    half_period_ns = round(0.5e9 / args.control_rate)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    started, ready = None, False
    sent, owed, tick = 0, 0.0, time.perf_counter()
    try:
        while not stop:
            if started is None:  # flood once the controller (and any listener) can hear it, and say when
                executor.spin_once(timeout_sec=0.01)
                if publisher.get_subscription_count() < args.subscribers:
                    continue
                if not ready:
                    ready = True
                    print(f'state_flood: ready, {args.subscribers} subscription(s) matched', flush=True)
                if latest_clock[0] < args.from_clock * 1e9:
                    continue
                started = time.monotonic()
                print(f'state_flood: flooding from monotonic {started:.6f} s', flush=True)
                tick = time.perf_counter()
            executor.spin_once(timeout_sec=0.0)
            now = time.perf_counter()
            # At most BACKLOG_S of messages owed: after a stall of the process the flood goes on at its rate instead
            # of publishing the whole stall's worth at once; a signal ends the batch in progress.
            owed = min(owed + (now - tick) * args.rate, max(1.0, BACKLOG_S * args.rate))
            tick = now
            while owed >= 1.0 and not stop:
                ns = 0 if args.stamps == 'zero' else latest_clock[0] + half_period_ns
                publisher.publish(writer.write(ns, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
                sent += 1
                owed -= 1.0
            time.sleep(0.001)
    finally:
        print(f'state_flood: sent {sent} {args.stamps} states', flush=True)
        watchdog = TeardownWatchdog(TEARDOWN_LIMIT_S, 'state_flood')  # as a node's: its exit is not left to SIGKILL
        watchdog.start()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        watchdog.cancel()
    return 0


if __name__ == '__main__':
    sys.exit(main())
