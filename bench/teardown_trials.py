"""How often a node process dies at exit under a state flood: the flood trial of test_ros_processes, looped.

    nice -n 19 .venv/bin/python bench/teardown_trials.py [--trials 20] [--busy 2] [--parallel 1] [--domains 61,62]

Each trial is ``run_flood_trial(case1_force_cancel, 2 s, offgrid)`` in a child process of its own (its own
ROS_DOMAIN_ID, from ``--domains``, at most ``--parallel`` at once), beside ``--busy`` busy loops (nice 19) that
this script starts and ends by PID. Per trial it prints the exit codes of the simulator, controller, trajectory and
flood processes and every log line that looks native (glibc, a signal, faulthandler, a C++ terminate); at the end,
k of N trials in which any node process exited non-zero, and how many trials hung (ran past ``--hang-s``: their
threads' stacks are dumped with gdb, if there is one, beside the kept logs, and the trial is killed). A rare native
crash or deadlock at teardown is what this measures: one trial says nothing, the rate over many does.
"""

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NATIVE_SIGNS = ('malloc', 'free(): ', 'corrupted', 'double free', 'Fatal Python error', 'Segmentation fault',
                'Aborted', 'terminate called', 'core dumped', 'munmap_chunk', 'SIGSEGV', 'SIGABRT')
LOGS = ('simulator', 'impedance_controller', 'trajectory', 'state_flood')

#: Run in the child: the trial, with every process's exit code recorded as stop_processes reaps it.
CHILD = r'''
import json, sys
from pathlib import Path
import fc_impedance.tools.process_trial as trial
exits = {}
original = trial.stop_processes
def recording(processes, *args, **kwargs):
    original(processes, *args, **kwargs)
    for process in processes:
        exits[Path(process.log_path).stem] = process.returncode
trial.stop_processes = recording
figures = trial.run_flood_trial(Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4])
print('TRIAL ' + json.dumps({'exits': exits, 'simulator_exit': figures['simulator_exit'],
                             'steps': figures['steps'], 'load': figures['load_average']}), flush=True)
'''


def start_busy_loops(count: int) -> list:
    return [subprocess.Popen(['nice', '-n', '19', 'python3', '-c', 'while True: pass']) for _ in range(count)]


def allow_core_files():
    resource.setrlimit(resource.RLIMIT_CORE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))


def start_trial(domain: int, log_dir: str, duration: float, flood: str, malloc_check: bool,
                cores: bool) -> subprocess.Popen:
    """The trial in a child process; its node processes inherit its environment and working directory (the log
    directory: a core file of a crash lands beside the logs)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(ROOT))
    if malloc_check:  # glibc checks every free: a corruption aborts where it happens, not at a later consolidation
        env.update(LD_PRELOAD='libc_malloc_debug.so.0', MALLOC_CHECK_='3')
    config = ROOT / 'config' / 'case1_force_cancel.yaml'
    return subprocess.Popen(['nice', '-n', '19', sys.executable, '-c', CHILD, str(config), str(duration), log_dir,
                             flood], cwd=log_dir, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, preexec_fn=allow_core_files if cores else None)


def native_lines(log_dir: Path) -> list:
    lines = []
    for name in LOGS:
        path = log_dir / f'{name}.log'
        if path.exists():
            lines += [f'{name}: {line}' for line in path.read_text(errors='replace').splitlines()
                      if any(sign in line for sign in NATIVE_SIGNS)]
    return lines


def dump_stacks(pid: int, path: Path) -> None:
    """Every thread's native stack of a hung process, for the report (gdb attaches to our own child)."""
    if shutil.which('gdb'):
        with open(path, 'w') as out:
            subprocess.run(['gdb', '-p', str(pid), '-batch', '-ex', 'thread apply all bt 30'], stdout=out,
                           stderr=subprocess.STDOUT, timeout=180, check=False)


def children(pid: int) -> list:
    found = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def kill_hung_trial(index: int, process: subprocess.Popen, log_dir: Path) -> None:
    """A trial past its time: its stacks into its log directory, then the kill, of it and of the node processes it
    started (each in a session of its own, which the trial's death would orphan)."""
    nodes = children(process.pid)
    dump_stacks(process.pid, log_dir / 'trial_process_stacks.txt')
    for pid in nodes:
        dump_stacks(pid, log_dir / f'node_{pid}_stacks.txt')
    process.kill()
    process.wait()
    for pid in nodes:
        try:
            os.killpg(pid, 9)
        except ProcessLookupError:
            pass
    print(f'trial {index}: HUNG, killed with {len(nodes)} node process(es); stacks in its log directory')


def finish_trial(index: int, process: subprocess.Popen, log_dir: Path, keep: Path | None) -> str:
    """Prints the trial's figures; 'node' if a node process exited non-zero, 'trial' if the trial itself failed or
    hung, '' if all went well."""
    output, _ = process.communicate()
    result = next((json.loads(line[6:]) for line in output.splitlines() if line.startswith('TRIAL ')), None)
    lines = native_lines(log_dir)
    if result is None:
        print(f'trial {index}: the trial itself failed (exit {process.returncode}): {output.strip()[-600:]}')
        bad = 'trial'
    else:
        exits = {name: result['exits'].get(name) for name in LOGS}
        bad = 'node' if any(code not in (0, None) for code in exits.values()) else ''
        print(f"trial {index}: exits {exits}, steps {result['steps']}, load {result['load']:.1f}"
              + (' FAILED' if bad else ''))
    for line in lines:
        print(f'    {line}')
    if (bad or lines) and keep is not None:
        target = keep / f'trial_{index}'
        target.mkdir(parents=True, exist_ok=True)
        for path in log_dir.iterdir():
            (target / path.name).write_bytes(path.read_bytes())
        print(f'    logs kept in {target}')
    sys.stdout.flush()
    return bad


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--trials', type=int, default=20)
    parser.add_argument('--busy', type=int, default=2, help='busy loops beside the trials')
    parser.add_argument('--parallel', type=int, default=1, choices=(1, 2))
    parser.add_argument('--domains', default='61,62', help='ROS_DOMAIN_IDs, one per parallel trial')
    parser.add_argument('--duration', type=float, default=2.0)
    parser.add_argument('--flood', default='offgrid')
    parser.add_argument('--keep', type=Path, help='copy the logs (and any core file) of a failed trial here')
    parser.add_argument('--malloc-check', action='store_true', help="glibc's checking malloc in every process")
    parser.add_argument('--cores', action='store_true', help='let a crashing process leave a core file')
    parser.add_argument('--hang-s', type=float, default=600.0, help='a trial running longer has hung (wall s)')
    args = parser.parse_args(argv)
    domains = [int(text) for text in args.domains.split(',')][:args.parallel]
    busy = start_busy_loops(args.busy)
    failures, started = {'node': 0, 'trial': 0}, time.monotonic()
    try:
        index, running = 0, {}  # domain -> (index, process, TemporaryDirectory, started)
        while index < args.trials or running:
            for domain in domains:
                if domain not in running and index < args.trials:
                    log_dir = tempfile.TemporaryDirectory()
                    running[domain] = (index, start_trial(domain, log_dir.name, args.duration, args.flood,
                                                          args.malloc_check, args.cores), log_dir, time.monotonic())
                    index += 1
            for domain, (number, process, log_dir, since) in list(running.items()):
                if process.poll() is None and time.monotonic() - since > args.hang_s:
                    kill_hung_trial(number, process, Path(log_dir.name))
                if process.poll() is not None:
                    kind = finish_trial(number, process, Path(log_dir.name), args.keep)
                    if kind:
                        failures[kind] += 1
                    log_dir.cleanup()
                    del running[domain]
            time.sleep(0.2)
    finally:
        for process in busy:
            process.kill()
            process.wait()
    checks = ', malloc check' if args.malloc_check else ''
    print(f"teardown_trials: {failures['node']} of {args.trials} trials with a node process exiting non-zero, "
          f"{failures['trial']} in which the trial process itself failed or hung ({args.busy} busy loops, "
          f'{args.parallel} at once{checks}, {time.monotonic() - started:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
