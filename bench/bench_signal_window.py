"""How long a node executable runs before its own SIGINT/SIGTERM handler exists, and what a signal does before that.

    python bench/bench_signal_window.py [--runs 20] [--executable impedance_controller] [--tries 40]

The executable is started as from a shell (without the bootstrapper's variables, which every process started from
a venv Python inherits: ``--inherit`` keeps them, as under ros2 launch or pytest, where the re-exec does not happen),
from a console script written here as pip writes it for setup.py's entry point, so the
figures are those of the entry path in this checkout, whatever the venv's installed scripts say. The parent polls
/proc/PID (status: SigCgt; environ: the re-exec of ros_wheels_bootstrapper's .pth) and prints, from the start of the
process, the milestones of start-up (median and max over ``--runs``):

- python: the interpreter's own SIGINT handler (KeyboardInterrupt) exists; before it SIGINT and SIGTERM kill (SIG_DFL);
- re-exec: the bootstrapper's .pth re-executed the interpreter (the handlers are gone again, SIG_DFL);
- python again, then ours: SIGTERM is caught (fc_impedance.stop installed its handlers).

Then it sends SIGINT or SIGTERM (alternating) at a random moment within the window and counts what came of it: exit
codes and whether a traceback was printed. The poll's resolution is a fraction of a millisecond on an idle machine.
"""

import argparse
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GUARD = b'_ROS_WHEELS_BOOTSTRAP_COMPLETE='


def console_script(directory: Path, executable: str) -> Path:
    """The script pip writes for ``executable`` from setup.py's console_scripts."""
    target = re.search(rf"'{executable} = ([\w.]+):(\w+)'", (ROOT / 'setup.py').read_text())
    module, function = target.groups()
    path = directory / executable
    path.write_text(f'#!{sys.executable}\nimport sys\nfrom {module} import {function}\n'
                    f"if __name__ == '__main__':\n    sys.exit({function}())\n")
    path.chmod(0o755)
    return path


def _caught(pid: int) -> int:
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return 0
    return int(re.search(r'^SigCgt:\s*([0-9a-f]+)$', status, re.MULTILINE).group(1), 16)


def _reexecuted(pid: int) -> bool:
    try:
        return GUARD in Path(f'/proc/{pid}/environ').read_bytes()
    except OSError:
        return False


def child_environment(inherit: bool) -> dict:
    environment = dict(os.environ)
    if not inherit:
        environment.pop(GUARD.decode().rstrip('='), None)
        environment.pop('LD_LIBRARY_PATH', None)
    return environment


def milestones(script: Path, config: Path, environment: dict, reexec: bool) -> dict:
    """Seconds from the start to each milestone of one start-up (the process is killed afterwards)."""
    sigint, sigterm = 1 << (signal.SIGINT - 1), 1 << (signal.SIGTERM - 1)
    start = time.monotonic()
    process = subprocess.Popen([str(script), '--ros-args', '--params-file', str(config)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True, env=environment)
    seen, reexec_seen = {}, not reexec
    try:
        while 'ours' not in seen and process.poll() is None and time.monotonic() - start < 30.0:
            caught, now = _caught(process.pid), time.monotonic() - start
            if not reexec_seen and _reexecuted(process.pid):
                reexec_seen = True
                seen['re-exec'] = now
            if caught & sigint:
                seen.setdefault('python again' if reexec and reexec_seen else 'python', now)
            if caught & sigterm:
                seen['ours'] = now
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    return seen


def outcome(script: Path, config: Path, environment: dict, delay: float, number: int) -> str:
    process = subprocess.Popen([str(script), '--ros-args', '--params-file', str(config)], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, start_new_session=True, env=environment)
    time.sleep(delay)
    os.killpg(process.pid, number)
    try:
        output, _ = process.communicate(timeout=10.0)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        return 'still running 10 s later'
    traceback = ' with a traceback' if b'Traceback' in output else ''
    return f'exit {process.returncode}{traceback}'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--executable', default='impedance_controller')
    parser.add_argument('--config', default=str(ROOT / 'config' / 'case1_force_cancel.yaml'))
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--tries', type=int, default=40, help='signals at random moments of the window')
    parser.add_argument('--inherit', action='store_true', help="keep the bootstrapper's variables (no re-exec)")
    parser.add_argument('--installed', action='store_true',
                        help="the venv's installed console script instead of setup.py's entry point")
    parser.add_argument('--script', help='this console script (e.g. a colcon install\'s lib/fc_impedance/NAME)')
    options = parser.parse_args()
    environment = child_environment(options.inherit)
    with tempfile.TemporaryDirectory() as directory:
        if options.script:
            script = Path(options.script)
        elif options.installed:
            script = Path(sys.executable).parent / options.executable
        else:
            script = console_script(Path(directory), options.executable)
        runs = [milestones(script, Path(options.config), environment, not options.inherit)
                for _ in range(options.runs)]
        kind = ('inherited' if options.inherit else 'shell') + ' environment, ' + (
            options.script or ('installed script' if options.installed else "setup.py's entry point"))
        print(f'{options.executable} ({kind}): milestones of start-up over {len(runs)} runs '
              '(ms from the start, median / max)')
        for name in ('python', 're-exec', 'python again', 'ours'):
            values = [run[name] * 1e3 for run in runs if name in run]
            if values:
                print(f'  {name:13s} {statistics.median(values):7.1f} / {max(values):7.1f}  ({len(values)} runs)')
        window = statistics.median(run['ours'] for run in runs if 'ours' in run)
        rng = random.Random(1)
        counts = {}
        for index in range(options.tries):
            number = signal.SIGINT if index % 2 == 0 else signal.SIGTERM
            result = outcome(script, Path(options.config), environment, rng.uniform(0.0, window), number)
            key = f'{number.name} {result}'
            counts[key] = counts.get(key, 0) + 1
        print(f'signals at a random moment of the first {window * 1e3:.1f} ms ({options.tries} tries):')
        for key, count in sorted(counts.items()):
            print(f'  {count:3d}  {key}')


if __name__ == '__main__':
    main()
