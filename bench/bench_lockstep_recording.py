"""Does a recorder in its own process keep every message of a lockstep run, and what does that cost?

    python bench/bench_lockstep_recording.py [--runs 3] [--duration 6] [--busy 2] [--config FILE]

Four processes, as in test_recorder_faults: recorder, impedance_controller, trajectory and simulator (lockstep, the
simulator waiting for two /joint_states subscribers), started from the venv's console scripts with this checkout on
PYTHONPATH. ``--busy N`` runs N busy loops (``python3 -c 'while True: pass'``) beside them, started and ended here.
Per run it prints the simulator's steps/s (its status), what the recorder reported lost (its closing line), and per
topic the steps the bag holds against the steps published (0..N for the simulator's streams and /reference, one
command per step). Figures depend on the machine and its load.
"""

import argparse
import os
import random
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fc_impedance.tools.process_trial import stop_processes

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MS = 1_000_000
STEP_TOPICS = ('/joint_states', '/wall/wrench', '/clock', '/reference')
CLOSED = re.compile(r'closed bag .*?: (\d+) messages: (.*?); (LOST (\{.*\})|no loss reported)')


def _start(name, args, directory, environment):
    log = open(directory / f'{name}.log', 'w')  # noqa: SIM115 (closed in _run)
    process = subprocess.Popen([str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True, env=environment)
    process.log = log
    return process


def _steps(data, topic):
    series = data[topic]
    if topic == '/clock':
        return series.field(lambda m: (m.clock.sec * 1_000_000_000 + m.clock.nanosec) // MS, dtype=np.int64)
    return series.header_stamps_ns() // MS


def run_once(config: Path, duration: float, directory: Path) -> dict:
    from fc_impedance.bags.reader import read_bag

    environment = dict(os.environ, PYTHONUNBUFFERED='1')
    ros_args = ['--ros-args', '--params-file', str(config)]
    bag = directory / 'bag'
    processes = [_start('recorder', [*ros_args, '-p', f'output:={bag}'], directory, environment),
                 _start('impedance_controller', ros_args, directory, environment),
                 _start('trajectory', ros_args, directory, environment)]
    simulator = _start('simulator', [*ros_args, '-p', f'simulator:duration_s:={duration}',
                                     '-p', 'simulator:wait_for_subscribers:=2'], directory, environment)
    processes.append(simulator)
    try:
        simulator.wait(timeout=600)
    finally:
        stop_processes(processes, timeout_s=60.0, group=True)
    simulator_log = (directory / 'simulator.log').read_text()
    recorder_log = (directory / 'recorder.log').read_text()
    rate = re.findall(r'finished at t = \S+ s after (\d+) steps', simulator_log)
    closed = CLOSED.search(recorder_log)
    steps = int(duration * 1000)
    if not (bag / 'metadata.yaml').exists():
        raise SystemExit('no bag was written; the logs:\n' + '\n'.join(
            f'== {path.name}\n{path.read_text()[-1500:]}' for path in sorted(directory.glob('*.log'))))
    data = read_bag(bag)
    recorded = {topic: len(np.unique(_steps(data, topic))) for topic in STEP_TOPICS if topic in data}
    recorded['/effort_controller/commands'] = len(data['/effort_controller/commands'])
    return {'simulator_exit': simulator.returncode, 'finished_steps': int(rate[0]) if rate else None,
            'steps_published': steps, 'recorded_steps': recorded,
            'lost': closed.group(4) if closed and closed.group(4) else ('none' if closed else 'no closing line'),
            'loss_lines': recorder_log.count('the middleware lost'),
            'pacing_lines': [line.split(']: ', 1)[-1] for line in simulator_log.splitlines() if 'pacer' in line][:3]}


def _steps_per_s(directory: Path):
    """The simulator's steps/s: steps over the wall time between its 'running' and 'finished' log lines."""
    stamps = {}
    for line in (directory / 'simulator.log').read_text().splitlines():
        match = re.search(r'\[(\d+\.\d+)\] \[simulator\]: (first command after|finished at t = \S+ s after (\d+))',
                          line)
        if match:
            stamps['start' if match.group(2).startswith('first') else 'end'] = (float(match.group(1)),
                                                                                 match.group(3))
    if 'start' in stamps and 'end' in stamps:
        return int(stamps['end'][1]) / (stamps['end'][0] - stamps['start'][0])
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--duration', type=float, default=6.0)
    parser.add_argument('--busy', type=int, default=2)
    parser.add_argument('--config', type=Path, default=ROOT / 'config' / 'case1_force_cancel.yaml')
    options = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
    busy = [subprocess.Popen(['python3', '-c', 'while True: pass']) for _ in range(options.busy)]
    try:
        time.sleep(0.5 if busy else 0.0)
        print(f'checkout {os.environ.get("PYTHONPATH", ROOT)}: {options.busy} busy loop(s), '
              f'load average {os.getloadavg()[0]:.2f}, {options.duration:g} s of lockstep')
        for index in range(options.runs):
            with tempfile.TemporaryDirectory(prefix='bench_lockstep_recording_') as directory:
                figures = run_once(options.config, options.duration, Path(directory))
                figures['steps_per_s'] = _steps_per_s(Path(directory))
            rate = figures['steps_per_s']
            print(f"run {index + 1}: exit {figures['simulator_exit']}, "
                  f"{'?' if rate is None else f'{rate:.0f}'} steps/s; lost {figures['lost']} "
                  f"({figures['loss_lines']} loss lines); recorded steps {figures['recorded_steps']} of "
                  f"{figures['steps_published'] + 1}; {figures['pacing_lines']}")
    finally:
        for process in busy:
            process.kill()
            process.wait()


if __name__ == '__main__':
    main()
