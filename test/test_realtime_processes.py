"""Three processes in real time: a sustained 2 ms state delay goes to the safe state, and the arm stays
held (without the latency check the sampled loop diverges under it: test_sampling.py, test_faults).

The delay is injected by the fault_injector between /joint_states and the controller from t = 0.2 s on, after the
simulator's real-time warm-up (its first 0.1 s step on their commands: a delay line there would hold the very
command the step waits for). The 60 s run of the three processes without a
delay (no safe state, contacts tracked) depends on the machine's load: it is a benchmark,
bench/bench_realtime_processes.py, whose figures the README lists.
"""

import json
import shutil
import sys
from pathlib import Path

import pytest
from conftest import CONFIG

from fc_impedance.tools.process_trial import run_trial

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent


@pytest.mark.skipif(not (BIN / 'fault_injector').exists(), reason='console scripts missing: run `make venv`')
# Three processes on the wall clock with the paper's stiff gains: a stall of the shared machine in the first 0.2 s
# (before the injected delay) made the plant diverge in 2 of 6 runs here (t = 0.194 s), which says nothing about
# the verdict under test. A rerun, printed by pytest, not a looser assertion.
@pytest.mark.flaky(reruns=2)
def test_a_sustained_two_millisecond_delay_across_processes_goes_to_the_safe_state(tmp_path):
    priority = 50 if shutil.which('chrt') else 0
    figures = run_trial(CONFIG / 'case1_force_cancel.yaml', 2.0, tmp_path, delay_steps=2, delay_from_s=0.2,
                        priority=priority)
    print('\n[real time] three processes in real time, 2 ms delay from t = 0.2 s: ' + json.dumps(figures))
    assert figures['simulator_exit'] == 0, (tmp_path / 'simulator.log').read_text()
    assert figures['latency_faults'] == 1 and figures['safe_steps'] > 0, figures
    assert 'safe state (hold)' in figures['first_fault'] and 'the gains tolerate 1 period(s)' in figures['first_fault']
    assert figures['peak_contact_force_n'] < 1.0  # held in free space: it never reached the wall
