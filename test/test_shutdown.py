"""SIGINT and SIGTERM end every node executable with exit 0 and a quiet console (no traceback, no ERROR or FATAL),
whatever the moment: during the imports, rclpy.init, while the node is built, during discovery, or with the lockstep
loop running.

Each round starts the seven node executables together as one graph (the loop closes: the simulator steps, the
controller commands, the recorder writes a bag) and interrupts each at its own random moment, with SIGINT or SIGTERM
(alternating per node and round, so that each node gets both). In the first START_ROUNDS rounds the moments are drawn
from the instant each process took the signals over (its SIGTERM handler shows in /proc/PID/status), which the entry
point (fc_impedance.executables) does before the imports: the first second of a node is imports, then rclpy.init,
construction and discovery. In the others they are drawn after the simulator reported the loop running; in the last
round each signal comes twice, 0-0.3 s apart, as a node under ``ros2 launch`` gets Ctrl-C (from the terminal's
process group, then from launch). The moments come from a seeded generator (SEED), so a failure can be replayed.
Before the entry point runs, the interpreter is starting (site, the venv's .pth files, a re-exec by the ROS wheels'
bootstrapper): no code of the package can act there (bench/bench_signal_window.py measures that window).

A second test places the signal inside the imports by their progress rather than by time: with
PYTHONPROFILEIMPORTTIME each finished import is a line on stderr, and the signal goes out at a seeded random one of
the lines its node module's import prints after the entry point's (counted first, each in a process of its own:
310-530 here; a node imports more than that before it runs, so the signal always goes out).

The executables are started from console scripts written here as pip writes them for setup.py's entry points, so the
test checks this checkout's entry path even when the venv was installed from another one.

The requirement is an exit within 2 s of the signal; the test asserts EXIT_BOUND_S, five times that, so that a loaded
machine does not fail it while a signal that is lost (a process still running seconds later) still does; the
measured times are printed (pytest -s), beside the counts. Every wait is on a condition with a deadline.
"""

import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import CONFIG, DEADLINE_S

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
NODES = ('simulator', 'trajectory', 'impedance_controller', 'recorder', 'visualizer', 'description', 'fault_injector')
START_ROUNDS = 2
RUNNING_ROUNDS = 1
SEED = 18
#: Longest random wait after a node took over the signals (s): past the imports, rclpy.init and construction, which
#: take 2-3 s here with seven processes starting at once on two cores.
LATEST_START_SIGNAL_S = 3.5
#: Longest random wait after the loop started running (s).
LATEST_RUNNING_SIGNAL_S = 2.0
#: Required: 2 s from the signal to the exit. Asserted with a margin for a loaded machine (see the module docstring).
EXIT_BOUND_S = 10.0
IMPORT_TRIES = 2
BAD_OUTPUT = re.compile(r'Traceback|\[ERROR\]|\[FATAL\]|Exception')


def _console_scripts(directory: Path) -> dict:
    """name -> the script pip writes for each node's entry point in setup.py."""
    setup = (ROOT / 'setup.py').read_text()
    scripts = {}
    for name in NODES:
        module, function = re.search(rf"'{name} = ([\w.]+):(\w+)'", setup).groups()
        path = directory / name
        path.write_text(f'#!{sys.executable}\nimport sys\nfrom {module} import {function}\n'
                        f"if __name__ == '__main__':\n    sys.exit({function}())\n")
        path.chmod(0o755)
        scripts[name] = path
    return scripts


def _handles_sigterm(pid: int) -> bool:
    """True once the process catches SIGTERM (the entry point installed its handlers), from /proc/PID/status."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    caught = int(re.search(r'^SigCgt:\s*([0-9a-f]+)$', status, re.MULTILINE).group(1), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _start(script, name, tmp_path, round_index):
    log_path = tmp_path / f'{name}.{round_index}.log'
    arguments = [str(script), '--ros-args', '--params-file', str(CONFIG / 'case1_hogan.yaml')]
    if name == 'recorder':
        arguments += ['-p', f'recorder:output:={tmp_path / f"bag{round_index}"}']
    log = open(log_path, 'w')  # noqa: SIM115 (closed once the process has ended)
    process = subprocess.Popen(arguments, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return process, log, log_path


class _ExitTimes:
    """When each process ended (monotonic), from one thread per process blocked in ``wait``: the exit of a node
    signalled early is timed while the others are still waiting for their moment."""

    def __init__(self, processes: dict):
        self.ended = {}
        self._threads = {name: threading.Thread(target=self._watch, args=(name, process), daemon=True)
                         for name, process in processes.items()}
        for thread in self._threads.values():
            thread.start()

    def _watch(self, name, process) -> None:
        process.wait()
        self.ended[name] = time.monotonic()

    def after_signals(self, signalled: dict) -> dict:
        """name -> seconds from its (first) signal to its exit; None if still running EXIT_BOUND_S after it."""
        for name, moment in signalled.items():
            self._threads[name].join(timeout=max(0.0, moment + EXIT_BOUND_S - time.monotonic()))
        return {name: self.ended[name] - signalled[name] if name in self.ended else None for name in signalled}


def _round(scripts, tmp_path, round_index, rng):
    """One graph, each node interrupted at its own moment; returns
    [(name, signal, round, delay, code, seconds to exit or None, bad lines)]."""
    started = {name: _start(scripts[name], name, tmp_path, round_index) for name in NODES}
    exit_times = _ExitTimes({name: process for name, (process, _, _) in started.items()})
    signals = {name: signal.SIGINT if (index + round_index) % 2 == 0 else signal.SIGTERM
               for index, name in enumerate(NODES)}
    try:
        deadline = time.monotonic() + DEADLINE_S
        ready = {}
        while len(ready) < len(NODES) and time.monotonic() < deadline:
            for name, (process, _, _) in started.items():
                if name not in ready and (_handles_sigterm(process.pid) or process.poll() is not None):
                    ready[name] = time.monotonic()
            time.sleep(0.001)  # polling /proc, not waiting for the nodes: the deadline above bounds it
        assert len(ready) == len(NODES), f'not started within {DEADLINE_S} s: {set(NODES) - set(ready)}'
        if round_index >= START_ROUNDS:  # from the moment the lockstep loop runs
            simulator_log = started['simulator'][2]
            while ': running' not in simulator_log.read_text() and time.monotonic() < deadline:
                time.sleep(0.01)
            assert ': running' in simulator_log.read_text(), simulator_log.read_text()
            ready = dict.fromkeys(NODES, time.monotonic())
        latest = LATEST_START_SIGNAL_S if round_index < START_ROUNDS else LATEST_RUNNING_SIGNAL_S
        moments = {name: ready[name] + rng.uniform(0.0, latest) for name in NODES}
        signalled = {}
        twice = round_index == START_ROUNDS + RUNNING_ROUNDS - 1
        for name in sorted(NODES, key=moments.get):
            time.sleep(max(0.0, moments[name] - time.monotonic()))
            process = started[name][0]
            assert process.poll() is None, f'{name} ended by itself: {started[name][2].read_text()}'
            process.send_signal(signals[name])
            signalled[name] = time.monotonic()
            if twice:  # as a node under ros2 launch gets it (the group, then launch)
                time.sleep(rng.uniform(0.0, 0.3))
                if process.poll() is None:
                    process.send_signal(signals[name])
        exits = exit_times.after_signals(signalled)
        results = []
        for name, (process, log, log_path) in started.items():
            code = process.poll()
            log.close()
            bad = [line for line in log_path.read_text().splitlines() if BAD_OUTPUT.search(line)]
            results.append((name, signals[name], round_index, moments[name] - ready[name], code, exits[name], bad))
        return results
    finally:
        for process, log, _ in started.values():
            if process.poll() is None:
                process.kill()
                process.wait()
            log.close()


def _moment(result) -> str:
    exit_text = 'not ended' if result[5] is None else f'exit after {result[5]:.2f} s'
    return f"+{result[3]:.2f} s {'running' if result[2] >= START_ROUNDS else 'start-up'} ({exit_text})"


def test_every_node_exits_0_quietly_on_sigint_and_sigterm_at_random_moments(tmp_path):
    scripts = _console_scripts(tmp_path)
    rng = random.Random(SEED)
    results = [result for index in range(START_ROUNDS + RUNNING_ROUNDS)
               for result in _round(scripts, tmp_path, index, rng)]
    clean = [r for r in results if r[4] == 0 and r[5] is not None and not r[6]]
    for name in NODES:
        for number in (signal.SIGINT, signal.SIGTERM):
            mine = [r for r in results if r[0] == name and r[1] == number]
            print(f'{name:20s} {number.name:7s} clean {sum(1 for r in mine if r in clean)} of {len(mine)}; '
                  f'at {", ".join(_moment(r) for r in mine)}')
    ended = [r[5] for r in results if r[5] is not None]
    print(f'all nodes: {len(clean)} of {len(results)} interrupts exited 0 with a quiet console; slowest exit '
          f'{max(ended):.2f} s after its signal (required: 2 s)')
    failures = [f'{name} {number.name} in round {index} at +{delay:.2f} s: exit {code}, '
                f"{'still running' if seconds is None else f'{seconds:.2f} s'} after the signal; {bad[:3]}"
                for name, number, index, delay, code, seconds, bad in results
                if code != 0 or seconds is None or bad]
    assert not failures, '\n'.join(failures)


#: The entry point's module: its line is the last import before the handlers are installed.
ENTRY_POINT = 'fc_impedance.executables'


def _is_import_line(line: str) -> bool:
    return line.startswith('import time:') and 'imported package' not in line


def _signal_at_import(process, line_number: int, number: int, log, signalled: dict, name: str) -> None:
    """Copy the process's stderr into ``log``; send ``number`` when the ``line_number``-th import after the entry
    point's has finished (before it the interpreter is starting: Python's defaults, no code of the package)."""
    seen, entered = 0, False
    for line in process.stderr:
        if not _is_import_line(line):
            log.write(line)
        elif not entered:
            entered = line.rstrip().endswith(f'| {ENTRY_POINT}')
        else:
            seen += 1
            if seen == line_number:
                process.send_signal(number)
                signalled[name] = time.monotonic()
                log.write(f'-- {number.name} sent after import {seen}: {line.rsplit("|", 1)[-1].strip()}\n')


def _import_lines() -> dict:
    """{node: the import lines its node module's import prints after the entry point's}: what its process prints
    at least, whatever its dependencies' versions import."""
    from fc_impedance.executables import NODE_MODULES
    counting = {name: subprocess.Popen([sys.executable, '-X', 'importtime', '-c',
                                        f'import {ENTRY_POINT}, {NODE_MODULES[name]}'],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT)
                for name in NODES}
    counts = {}
    for name, process in counting.items():
        text = process.communicate(timeout=DEADLINE_S)[1]
        assert process.returncode == 0, text
        lines = [line for line in text.splitlines() if _is_import_line(line)]
        entry = [index for index, line in enumerate(lines) if line.rstrip().endswith(f'| {ENTRY_POINT}')]
        assert len(entry) == 1, lines[:20]
        counts[name] = len(lines) - entry[0] - 1
    return counts


def test_a_signal_in_the_middle_of_the_imports_ends_every_node_with_exit_0(tmp_path):
    scripts = _console_scripts(tmp_path)
    import_lines = _import_lines()
    rng = random.Random(SEED)
    environment = {**os.environ, 'PYTHONPROFILEIMPORTTIME': '1'}
    failures, done = [], []
    for round_index in range(IMPORT_TRIES):
        started, signalled = {}, {}
        for index, name in enumerate(NODES):
            number = signal.SIGINT if (index + round_index) % 2 == 0 else signal.SIGTERM
            arguments = [str(scripts[name]), '--ros-args', '--params-file', str(CONFIG / 'case1_hogan.yaml'),
                         '-p', f'recorder:output:={tmp_path / f"imports{round_index}"}']
            process = subprocess.Popen(arguments, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                       stdin=subprocess.DEVNULL, text=True, env=environment)
            log_path = tmp_path / f'{name}.imports{round_index}.log'
            log = open(log_path, 'w')  # noqa: SIM115 (closed once the process has ended)
            line_number = rng.randint(1, import_lines[name])
            reader = threading.Thread(target=_signal_at_import, daemon=True,
                                      args=(process, line_number, number, log, signalled, name))
            reader.start()
            started[name] = (process, number, line_number, log, log_path, reader)
        exit_times = _ExitTimes({name: entry[0] for name, entry in started.items()})
        try:
            for *_, reader in started.values():
                reader.join(timeout=DEADLINE_S)  # ends with the process's stderr
            exits = exit_times.after_signals(signalled)
        finally:
            for process, *_ in started.values():
                if process.poll() is None:
                    process.kill()
                    process.wait()
        for name, (process, number, line_number, log, log_path, _) in started.items():
            log.close()
            bad = [line for line in log_path.read_text().splitlines() if BAD_OUTPUT.search(line)]
            seconds = exits.get(name)
            outcome = (f'{name} {number.name} at import {line_number}: exit {process.returncode}, '
                       + ('the signal never went out' if name not in signalled
                          else 'still running' if seconds is None else f'{seconds:.2f} s after the signal'))
            done.append(outcome)
            if process.returncode != 0 or seconds is None or bad:
                failures.append(f'{outcome}; {bad[:3]}')
    print('\n'.join(done))
    assert not failures, '\n'.join(failures)


class _StandInPublisher:
    """``wait_for_all_acked`` of a publisher whose samples are acknowledged after ``acked_after`` calls (None:
    never)."""

    def __init__(self, acked_after):
        self.acked_after, self.calls = acked_after, 0

    def wait_for_all_acked(self, timeout):
        self.calls += 1
        return self.acked_after is not None and self.calls > self.acked_after


def test_wait_for_acks_waits_for_each_publisher_and_ends_on_a_stop_request():
    from fc_impedance.nodes import wait_for_acks
    from fc_impedance.stop import StopRequest

    stop = StopRequest()
    slow, quick = _StandInPublisher(3), _StandInPublisher(0)
    assert wait_for_acks([slow, quick], 60.0, stop) and (slow.calls, quick.calls) == (4, 1)
    never, after = _StandInPublisher(None), _StandInPublisher(0)
    assert not wait_for_acks([never, after], 0.0, stop) and after.calls == 1  # the next one still gets its wait
    stop.signal_number = signal.SIGINT
    never = _StandInPublisher(None)
    assert not wait_for_acks([never, _StandInPublisher(0)], 60.0, stop) and never.calls == 1


@pytest.mark.parametrize('number', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_before_ros_is_up_exits_0_at_once_and_after_defer_is_only_noted(number):
    code = f"""
import os, sys
from fc_impedance.stop import STOP, Stopped, StopRequest
STOP.install().defer()
os.kill(os.getpid(), {int(number)})
print('noted', STOP.signal_number)
try:
    STOP.check()
except Stopped:
    print('stopped')
StopRequest().install()  # one that run_node has not deferred: before rclpy.init
print('before', flush=True)
os.kill(os.getpid(), {int(number)})
print('never printed')
"""
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=DEADLINE_S,
                            cwd=ROOT)
    assert result.returncode == 0, result
    assert result.stdout.split() == ['noted', str(int(number)), 'stopped', 'before'] and result.stderr == ''


def test_every_node_executable_takes_the_signals_over_before_it_imports_rclpy_or_numpy():
    from fc_impedance.executables import NODE_MODULES

    setup = (ROOT / 'setup.py').read_text()
    assert set(NODE_MODULES) == set(NODES)
    for name in NODES:
        assert f"'{name} = fc_impedance.executables:{name}'" in setup, name
    code = (
        'import signal, sys\n'
        'import fc_impedance.executables as executables\n'
        'from fc_impedance.stop import STOP\n'
        'STOP.install()\n'
        "heavy = sorted(name for name in ('rclpy', 'numpy', 'scipy', 'yaml') if name in sys.modules)\n"
        'ours = all(getattr(signal.getsignal(n), "__self__", None) is STOP for n in (signal.SIGINT, signal.SIGTERM))\n'
        'print(heavy, ours, all(callable(getattr(executables, name)) for name in sys.argv[1:]))\n')
    result = subprocess.run([sys.executable, '-c', code, *NODES], capture_output=True, text=True, timeout=DEADLINE_S,
                            cwd=ROOT)
    assert result.returncode == 0 and result.stdout.split() == ['[]', 'True', 'True'], result


def test_a_signal_inside_an_interruptible_block_ends_it_with_stopped_and_leaves_no_profile_hook():
    code = (
        'import os, signal, sys\n'
        'from fc_impedance.stop import StopRequest, Stopped\n'
        'stop = StopRequest().install().defer()\n'
        'reached = 0\n'
        'try:\n'
        '    with stop.interruptible():\n'
        '        os.kill(os.getpid(), signal.SIGTERM)\n'
        '        for reached in range(10**9):\n'
        '            pass\n'
        'except Stopped:\n'
        "    print('stopped', reached < 10**9 - 1, sys.getprofile() is None)\n"
        'try:\n'
        '    with stop.interruptible():\n'
        "        print('not entered')\n"
        'except Stopped:\n'
        "    print('pending')\n")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=DEADLINE_S,
                            cwd=ROOT)
    assert result.returncode == 0 and result.stdout.split() == ['stopped', 'True', 'True', 'pending'], result


def test_a_teardown_that_hangs_is_ended_with_the_stacks_after_what_the_node_had_to_finish():
    """A middleware teardown blocked past TEARDOWN_LIMIT_S (a DDS deadlock in destroy_node) ends the process with
    its exit code, the stacks and one line on stderr; what the node finishes before (a recorder's bag: longer than
    the limit here) is not cut short."""
    code = """
import os, signal, sys, time
import fc_impedance.nodes as nodes
from rclpy.node import Node
nodes.TEARDOWN_LIMIT_S = 0.3
class HangingTeardown(Node):
    def __init__(self):
        super().__init__('hanging_teardown')
        self.create_timer(0.05, lambda: os.kill(os.getpid(), signal.SIGINT))
    def close(self):
        time.sleep(2.0)  # > the limit and its grace: a watchdog running now would end the process first
        print('closed', flush=True)
    def destroy_node(self):
        while True:  # blocked for ever, as in a deadlock
            time.sleep(0.05)
sys.exit(nodes.run_node(HangingTeardown, 'hanging_teardown', 'test', ['hanging_teardown'],
                        before_teardown=HangingTeardown.close, exit_code=lambda node: 3))
"""
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=2 * DEADLINE_S,
                            cwd=ROOT)
    assert result.returncode == 3 and result.stdout.split() == ['closed'], result
    assert 'in destroy_node' in result.stderr and result.stderr.count('Current thread') == 1, result.stderr
    assert '[hanging_teardown] the middleware teardown did not end within 0.3 s' in result.stderr, result.stderr
