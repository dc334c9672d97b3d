"""SIGINT and SIGTERM end every node executable with exit 0 and a quiet console (no traceback, no ERROR or FATAL),
whatever the moment: during rclpy.init, while the node is built, during discovery, or with the lockstep loop running.

Each round starts the seven node executables together as one graph (the loop closes: the simulator steps, the
controller commands, the recorder writes a bag) and interrupts each at its own random moment, with SIGINT or SIGTERM
(alternating per node and round, so that each node gets both while the loop runs). In the first round the moments
are drawn after each process's ``run_node`` took the signals over (its SIGTERM handler shows in /proc/PID/status):
start-up, construction, discovery. In the others they are drawn after the simulator reported the loop running; in
the last round each signal comes twice, 0-0.3 s apart, as a node under ``ros2 launch`` gets Ctrl-C (from the
terminal's process group, then from launch).
Before ``run_node`` the interpreter is still importing and Python's defaults apply (SIGINT: KeyboardInterrupt), which
no code of the package can change.

The counts are printed (pytest -s); the test waits on conditions with deadlines and depends on no speed.
"""

import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import CONFIG, DEADLINE_S

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
NODES = ('simulator', 'trajectory', 'impedance_controller', 'recorder', 'visualizer', 'description', 'fault_injector')
ROUNDS = 3
#: Longest random wait after a node took over the signals, or after the loop started running (s).
LATEST_SIGNAL_S = 2.0
BAD_OUTPUT = re.compile(r'Traceback|\[ERROR\]|\[FATAL\]|Exception')


def _handles_sigterm(pid: int) -> bool:
    """True once the process catches SIGTERM (run_node installed its handlers), from /proc/PID/status SigCgt."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    caught = int(re.search(r'^SigCgt:\s*([0-9a-f]+)$', status, re.MULTILINE).group(1), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _start(name, tmp_path, round_index):
    log_path = tmp_path / f'{name}.{round_index}.log'
    arguments = [str(BIN / name), '--ros-args', '--params-file', str(CONFIG / 'case1_hogan.yaml')]
    if name == 'recorder':
        arguments += ['-p', f'recorder:output:={tmp_path / f"bag{round_index}"}']
    log = open(log_path, 'w')  # noqa: SIM115 (closed once the process has ended)
    process = subprocess.Popen(arguments, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return process, log, log_path


def _round(tmp_path, round_index, rng):
    """One graph, each node interrupted at its own moment; returns [(name, signal, round, delay, code, bad lines)]."""
    started = {name: _start(name, tmp_path, round_index) for name in NODES}
    signals = {name: signal.SIGINT if (index + round_index) % 2 == 0 else signal.SIGTERM
               for index, name in enumerate(NODES)}
    try:
        deadline = time.monotonic() + DEADLINE_S
        ready = {}
        while len(ready) < len(NODES) and time.monotonic() < deadline:
            for name, (process, _, _) in started.items():
                if name not in ready and (_handles_sigterm(process.pid) or process.poll() is not None):
                    ready[name] = time.monotonic()
            time.sleep(0.01)  # polling /proc, not waiting for the nodes: the deadline above bounds it
        assert len(ready) == len(NODES), f'not started within {DEADLINE_S} s: {set(NODES) - set(ready)}'
        if round_index > 0:  # from the moment the lockstep loop runs
            simulator_log = started['simulator'][2]
            while ': running' not in simulator_log.read_text() and time.monotonic() < deadline:
                time.sleep(0.01)
            assert ': running' in simulator_log.read_text(), simulator_log.read_text()
            ready = dict.fromkeys(NODES, time.monotonic())
        moments = {name: ready[name] + rng.uniform(0.0, LATEST_SIGNAL_S) for name in NODES}
        for name in sorted(NODES, key=moments.get):
            time.sleep(max(0.0, moments[name] - time.monotonic()))
            process = started[name][0]
            assert process.poll() is None, f'{name} ended by itself: {started[name][2].read_text()}'
            process.send_signal(signals[name])
            if round_index == ROUNDS - 1:  # twice, as a node under ros2 launch gets it (the group, then launch)
                time.sleep(rng.uniform(0.0, 0.3))
                if process.poll() is None:
                    process.send_signal(signals[name])
        results = []
        for name, (process, log, log_path) in started.items():
            code = process.wait(timeout=DEADLINE_S)
            log.close()
            bad = [line for line in log_path.read_text().splitlines() if BAD_OUTPUT.search(line)]
            results.append((name, signals[name], round_index, moments[name] - ready[name], code, bad))
        return results
    finally:
        for process, log, _ in started.values():
            if process.poll() is None:
                process.kill()
                process.wait()
            log.close()


def _moment(result) -> str:
    return f"+{result[3]:.2f} s {'running' if result[2] else 'start-up'}"


def test_every_node_exits_0_quietly_on_sigint_and_sigterm_at_random_moments(tmp_path):
    if not all((BIN / name).exists() for name in NODES):
        pytest.skip(f'console scripts missing from {BIN}: run `make venv`')
    rng = random.Random()  # a new draw of moments each run; the failures name the node, signal and moment
    results = [result for index in range(ROUNDS) for result in _round(tmp_path, index, rng)]
    clean = [r for r in results if r[4] == 0 and not r[5]]
    for name in NODES:
        for number in (signal.SIGINT, signal.SIGTERM):
            mine = [r for r in results if r[0] == name and r[1] == number]
            print(f'{name:20s} {number.name:7s} clean {sum(1 for r in mine if r in clean)} of {len(mine)}; '
                  f'at {", ".join(_moment(r) for r in mine)}')
    print(f'all nodes: {len(clean)} of {len(results)} interrupts exited 0 with a quiet console')
    failures = [f'{name} {number.name} in round {index} at +{delay:.2f} s: exit {code}; {bad[:3]}'
                for name, number, index, delay, code, bad in results if code != 0 or bad]
    assert not failures, '\n'.join(failures)
