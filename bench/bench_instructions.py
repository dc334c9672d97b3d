"""Instructions counted by callgrind, for this checkout and others: a measure that does not move with the machine.

    .venv/bin/python bench/bench_instructions.py [--baseline DIR ...] [--scenario NAME ...] [--whole]

Per control step of the offline loop (``run_scenario`` through the ``ImpedanceController``): the difference between
a 1.05 s and a 0.05 s run of the scenario, divided by the 1 000 steps between them, so start-up and the tables made
after the loop cancel. ``--whole`` also counts the whole ``fc-reproduce`` of the paper's three scenarios
(``--no-figures --jobs 1``: one process; start-up, loading, the runs, the predictions, metrics and writing). Each
count is one run of ``valgrind --tool=callgrind`` (about 50× slower than the command itself); counts repeat to a few
parts in 10 000. Needs valgrind on the PATH.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ('case1_hogan', 'case1_force_cancel', 'case2_adaptive')
RUN = '''
import sys
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario
scenario = load_scenario(f'config/{sys.argv[1]}.yaml')
scenario.simulator['duration_s'] = float(sys.argv[2])
run_scenario(scenario)
'''


def instructions(tree: Path, *arguments) -> int:
    """Instructions of ``python ARGUMENTS`` run in ``tree`` with its code first on the path (children included)."""
    with tempfile.TemporaryDirectory(prefix='bench_instructions_') as folder:
        env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED='0', OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1')
        result = subprocess.run(['valgrind', '--tool=callgrind', '--trace-children=yes',
                                 f'--callgrind-out-file={folder}/callgrind.%p', sys.executable, *arguments],
                                cwd=tree, env=env, capture_output=True, text=True, check=True)
    return sum(int(count.replace(',', '')) for count in re.findall(r'Collected : ([\d,]+)', result.stderr))


def per_step(tree: Path, scenario: str) -> float:
    short, long = (instructions(tree, '-c', RUN, scenario, duration) for duration in ('0.05', '1.05'))
    return (long - short) / 1000.0


def whole_reproduce(tree: Path) -> int:
    with tempfile.TemporaryDirectory(prefix='bench_instructions_') as out:
        arguments = [argument for name in PAPER for argument in ('--scenario', name)]
        return instructions(tree, '-m', 'fc_impedance.tools.reproduce', *arguments, '--no-figures', '--jobs', '1',
                            '--out', out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--baseline', type=Path, action='append', default=[], help='another checkout (repeatable)')
    parser.add_argument('--scenario', action='append', dest='scenarios', help='default: the paper\'s three')
    parser.add_argument('--whole', action='store_true', help='also the whole fc-reproduce of the paper\'s scenarios')
    args = parser.parse_args(argv)
    trees = [ROOT, *(tree.resolve() for tree in args.baseline)]
    for tree in trees:
        for scenario in args.scenarios or PAPER:
            print(f'{tree}: {scenario}: {per_step(tree, scenario) / 1e3:.1f} k instructions per control step',
                  flush=True)
        if args.whole:
            print(f'{tree}: fc-reproduce of the paper\'s three scenarios: {whole_reproduce(tree) / 1e9:.3f} G '
                  'instructions', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
