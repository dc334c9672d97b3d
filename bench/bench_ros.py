"""Speed of the ROS graph (issue 3): closed-loop steps per second of the lockstep graph at 1 kHz, in one process
(per executor) and across three processes, and in real-time mode the state -> command latency and missed cycles.

    .venv/bin/python bench/bench_ros.py [--scenario case1_force_cancel] [--duration 10] [--trials 3]
                                        [--skip-multiprocess] [--skip-realtime] [--json OUT.json]

A benchmark, not a test: numbers depend on the machine and its load. Targets (issue 3): in-process lockstep
>= 5000 steps/s, multi-process >= 1000 steps/s, real-time 1 kHz p99 latency < 500 us and < 0.1 % missed cycles.
DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); a random ROS_DOMAIN_ID is used unless one is set.
"""

import argparse
import gc
import json
import os
import random
import signal
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402

from fc_impedance.nodes import make_executor, spin_while  # noqa: E402
from fc_impedance.nodes.qos import STATUS_QOS  # noqa: E402
from fc_impedance.tools.bringup import Graph  # noqa: E402


def in_process(config, duration, executor, trials, timing='lockstep'):
    results = []
    for _ in range(trials):
        with Graph(config, duration=duration, timing=timing, executor=executor, collect=False) as graph:
            gc.freeze()  # as fc-bringup and the node executables do after start-up
            graph.run(timeout_sec=duration * 20 + 60)
            gc.unfreeze()
            sim = graph.simulator
            result = {'steps': sim.k, 'steps_per_s': graph.steps_per_second}
            if timing == 'realtime':
                result.update(latency_us=sim.latency_stats_us(), missed_cycles=sim.missed_cycles, ticks=sim.ticks,
                              missed_fraction=sim.missed_cycles / max(sim.ticks, 1),
                              command_timeouts=sim.command_timeouts)
            results.append(result)
    return results


def _console_script(name):
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise SystemExit(f'{path} is missing: run `make venv`')
    return str(path)


def multi_process(config, duration, executor, timing='lockstep'):
    """Three processes (the console scripts); the steps/s the simulator reports on its latched status.

    The overrides name the node (``-p simulator:duration_s:=...``): a plain ``-p duration_s:=...`` does not beat the
    simulator's own section of the parameter file."""
    ros_args = ['--ros-args', '--params-file', str(config)]
    processes = [subprocess.Popen([_console_script(name), '--executor', executor, *ros_args, *extra],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for name, extra in (('impedance_controller', []), ('trajectory', []),
                                     ('simulator', ['-p', f'simulator:duration_s:={float(duration)}', '-p',
                                                    f'simulator:timing:={timing}']))]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('bench_status_listener', context=context)
    status = {}

    def on_status(msg):
        status.update({value.key: value.value for value in msg.values})
    node.create_subscription(DiagnosticStatus, '/simulator/status', on_status, STATUS_QOS)
    executor_ = make_executor('events', context)
    executor_.add_node(node)
    try:
        ok = spin_while(executor_, lambda: status.get('state') not in ('finished', 'failed'), context,
                        timeout_sec=duration * 20 + 60)
        if not ok:
            raise SystemExit(f'multi-process run did not finish: status {status}')
        processes[2].wait(timeout=30)
    finally:
        for process in processes:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        executor_.shutdown()
        node.destroy_node()
        context.try_shutdown()
    return dict(status)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='case1_force_cancel')
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds per lockstep run')
    parser.add_argument('--realtime-duration', type=float, default=10.0, help='wall seconds of the real-time run')
    parser.add_argument('--trials', type=int, default=3)
    parser.add_argument('--skip-multiprocess', action='store_true')
    parser.add_argument('--skip-realtime', action='store_true')
    parser.add_argument('--json', type=Path, default=None, help='also write the results here')
    args = parser.parse_args(argv)
    config = ROOT / 'config' / f'{args.scenario}.yaml'
    report = {'scenario': args.scenario, 'ros_domain_id': os.environ['ROS_DOMAIN_ID']}
    print(f'bench_ros: {args.scenario}, lockstep {args.duration:g} s simulated at 1 kHz, {args.trials} trial(s)')

    for executor in ('events', 'single'):
        runs = in_process(config, args.duration, executor, args.trials)
        rates = [run['steps_per_s'] for run in runs]
        report[f'in_process_lockstep_{executor}'] = {'steps_per_s': rates, 'median': statistics.median(rates)}
        print(f'  in-process lockstep, {executor:6} executor: median {statistics.median(rates):7.0f} steps/s '
              f'(trials {", ".join(f"{r:.0f}" for r in rates)}; target >= 5000)')

    if not args.skip_multiprocess:
        for executor in ('events', 'single'):
            statuses = [multi_process(config, args.duration, executor) for _ in range(args.trials)]
            failed = [status for status in statuses if status.get('state') != 'finished']
            if failed:
                raise SystemExit(f'multi-process lockstep run failed: {failed[0]}')
            rates = [float(status['steps_per_s']) for status in statuses]
            report[f'multi_process_lockstep_{executor}'] = {'steps_per_s': rates, 'median': statistics.median(rates)}
            print(f'  multi-process lockstep, {executor:6} executor: median {statistics.median(rates):7.0f} '
                  f'steps/s (trials {", ".join(f"{r:.0f}" for r in rates)}; target >= 1000)')

    if not args.skip_realtime:
        (run,) = in_process(config, args.realtime_duration, 'events', 1, timing='realtime')
        latency = run['latency_us']
        report['realtime_in_process_events'] = run
        print(f'  real-time 1 kHz in-process (events), {run["ticks"]} cycles: latency p50 {latency["p50"]:.0f} us, '
              f'p99 {latency["p99"]:.0f} us, max {latency["max"]:.0f} us (target p99 < 500 us); missed cycles '
              f'{run["missed_cycles"]} ({100 * run["missed_fraction"]:.3f} %, target < 0.1 %), '
              f'command timeouts {run["command_timeouts"]}')
        if not args.skip_multiprocess:
            status = multi_process(config, args.realtime_duration, 'events', timing='realtime')
            report['realtime_multi_process_events'] = status
            print(f'  real-time 1 kHz multi-process (events), {status.get("state")}: latency p50 '
                  f'{status.get("latency_p50_us")} us, p99 {status.get("latency_p99_us")} us, max '
                  f'{status.get("latency_max_us")} us; missed cycles {status.get("missed_cycles")} of '
                  f'{status.get("ticks")}')
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
