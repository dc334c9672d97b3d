"""What the controller spends on one joint state it receives (issue 12): refused from the bytes, read from the
bytes, or converted by rclpy; and one rclpy log call with throttle_duration_sec, which the refusal paths avoid.
Also the loop's other messages read from their bytes against rclpy's conversion (issues 10, 11): the reference (the
controller), the tagged command (the simulator) and the /clock tick (the trajectory node).

    .venv/bin/python bench/bench_state_screen.py [--calls 20000]

The controller node (case1_force_cancel; the Panda's for the 7-joint reading) is built in this process and its
subscription callback is called with serialized messages directly, so no middleware time is in the figures:
median µs per call over 5 passes. DDS on loopback; a random ROS_DOMAIN_ID unless set.
"""

import argparse
import os
import random
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))

import rclpy  # noqa: E402
import yaml  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from fc_impedance.nodes.controller_node import ImpedanceControllerNode  # noqa: E402
from fc_impedance.nodes.messages import (  # noqa: E402
    ClockWriter,
    CommandWriter,
    JointStateScreen,
    JointStateVectorWriter,
    JointStateWriter,
    PoseReferenceWriter,
    ReferenceScreen,
    read_clock_ns,
    read_serialized_command,
)


def _flat(section, prefix=''):
    for key, value in section.items():
        if isinstance(value, dict):
            yield from _flat(value, f'{prefix}{key}.')
        else:
            yield f'{prefix}{key}', value


def _controller(config):
    params = yaml.safe_load((ROOT / 'config' / config).read_text())['impedance_controller']['ros__parameters']
    overrides = [Parameter(name, value=value) for name, value in _flat(params)]
    return ImpedanceControllerNode(parameter_overrides=[*overrides, Parameter('use_sim_time', value=True)])


def _median_us(call, calls):
    passes = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        passes.append((time.perf_counter() - start) / calls * 1e6)
    return statistics.median(passes)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--calls', type=int, default=20000)
    args = parser.parse_args(argv)
    rclpy.init()
    try:
        node = _controller('case1_force_cancel.yaml')
        node._last_ns = 5_000_000_000  # as mid-run: the last state answered at t = 5 s
        ours, gripper = JointStateWriter(['joint1', 'joint2']), JointStateWriter(['gripper_l', 'gripper_r'])
        print(f'bench_state_screen: µs per call, median of 5 passes of {args.calls}')
        for label, raw in (('off the grid (t + 0.5 ms)', ours.fill(5_000_500_000, *[0.0] * 6)),
                           ('stamped 0', ours.fill(0, *[0.0] * 6)),
                           ("another arm's joints", gripper.fill(5_000_500_000, *[0.0] * 6))):
            cost = _median_us(lambda raw=raw: node._on_serialized_state(raw), args.calls)
            print(f'  refused, {label:26}: {cost:7.2f}')
        logger = node.get_logger()
        print(f"  rclpy logger.warning(..., throttle_duration_sec=1.0), throttled: "
              f"{_median_us(lambda: logger.warning('x', throttle_duration_sec=1.0), args.calls // 10):7.2f}")
        node.destroy_node()
        panda = [f'panda_joint{i}' for i in range(1, 8)]
        for label, names, raw in (
                ("the paper's arm", ['joint1', 'joint2'], ours.fill(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)),
                ('the Panda (7 joints)', panda, JointStateVectorWriter(panda).fill(1, [0.1] * 7, [0.2] * 7,
                                                                                   [0.3] * 7))):
            screen = JointStateScreen(names)
            fast = _median_us(lambda raw=raw, screen=screen: screen.read(raw), args.calls)
            full = _median_us(lambda raw=raw: deserialize_message(raw, JointState), args.calls)
            print(f'  read {label:21}: from the bytes {fast:6.2f}, rclpy deserialize_message {full:6.2f}')
        reference = PoseReferenceWriter('panda_link0').fill(1, (0.5, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0), (0.1,) * 3,
                                                            (0.2,) * 3)
        screen = ReferenceScreen()
        screen.learn(deserialize_message(reference, MultiDOFJointTrajectory), reference)
        command = CommandWriter(7).fill(1, [0.5] * 7)
        tick = ClockWriter().fill(1)
        for label, fast_read, raw, msg_type in (
                ('the 3-D reference', screen.read, reference, MultiDOFJointTrajectory),
                ('a 7-joint command', read_serialized_command, command, Float64MultiArray),
                ('a /clock tick', read_clock_ns, tick, Clock)):
            fast = _median_us(lambda raw=raw, fast_read=fast_read: fast_read(raw), args.calls)
            full = _median_us(lambda raw=raw, msg_type=msg_type: deserialize_message(raw, msg_type), args.calls)
            print(f'  read {label:21}: from the bytes {fast:6.2f}, rclpy deserialize_message {full:6.2f}')
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
