"""Speed of the ROS graph: closed-loop steps per second of the lockstep graph at 1 kHz, in one process
(per executor) and across three processes, and in real-time mode the state -> command latency and missed cycles,
with the default scheduler and with SCHED_FIFO side by side.

    .venv/bin/python bench/bench_ros.py [--scenario case1_force_cancel] [--duration 10] [--trials 3]
                                        [--skip-multiprocess] [--skip-realtime] [--skip-engines]
                                        [--priority 50] [--cpu -1]
                                        [--json OUT.json]

The in-process lockstep figures are those of ``fc-bringup CONFIG`` and ``fc-bringup CONFIG --record BAG`` as users
run them (the command's own function, series, metrics and summary included); the bare loop (no series) is shown
for reference; the MuJoCo rows are ``fc-bringup CONFIG --engine mujoco`` for the paper's arm and the 7-joint Panda
(target >= 3000 steps/s for the Panda). A benchmark, not a test: numbers depend on the machine and its
load (printed). Targets: fc-bringup >= 4500 steps/s, with --record >= 3500; multi-process >= 1000
steps/s; real-time 1 kHz p99 latency < 500 us and < 0.1 % missed cycles.
DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); a random ROS_DOMAIN_ID is used unless one is set.
"""

import argparse
import functools
import gc
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402

from fc_impedance.core.realtime import current_scheduling, restore_default_scheduling  # noqa: E402
from fc_impedance.nodes import make_executor, spin_while  # noqa: E402
from fc_impedance.nodes.qos import STATUS_QOS  # noqa: E402
from fc_impedance.tools import bringup as bringup_module  # noqa: E402
from fc_impedance.tools.bringup import Graph, bringup, parse_args  # noqa: E402
from fc_impedance.tools.process_trial import stop_processes  # noqa: E402


def as_users_run_it(config, duration, trials, record=False, engine=None, paced=True):
    """steps/s of ``fc-bringup CONFIG --duration D [--record BAG] [--engine E]`` through the command's own
    function; ``paced`` false: the same with a recorder that does not pace the lockstep run (what pacing costs)."""
    rates = []
    for _ in range(trials):
        with tempfile.TemporaryDirectory(prefix='bench_ros_') as tmp:
            argv = [str(config), '--duration', str(duration)] + (['--record', f'{tmp}/bag'] if record else [])
            argv += ['--engine', engine] if engine else []
            factory = bringup_module.recorder_factory
            if not paced:  # fc-bringup has no switch for it: the command's recorder, pacing off
                bringup_module.recorder_factory = functools.partial(factory, pace_lockstep=False)
            try:
                with open(os.devnull, 'w') as sink:
                    code, figures = bringup(parse_args(argv), out=sink)
            finally:
                bringup_module.recorder_factory = factory
            if code != 0:
                raise SystemExit(f'fc-bringup {" ".join(argv)} failed')
            rates.append(figures['steps_per_s'])
    return rates


def realtime_in_process(config, duration, priority=0, cpu=-1):
    """One real-time run in this process; with priority > 0 the loop's thread runs SCHED_FIFO (the nodes'
    realtime.* parameters), and the default scheduler is restored afterwards."""
    cpus = os.sched_getaffinity(0)
    overrides = [('realtime.sched_priority', priority), ('realtime.cpu', cpu)]
    try:
        with Graph(config, duration=duration, timing='realtime', collect=False,
                   simulator_overrides=overrides) as graph:
            granted = current_scheduling()
            gc.freeze()
            graph.run(timeout_sec=duration * 20 + 60)
            gc.unfreeze()
            sim = graph.simulator
            return {'scheduling': graph.simulator.scheduling.describe(), 'granted': granted,
                    'warnings': list(graph.simulator.scheduling.warnings), 'latency_us': sim.latency_stats_us(),
                    'missed_cycles': sim.missed_cycles, 'ticks': sim.ticks,
                    'missed_fraction': sim.missed_cycles / max(sim.ticks, 1), 'command_timeouts': sim.command_timeouts,
                    'latency_faults': graph.controller.core.latency_faults}
    finally:
        restore_default_scheduling(cpus)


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
        stop_processes(processes, timeout_s=10.0)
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
    parser.add_argument('--skip-engines', action='store_true', help='skip the MuJoCo rows')
    parser.add_argument('--priority', type=int, default=50, help='SCHED_FIFO priority of the real-time comparison')
    parser.add_argument('--cpu', type=int, default=-1, help='also pin the SCHED_FIFO run to this CPU (-1: no)')
    parser.add_argument('--json', type=Path, default=None, help='also write the results here')
    args = parser.parse_args(argv)
    config = ROOT / 'config' / f'{args.scenario}.yaml'
    report = {'scenario': args.scenario, 'ros_domain_id': os.environ['ROS_DOMAIN_ID']}
    load = os.getloadavg()
    report['load_average'] = load
    print(f'bench_ros: {args.scenario}, lockstep {args.duration:g} s simulated at 1 kHz, {args.trials} trial(s); '
          f'load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs')

    for record in (False, True):
        rates = as_users_run_it(config, args.duration, args.trials, record)
        key = 'fc_bringup_record' if record else 'fc_bringup'
        report[key] = {'steps_per_s': rates, 'median': statistics.median(rates)}
        print(f'  fc-bringup {"--record " if record else "":9}as users run it: median '
              f'{statistics.median(rates):7.0f} steps/s (trials {", ".join(f"{r:.0f}" for r in rates)}; target >= '
              f'{3500 if record else 4500})')
    paced, unpaced = [], []  # what the recorder's pacing costs: paced and unpaced runs alternate, one trial each
    for _ in range(args.trials):
        paced += as_users_run_it(config, args.duration, 1, record=True)
        unpaced += as_users_run_it(config, args.duration, 1, record=True, paced=False)
    report['fc_bringup_record_pacing'] = {'paced': paced, 'unpaced': unpaced}
    print(f'  fc-bringup --record, the recorder pacing the run / not pacing it, alternating: median '
          f'{statistics.median(paced):.0f} / {statistics.median(unpaced):.0f} steps/s, ratio '
          f'{statistics.median(paced) / statistics.median(unpaced):.3f} (trials {", ".join(f"{r:.0f}" for r in paced)}'
          f' / {", ".join(f"{r:.0f}" for r in unpaced)})')

    if not args.skip_engines:  # the plant on MuJoCo: the paper's arm and the 7-joint Panda
        for scenario in (args.scenario, 'panda_wall_force_cancel'):
            rates = as_users_run_it(ROOT / 'config' / f'{scenario}.yaml', args.duration, args.trials,
                                    engine='mujoco')
            report[f'fc_bringup_mujoco_{scenario}'] = {'steps_per_s': rates, 'median': statistics.median(rates)}
            target = '; target >= 3000' if scenario.startswith('panda') else ''
            print(f'  fc-bringup --engine mujoco, {scenario}: median {statistics.median(rates):7.0f} steps/s '
                  f'(trials {", ".join(f"{r:.0f}" for r in rates)}{target})')

    for executor in ('events', 'single'):
        runs = in_process(config, args.duration, executor, args.trials)
        rates = [run['steps_per_s'] for run in runs]
        report[f'in_process_lockstep_{executor}'] = {'steps_per_s': rates, 'median': statistics.median(rates)}
        print(f'  bare loop (no series) in-process, {executor:6} executor: median {statistics.median(rates):7.0f} '
              f'steps/s (trials {", ".join(f"{r:.0f}" for r in rates)})')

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
        for label, priority, cpu in (('default scheduler', 0, -1), (f'SCHED_FIFO {args.priority}', args.priority,
                                                                    args.cpu)):
            run = realtime_in_process(config, args.realtime_duration, priority, cpu)
            latency = run['latency_us']
            report[f'realtime_in_process_{"fifo" if priority else "default"}'] = run
            for warning in run['warnings']:
                print(f'  warning: {warning}')
            print(f'  real-time 1 kHz in-process, {label:18} ({run["scheduling"]}; thread {run["granted"][0]} '
                  f'{run["granted"][1]}), {run["ticks"]} cycles: latency p50 {latency["p50"]:.0f} us, p99 '
                  f'{latency["p99"]:.0f} us, max {latency["max"]:.0f} us; missed cycles {run["missed_cycles"]} '
                  f'({100 * run["missed_fraction"]:.3f} %), command timeouts {run["command_timeouts"]}, latency '
                  f'faults {run["latency_faults"]}')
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
