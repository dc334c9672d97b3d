"""How long a Python controller takes to come back in a lockstep run: respawned by ``ros2 launch`` (``respawn:=true``,
launch's default delay: none), or started again by hand; what ``lockstep_timeout_s`` must cover.

    python bench/bench_restart.py [--runs 3] [--busy 0] [--gap 0]

The package is built with colcon into a temporary workspace (as test_ros2_cli does) and ``ros2 launch fc_impedance
fc_impedance.launch.py`` runs case1_force_cancel in lockstep for 30 s (the simulator's lockstep_timeout_s raised to
120 s, so that the measurement is not cut short). Two seconds into the run the controller gets kill -9:

- respawn: launch starts it again; figures from the kill: launch saw the death, the new process started, its first
  log line (the node is built), the simulator's 'step k answered' (the run goes on);
- by hand: the launch runs without respawn; ``--gap`` s after the kill the benchmark starts a new controller (the
  console script of the workspace, its own process group); figures from that start: first log line, step answered.

``--busy N`` starts N busy loops (``python3 -c 'while True: pass'``) for the whole benchmark and ends them. The
figures depend on the machine and its load; they are printed, with the median and maximum over ``--runs``.
"""

import argparse
import os
import random
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
ROS_STAMP = re.compile(r'\[(?:INFO|WARN|ERROR)\] \[(\d+\.\d+)\]')
STARTED = re.compile(r'\[impedance_controller-\d+\]: process started with pid \[(\d+)\]')


def build_workspace(root: Path) -> dict:
    """colcon build of this checkout into ``root``; the environment of its install/setup.bash."""
    shutil.copytree(ROOT, root / 'src' / 'fc_impedance', ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'runs', 'bags', '__pycache__', '*.egg-info', '.pytest_cache',
        '.ruff_cache'))
    environment = dict(os.environ, PATH=f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}",
                       AMENT_PREFIX_PATH=str(VENV_BIN.parent), PYTHONUNBUFFERED='1')
    environment.pop('PYTHONPATH', None)
    subprocess.run([str(VENV_BIN / 'colcon'), 'build', '--packages-select', 'fc_impedance'], cwd=root,
                   env=environment, capture_output=True, check=True, timeout=600)
    sourced = subprocess.run(['bash', '-c', 'source install/setup.bash && env -0'], cwd=root, env=environment,
                             capture_output=True, text=True, check=True, timeout=60)
    return dict(entry.split('=', 1) for entry in sourced.stdout.split('\0') if '=' in entry)


class Lines:
    """The lines of a process's output with their arrival time (wall, time.time()), read by a thread."""

    def __init__(self, stream):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.append((time.time(), line.rstrip('\n')))

    def first(self, pattern, after: float = 0.0, timeout: float = 120.0):
        """(time, line) of the first line matching ``pattern`` that arrived after ``after``; the ROS stamp of a
        node's log line when it has one (the moment the node wrote it)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for arrived, line in list(self.lines):
                if arrived > after and re.search(pattern, line):
                    stamp = ROS_STAMP.search(line)
                    return (float(stamp.group(1)) if stamp else arrived), line
            time.sleep(0.01)
        raise TimeoutError(f'no line matching {pattern!r} within {timeout} s')


def one_run(workspace: Path, environment: dict, config: Path, respawn: bool, gap: float) -> dict:
    launch = subprocess.Popen([str(VENV_BIN / 'ros2'), 'launch', 'fc_impedance', 'fc_impedance.launch.py',
                               f'config:={config}', f"respawn:={'true' if respawn else 'false'}"],
                              cwd=workspace, env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, start_new_session=True)
    output = Lines(launch.stdout)
    hand = None
    try:
        output.first(r'first command after .* running')
        time.sleep(2.0)
        controller_pid = int(STARTED.search(output.first(STARTED.pattern)[1]).group(1))
        killed = time.time()
        os.kill(controller_pid, signal.SIGKILL)
        figures = {}
        if respawn:
            figures['death seen'] = output.first(r'impedance_controller-\d+\]: process has died', killed)[0] - killed
            figures['new process'] = output.first(STARTED.pattern, killed)[0] - killed
            origin = killed
        else:
            time.sleep(gap)
            origin = time.time()
            hand = subprocess.Popen([str(workspace / 'install' / 'fc_impedance' / 'lib' / 'fc_impedance' /
                                         'impedance_controller'), '--ros-args', '--params-file', str(config)],
                                    env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    start_new_session=True)
            hand_output = Lines(hand.stdout)
        first_line = (output.first(r'\[impedance_controller\]: mode ', killed) if respawn
                      else hand_output.first(r'\[impedance_controller\]: mode '))
        figures['first log line'] = first_line[0] - origin
        answered = output.first(r'\[simulator\]: step \d+ answered after', killed)
        figures['step answered'] = answered[0] - origin
        figures['kill to answer'] = answered[0] - killed
        return figures
    finally:
        for process in (hand, launch):
            if process is not None and process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(process.pid, signal.SIGKILL)
                    process.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--busy', type=int, default=0, help='busy loops beside the benchmark')
    parser.add_argument('--gap', type=float, default=0.0, help='by hand: seconds from the kill to the new start')
    options = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
    busy = [subprocess.Popen(['python3', '-c', 'while True: pass']) for _ in range(options.busy)]
    try:
        with tempfile.TemporaryDirectory(prefix='bench_restart_') as directory:
            root = Path(directory)
            environment = build_workspace(root)
            document = yaml.safe_load((ROOT / 'config' / 'case1_force_cancel.yaml').read_text())
            document['simulator']['ros__parameters'].update(duration_s=30.0, lockstep_timeout_s=120.0)
            config = root / 'long.yaml'
            config.write_text(yaml.safe_dump(document))
            print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {options.busy} busy loop(s), '
                  f'load average {os.getloadavg()[0]:.2f}')
            for respawn in (True, False):
                runs = [one_run(root, environment, config, respawn, options.gap) for _ in range(options.runs)]
                label = ('respawn (ros2 launch, respawn:=true)' if respawn
                         else f'by hand ({options.gap:g} s after the kill)')
                origin = 'the kill' if respawn else 'the new start'
                print(f'{label}: seconds from {origin}, median / max over {len(runs)} runs')
                for name in runs[0]:
                    values = [run[name] for run in runs]
                    print(f'  {name:15s} {statistics.median(values):6.2f} / {max(values):6.2f}')
    finally:
        for process in busy:
            process.kill()
            process.wait()


if __name__ == '__main__':
    main()
