"""A flood of foreign joint states against the lockstep loop in three processes.

    .venv/bin/python bench/bench_flood.py [--duration 30] [--rate 8000] [--json OUT]

simulator, trajectory and impedance_controller (case1_force_cancel) as console scripts in lockstep, and a fourth
process (fc_impedance.tools.state_flood) publishing --rate JointState messages per second on /joint_states from
about step 200 on: none (the baseline), ``offgrid`` (our joints, near-current stamps off the grid), ``zero`` (our
joints stamped 0), ``foreign`` (a gripper's joints) and ``elsewhere`` (the same flood on a topic the loop does not
read, with a do-nothing subscriber in this process: what the flood costs the two cores apart from the
controller). Prints per run the loop's steps/s over the flood's window
(from the simulator's status, read in this process, which subscribes no 1 kHz stream), its ratio to the baseline's,
what the controller refused and the load average. Target: >= 80 % of the baseline under 8 kHz.
DDS on loopback; a random ROS_DOMAIN_ID unless set.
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

from fc_impedance.tools.process_trial import run_flood_trial  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0, help='sim time of each run (s)')
    parser.add_argument('--rate', type=float, default=8000.0, help='flood messages per second')
    parser.add_argument('--json', type=Path, help='write the figures here')
    args = parser.parse_args(argv)
    config = ROOT / 'config' / 'case1_force_cancel.yaml'
    runs = {}
    print(f'bench_flood: {config.stem}, {args.duration:g} s lockstep, three processes + a {args.rate:g} Hz flood; '
          f'{os.cpu_count()} CPUs', flush=True)
    for name, flood, topic in (('none', None, None), ('offgrid', 'offgrid', None), ('zero', 'zero', None),
                               ('foreign', 'foreign', None), ('elsewhere', 'foreign', '/unrelated_states')):
        with tempfile.TemporaryDirectory() as log_dir:
            figures = run_flood_trial(config, args.duration, log_dir, flood, args.rate, listen_states=False,
                                      flood_topic=topic or '/joint_states')
        runs[name] = figures
        base = runs['none']['steps_per_s_in_window']
        ratio = figures['steps_per_s_in_window'] / base if base else float('nan')
        print(f"  {name:9s}: {figures['simulator_state']}, {figures['steps_per_s_in_window']:.0f} "
              f"steps/s over {figures['window_s']:g} s ({ratio:.0%} of the baseline); flood sent "
              f"{figures['flood_sent']}; controller refused: off-grid {figures['second_source_states']}, stamp back "
              f"{figures['stamp_back']}, other joints {figures['foreign_states']}; load {figures['load_average']:.2f}",
              flush=True)
    if args.json:
        args.json.write_text(json.dumps(runs, indent=2))
    failed = [name for name, figures in runs.items() if figures['simulator_state'] != 'finished']
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
