"""Three processes in real time: simulator, trajectory and impedance_controller as separate console
scripts with timing realtime, 60 s of case1_force_cancel (six laps of the circle, each with its wall contact),
without a delay and with a sustained 2 ms delay injected (fault_injector) from t = 1 s.

    .venv/bin/python bench/bench_realtime_processes.py [--duration 60] [--priority 50] [--skip-delay] [--json OUT]

Prints per run: safe state (latency faults, the first reason), the simulator's state -> command latency and missed
cycles, the peak contact force and the free-space tracking error, and the load average. --priority sets the nodes'
realtime.sched_priority (SCHED_FIFO; 0: the default scheduler). DDS on loopback; a random ROS_DOMAIN_ID unless set.
"""

import argparse
import json
import os
import random
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))

from fc_impedance.tools.process_trial import run_trial  # noqa: E402


def line(label, figures):
    return (f'  {label}: {figures["simulator_state"]} after {figures["duration_s"]:g} s '
            f'({figures["wall_s"]:g} s wall); '
            f'latency faults {figures["latency_faults"]}, safe steps {figures["safe_steps"]} of '
            f'{figures["controller_steps"]}; latency p50 {figures["latency_p50_us"]:.0f} us, p99 '
            f'{figures["latency_p99_us"]:.0f} us, max {figures["latency_max_us"]:.0f} us; missed cycles '
            f'{figures["missed_cycles"]} of {figures["ticks"]}, command timeouts {figures["command_timeouts"]}; max '
            f'state age {figures["max_state_age_ms"]:g} ms; peak contact force '
            f'{figures["peak_contact_force_n"]:.1f} N; '
            f'free-space RMS error {figures["free_space_rms_error_mm"]:.3f} mm; load {figures["load_average"]:.2f}'
            + (f'\n    first fault: {figures["first_fault"]}' if figures['first_fault'] else ''))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='case1_force_cancel')
    parser.add_argument('--duration', type=float, default=60.0)
    parser.add_argument('--priority', type=int, default=50)
    parser.add_argument('--skip-delay', action='store_true')
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args(argv)
    config = ROOT / 'config' / f'{args.scenario}.yaml'
    print(f'bench_realtime_processes: {args.scenario}, {args.duration:g} s, three processes, priority '
          f'{args.priority}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    report = {}
    runs = [('no delay', 0)] + ([] if args.skip_delay else [('2 ms delay from t = 1 s', 2)])
    for label, delay in runs:
        with tempfile.TemporaryDirectory(prefix='bench_rt_') as logs:
            figures = run_trial(config, args.duration, logs, delay_steps=delay, delay_from_s=1.0,
                                priority=args.priority)
        report[label] = figures
        print(line(label, figures), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
