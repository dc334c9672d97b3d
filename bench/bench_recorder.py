"""Recorder benchmark: the highest message rate the ``recorder`` process sustains with zero loss, and its CPU.

The recorder runs as its own process (``.venv/bin/recorder``, as deployed); this process publishes the graph's five
streams (/joint_states, /wall/wrench, /effort_controller/commands, /reference, /clock; realistic messages, each with
a sequence number) at an increasing rate per topic for a few seconds, then stops the recorder with SIGINT and counts
what the bag holds (every sequence number must be there, once). The recorder's CPU is read from /proc/<pid>/stat
over the publishing window plus the drain that follows. Medians of ``--repeats`` runs per rate (the machine has two
cores, shared with this publisher: compare figures from one run, not across days).

    .venv/bin/python bench/bench_recorder.py [--rates 1000,2000,...] [--seconds 3] [--repeats 3]
"""

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from geometry_msgs.msg import Transform, Twist, WrenchStamped  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint  # noqa: E402

from fc_impedance.bags.reader import read_bag  # noqa: E402

RECORDER = Path(sys.executable).with_name('recorder')
TOPICS = ['/joint_states', '/wall/wrench', '/effort_controller/commands', '/reference', '/clock']
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # as the graph publishes (nodes/qos.py)
TICKS_PER_S = 1000
CLK_TCK = os.sysconf('SC_CLK_TCK')


def _messages():
    """One message per topic, as the graph fills them; ``stamp(k)`` writes sequence number k into all five."""
    joints = JointState(name=['joint1', 'joint2'], position=[0.0, 1.5], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    wrench = WrenchStamped()
    wrench.header.frame_id = 'world'
    command = Float64MultiArray(data=[0.0, 0.0])
    reference = MultiDOFJointTrajectory(joint_names=['end_effector'])
    reference.points = [MultiDOFJointTrajectoryPoint(transforms=[Transform()], velocities=[Twist()],
                                                     accelerations=[Twist()])]
    clock = Clock()
    stamped = (joints.header.stamp, wrench.header.stamp, reference.header.stamp, clock.clock)

    def stamp(k):
        sec, nanosec = divmod(k * 1_000_000, 1_000_000_000)
        for s in stamped:
            s.sec, s.nanosec = sec, nanosec
        command.data[0] = float(k)

    return [joints, wrench, command, reference, clock], stamp


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


def run_once(rate_per_topic: int, seconds: float, compression: str) -> dict:
    """One recorder process, ``rate_per_topic`` messages/s on each of the five topics for ``seconds``."""
    with tempfile.TemporaryDirectory() as tmp:
        output = Path(tmp) / 'bag'
        process = subprocess.Popen(
            [str(RECORDER), '--ros-args', '-p', f'output:={output}', '-p', f'topics:=[{",".join(TOPICS)}]',
             '-p', f'compression:={compression}'], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        log = []
        reader = threading.Thread(target=lambda: log.extend(process.stderr), daemon=True)
        reader.start()
        context = rclpy.Context()
        rclpy.init(args=[], context=context)
        node = rclpy.create_node('bench_publisher', context=context)
        try:
            messages, stamp = _messages()
            publishers = [node.create_publisher(type(m), t, QOS) for m, t in zip(messages, TOPICS, strict=True)]
            deadline = time.monotonic() + 60.0
            while not (all(p.get_subscription_count() for p in publishers)
                       and sum('publisher matched' in line for line in log) >= len(TOPICS)):
                if time.monotonic() > deadline or process.poll() is not None:
                    raise RuntimeError('the recorder did not match:\n' + ''.join(log))
                time.sleep(0.02)
            per_tick = max(1, round(rate_per_topic / TICKS_PER_S))
            ticks = int(seconds * TICKS_PER_S)
            cpu0, start = _cpu_seconds(process.pid), time.perf_counter()
            sent = 0
            for tick in range(ticks):
                for _ in range(per_tick):
                    stamp(sent)
                    for publisher, message in zip(publishers, messages, strict=True):
                        publisher.publish(message)
                    sent += 1
                wait = start + (tick + 1) / TICKS_PER_S - time.perf_counter()
                if wait > 0.0:
                    time.sleep(wait)
            published_s = time.perf_counter() - start
            time.sleep(0.5)  # let the recorder drain its queues
            cpu, window = _cpu_seconds(process.pid) - cpu0, time.perf_counter() - start
            process.send_signal(signal.SIGINT)
            process.wait(timeout=60)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
            reader.join(5)
            process.stderr.close()
            node.destroy_node()
            context.try_shutdown()
        data = read_bag(output, TOPICS)
        expected = np.arange(sent)
        complete = {t: np.array_equal(np.sort(_sequence(t, data[t])), expected) for t in TOPICS}
        recorded = sum(len(data[t]) for t in TOPICS)
    total = sent * len(TOPICS)
    return {'offered': total / published_s, 'sent': total, 'recorded': recorded, 'lossless': all(complete.values()),
            'cpu_percent': 100.0 * cpu / window, 'cpu_us_per_msg': 1e6 * cpu / total}


def _sequence(topic, messages):
    if topic == '/effort_controller/commands':
        return messages.field(lambda m: m.data[0], dtype=np.int64)
    if topic == '/clock':
        return messages.field(lambda m: (m.clock.sec * 10**9 + m.clock.nanosec) // 10**6, dtype=np.int64)
    return messages.header_stamps_ns() // 10**6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', default='1000,2000,3000,4000,5000,6000',
                        help='messages/s per topic to try, comma-separated (five topics)')
    parser.add_argument('--seconds', type=float, default=3.0, help='publishing time per run (s)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--compression', default='zstd', choices=['zstd', 'none'])
    args = parser.parse_args()
    print(f'recorder benchmark: 5 topics, {args.seconds:g} s per run, median of {args.repeats}, '
          f'compression {args.compression}, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, '
          f'load average {os.getloadavg()[0]:.2f} (other work on the machine makes losses more likely)')
    print(f'{"per topic":>10} {"offered msg/s":>14} {"recorded/sent":>16} {"lossless":>9} {"CPU %":>7} '
          f'{"CPU us/msg":>11}')
    best = None
    for rate in [int(r) for r in args.rates.split(',')]:
        runs = [run_once(rate, args.seconds, args.compression) for _ in range(args.repeats)]
        lossless = sum(r['lossless'] for r in runs)
        offered = statistics.median(r['offered'] for r in runs)
        cpu = statistics.median(r['cpu_percent'] for r in runs)
        per_msg = statistics.median(r['cpu_us_per_msg'] for r in runs)
        recorded = statistics.median(r['recorded'] for r in runs)
        sent = statistics.median(r['sent'] for r in runs)
        print(f'{rate:>10} {offered:>14.0f} {f"{recorded:.0f}/{sent:.0f}":>16} {f"{lossless}/{len(runs)}":>9} '
              f'{cpu:>7.1f} {per_msg:>11.1f}', flush=True)
        if lossless == len(runs):
            best = (offered, cpu, per_msg)
        else:
            break
    print(f'load average at the end {os.getloadavg()[0]:.2f}')
    if best:
        print(f'sustained with zero loss (all runs): {best[0]:.0f} messages/s across 5 topics, recorder CPU '
              f'{best[1]:.0f} % of one core ({best[2]:.1f} us per message)')
    else:
        print('no rate tried was recorded without loss')


if __name__ == '__main__':
    main()
