"""A focused reproducer of a native crash at teardown: simulator-like entities torn down beside a state flood.

    nice -n 19 .venv/bin/python bench/teardown_churn.py [--victim mimic|simulator] [--processes 20]
        [--cycles 20] [--order current] [--busy 2]

Beside it run a flood (this script, role ``flood``: JointState at ``--rate`` on /joint_states, reliable, and a
/clock subscription, as fc_impedance.tools.state_flood) and a sink (role ``sink``: a /joint_states and /clock
subscriber, the controller's part of the traffic). Then ``--processes`` victim processes run one after another:
- ``mimic``: ``--cycles`` times in one process, a context, a node with the simulator's entities (publishers of
  /clock, /joint_states, /wall/wrench, ~/status, /diagnostics, subscriptions of the commands and the progress,
  two services, a timer; rclpy's default event handlers on each), an EventsExecutor spinning ``--spin-s`` while a
  1 ms timer publishes /clock and /joint_states, then torn down in ``--order``;
- ``simulator``: the simulator executable itself, real time, ``--sim-s`` of sim time (its own teardown).
Counts the victims that exited non-zero and prints their native-looking stderr lines. DDS on loopback.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
ORDERS = ('current', 'remove_first', 'destroy_first', 'shutdown_first', 'no_event_handlers', 'single')
NATIVE_SIGNS = ('malloc', 'free(): ', 'corrupted', 'double free', 'Fatal Python error', 'Segmentation fault',
                'Aborted', 'terminate called', 'core dumped', 'munmap_chunk')



def _helper_node(name: str):
    """(stop flags, context, node) of a helper process: SIGINT and SIGTERM only note a stop, rclpy installs none."""
    import signal

    import rclpy
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    return stop, context, rclpy.create_node(name, context=context)

def reliable(depth=10):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def role_flood(rate: float) -> int:
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    stop, context, node = _helper_node('churn_flood')
    node.create_subscription(Clock, '/clock', lambda _msg: None, 10)
    publisher = node.create_publisher(JointState, '/joint_states', reliable())
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    msg = JointState(name=['joint1', 'joint2'], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    sent, owed, tick = 0, 0.0, time.perf_counter()
    print('churn flood: ready', flush=True)
    while not stop:
        executor.spin_once(timeout_sec=0.0)
        now = time.perf_counter()
        owed, tick = owed + (now - tick) * rate, now
        while owed >= 1.0:
            msg.header.stamp.nanosec = (sent * 125_000) % 1_000_000_000
            publisher.publish(msg)
            sent, owed = sent + 1, owed - 1.0
        time.sleep(0.001)
    print(f'churn flood: sent {sent}', flush=True)
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    return 0


def role_sink() -> int:
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    stop, context, node = _helper_node('churn_sink')
    commands = node.create_publisher(Float64MultiArray, '/effort_controller/commands', reliable())
    command = Float64MultiArray(data=[0.0, 0.0])
    received = [0]

    def on_state(_msg):
        received[0] += 1
        if received[0] % 8 == 0:
            commands.publish(command)
    node.create_subscription(JointState, '/joint_states', on_state, reliable())
    node.create_subscription(Clock, '/clock', lambda _msg: None, 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    print('churn sink: ready', flush=True)
    while not stop:
        executor.spin_once(timeout_sec=0.05)
    print(f'churn sink: received {received[0]}', flush=True)
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    return 0


def build_mimic(context, no_event_handlers: bool):
    """A node with the simulator's entities (fc_sim.nodes.simulator_node), on ``context``."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, TimeReference
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool, Trigger
    pub_events = {'event_callbacks': PublisherEventCallbacks(use_default_callbacks=False)} if no_event_handlers else {}
    sub_events = ({'event_callbacks': SubscriptionEventCallbacks(use_default_callbacks=False)}
                  if no_event_handlers else {})
    node = Node('simulator', context=context)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    clock_pub = node.create_publisher(Clock, '/clock', reliable(), **pub_events)
    state_pub = node.create_publisher(JointState, '/joint_states', reliable(), **pub_events)
    node.create_publisher(WrenchStamped, '/wall/wrench', reliable(), **pub_events)
    status_pub = node.create_publisher(DiagnosticStatus, '~/status', latched, **pub_events)
    node.create_publisher(DiagnosticArray, '/diagnostics', reliable(), **pub_events)
    node.create_subscription(Float64MultiArray, '/effort_controller/commands', lambda _msg: None, reliable(),
                             raw=True, **sub_events)
    node.create_subscription(TimeReference, '/lockstep/progress', lambda _msg: None, reliable(100), **sub_events)
    node.create_service(Trigger, '~/reset', lambda _req, res: res)
    node.create_service(SetBool, '~/pause', lambda _req, res: res)
    state = JointState(name=['joint1', 'joint2'], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    clock, step = Clock(), [0]

    def tick():
        step[0] += 1
        clock.clock.sec, clock.clock.nanosec = divmod(step[0] * 1_000_000, 1_000_000_000)
        clock_pub.publish(clock)
        state.header.stamp = clock.clock
        state_pub.publish(state)
    node.create_timer(0.001, tick)
    node.create_timer(0.02, lambda: status_pub.publish(DiagnosticStatus(name='simulator')))
    return node


def role_mimic(cycles: int, spin_s: float, order: str) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental.events_executor import EventsExecutor
    for _ in range(cycles):
        context = rclpy.Context()
        rclpy.init(args=[], context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        node = build_mimic(context, order == 'no_event_handlers')
        executor = (SingleThreadedExecutor if order == 'single' else EventsExecutor)(context=context)
        executor.add_node(node)
        end = time.monotonic() + spin_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        if order == 'remove_first':
            executor.remove_node(node)
            executor.shutdown()
            node.destroy_node()
        elif order == 'destroy_first':
            node.destroy_node()
            executor.shutdown()
        elif order == 'shutdown_first':
            context.try_shutdown()
            executor.shutdown()
            node.destroy_node()
        else:  # current, no_event_handlers, single: fc_impedance.nodes._spin_node, then run_node
            executor.shutdown()
            node.destroy_node()
        context.try_shutdown()
    return 0


def start(args, log_path, env):
    log = open(log_path, 'w')  # noqa: SIM115 (closed by the caller)
    process = subprocess.Popen(['nice', '-n', '19', *args], stdout=log, stderr=subprocess.STDOUT, env=env,
                               cwd=ROOT, start_new_session=True)
    process.log, process.log_path = log, log_path
    return process


def wait_ready(process, text, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while text not in Path(process.log_path).read_text() and time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f'{process.args} ended: {Path(process.log_path).read_text()[-500:]}')
        time.sleep(0.1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--role', choices=('main', 'flood', 'sink', 'mimic'), default='main')
    parser.add_argument('--victim', choices=('mimic', 'simulator'), default='mimic')
    parser.add_argument('--processes', type=int, default=20, help='victim processes, one after another')
    parser.add_argument('--cycles', type=int, default=20, help='mimic: build/spin/teardown cycles per process')
    parser.add_argument('--spin-s', type=float, default=0.2, help='mimic: spinning per cycle (wall s)')
    parser.add_argument('--sim-s', type=float, default=0.3, help='simulator: sim time per run (s)')
    parser.add_argument('--order', choices=ORDERS, default='current', help='mimic: the teardown')
    parser.add_argument('--rate', type=float, default=8000.0, help='flood messages per second')
    parser.add_argument('--busy', type=int, default=2)
    parser.add_argument('--logs', type=Path, default=Path('/tmp/teardown_churn'))
    args = parser.parse_args(argv)
    if args.role == 'flood':
        return role_flood(args.rate)
    if args.role == 'sink':
        return role_sink()
    if args.role == 'mimic':
        return role_mimic(args.cycles, args.spin_s, args.order)
    args.logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    me = [sys.executable, str(Path(__file__).resolve())]
    busy = [subprocess.Popen(['nice', '-n', '19', 'python3', '-c', 'while True: pass']) for _ in range(args.busy)]
    helpers, failures, started = [], [], time.monotonic()
    try:
        sink = start([*me, '--role', 'sink'], args.logs / 'sink.log', env)
        helpers.append(sink)
        flood = start([*me, '--role', 'flood', '--rate', f'{args.rate:g}'], args.logs / 'flood.log', env)
        helpers.append(flood)
        wait_ready(sink, 'churn sink: ready')
        wait_ready(flood, 'churn flood: ready')
        config = ROOT / 'config' / 'case1_force_cancel.yaml'
        for index in range(args.processes):
            log_path = args.logs / f'victim_{index}.log'
            if args.victim == 'mimic':
                command = [*me, '--role', 'mimic', '--cycles', str(args.cycles), '--spin-s', f'{args.spin_s:g}',
                           '--order', args.order]
            else:
                command = [str(Path(sys.executable).parent / 'simulator'), '--ros-args', '--params-file', str(config),
                           '-p', 'simulator:timing:=realtime', '-p', f'simulator:duration_s:={args.sim_s:g}',
                           '-p', 'simulator:wait_for_subscribers:=1']
            victim = start(command, log_path, env)
            try:
                victim.wait(timeout=600)
            except subprocess.TimeoutExpired:
                os.killpg(victim.pid, 9)
                victim.wait()
            victim.log.close()
            text = log_path.read_text(errors='replace')
            lines = [line for line in text.splitlines() if any(sign in line for sign in NATIVE_SIGNS)]
            if victim.returncode != 0 or lines:
                failures.append(index)
                print(f'victim {index}: exit {victim.returncode}; log {log_path}', flush=True)
                for line in lines[:12]:
                    print(f'    {line}', flush=True)
            else:
                log_path.unlink()
    finally:
        for process in helpers:
            if process.poll() is None:
                os.killpg(process.pid, 2)
        for process in helpers:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, 9)
                process.wait()
            process.log.close()
        for process in busy:
            process.kill()
            process.wait()
    teardowns = args.processes * (args.cycles if args.victim == 'mimic' else 1)
    print(f"teardown_churn: {len(failures)} of {args.processes} victim processes failed ({args.victim}"
          + (f', {args.cycles} cycles each, order {args.order}' if args.victim == 'mimic' else '')
          + f'; {teardowns} teardowns; flood {args.rate:g}/s; {args.busy} busy loops; '
          f'{time.monotonic() - started:.0f} s)', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
