"""fc-sweep: SPEC expansion and its refusals, one case to one row, and the sweep on a local Ray (loopback only):
equal to the serial loop value for value, a killed worker retried, an interrupted sweep resumed.

One Ray instance serves the module (``ray_session``): it takes seconds to start. Its temp folder is the session's
own and is removed afterwards.
"""

import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from fc_impedance.analysis.metrics import compute_metrics, period_metrics
from fc_impedance.core.timeseries import TimeSeries
from fc_impedance.tools import sweep, sweep_table
from fc_impedance.tools.sweep_case import RUN_COLUMNS, load_case, row_columns, run_case, torque_roughness
from fc_impedance.tools.sweep_spec import SweepSpecError, load_sweep_spec
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
FOUR_CASES = {
    'scenarios': ['case1_force_cancel'],
    'set': {'simulator.duration_s': 0.3},
    'vary': {'impedance_controller.impedance.inertia': {'values': [0.1, 0.2]},
             'simulator.wall.stiffness': {'values': [2.0e4, 5.0e4],
                                          'also': ['impedance_controller.stability.contact_stiffness']}},
}


def write_spec(folder: Path, document, name='spec.yaml') -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def same_rows(first, second):
    """Rows equal value for value, apart from the columns that describe the run (time taken, worker)."""
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        for name in a:
            if name in RUN_COLUMNS:
                continue
            x, y = a[name], b[name]
            both_nan = isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)
            assert x == y or both_nan, f'case {a["case_index"]} column {name}: {x!r} != {y!r}'


# ---- SPEC expansion ---------------------------------------------------------------------------------------------
def test_grid_values_products_followers_and_entries(tmp_path):
    spec = load_sweep_spec(write_spec(tmp_path, {
        'scenarios': ['case1_force_cancel'],
        'vary': {'impedance_controller.impedance.inertia': {'grid': {'start': 0.1, 'stop': 0.4, 'num': 3,
                                                                     'scale': 'log'}, 'entries': [0]},
                 'simulator.wall.stiffness': {'grid': {'start': 1.0e4, 'stop': 3.0e4, 'num': 3},
                                              'also': ['impedance_controller.stability.contact_stiffness']}}}))
    assert len(spec.cases) == 9
    inertias = sorted({case.values['impedance_controller.impedance.inertia'] for case in spec.cases})
    np.testing.assert_allclose(inertias, [0.1, 0.2, 0.4], rtol=1e-12)  # geometric: ratio 2
    stiffness = sorted({case.values['simulator.wall.stiffness'] for case in spec.cases})
    assert stiffness == [1.0e4, 2.0e4, 3.0e4]
    for case in spec.cases:
        scenario = load_case(case.payload(spec))
        m = case.values['impedance_controller.impedance.inertia']
        assert scenario.controller['impedance.inertia'] == [m, 0.15]  # entry 0 only; entry 1 from the base file
        k = case.values['simulator.wall.stiffness']
        assert scenario.simulator['wall.stiffness'] == k == scenario.controller['stability.contact_stiffness']
    assert len({case.case_hash for case in spec.cases}) == 9


def test_a_case_equals_its_base_scenario_but_for_the_values_set(tmp_path):
    spec = load_sweep_spec(write_spec(tmp_path, {
        'scenarios': ['case1_hogan'], 'set': {'impedance_controller.impedance.damping': 120.0},
        'vary': {'/**.control_rate_hz': {'values': [500.0]}}}))
    case = load_case(spec.cases[0].payload(spec))
    base = load_scenario(CONFIG / 'case1_hogan.yaml', check_stability=False)
    changed = {('controller', 'impedance.damping'): [120.0, 120.0], ('controller', 'control_rate_hz'): 500.0,
               ('simulator', 'control_rate_hz'): 500.0, ('trajectory', 'control_rate_hz'): 500.0}
    for node in ('simulator', 'controller', 'trajectory'):
        for name, value in getattr(base, node).items():
            assert getattr(case, node)[name] == changed.get((node, name), value), (node, name)
    assert case.name == 'case1_hogan'


def test_all_nodes_value_beats_a_node_section_of_the_base(tmp_path):
    document = yaml.safe_load((CONFIG / 'case1_hogan.yaml').read_text())
    for node in ('simulator', 'impedance_controller'):
        document[node]['ros__parameters']['control_rate_hz'] = 2000.0  # a node's own section wins over /** ...
    write_spec(tmp_path, document, 'base.yaml')
    spec = load_sweep_spec(write_spec(tmp_path, {'scenarios': ['base.yaml'],
                                                 'vary': {'/**.control_rate_hz': {'values': [800.0]}}}))
    scenario = load_case(spec.cases[0].payload(spec))  # ... so the sweep's /** value must replace it there
    assert scenario.simulator['control_rate_hz'] == scenario.controller['control_rate_hz'] == 800.0


def test_random_draws_are_reproducible_in_range_and_shared_by_grid_points(tmp_path):
    def draws(seed):
        spec = load_sweep_spec(write_spec(tmp_path, {
            'scenarios': ['case1_force_cancel'], 'vary': {'simulator.wall.damping': {'values': [0.0, 10.0]}},
            'random': {'samples': 50, 'seed': seed, 'parameters': {
                'simulator.wall.stiffness': {'loguniform': [1.0e3, 1.0e5]},
                'impedance_controller.mode': {'choice': ['hogan', 'force_cancel']}}}}, f'r{seed}.yaml'))
        return spec, [(c.values['simulator.wall.damping'], c.draw, c.values['simulator.wall.stiffness'],
                       c.values['impedance_controller.mode']) for c in spec.cases]
    spec, first = draws(3)
    assert len(spec.cases) == 100 and first == draws(3)[1] and first != draws(4)[1]
    stiffness = np.array([entry[2] for entry in first])
    assert stiffness.min() >= 1.0e3 and stiffness.max() <= 1.0e5
    logs = np.log10(stiffness)  # log-uniform: both decades drawn
    assert (logs < 4).any() and (logs > 4).any()
    by_draw = {}
    for _damping, draw, k, mode in first:
        by_draw.setdefault(draw, set()).add((k, mode))
    assert all(len(values) == 1 for values in by_draw.values())  # draw d is the same at every grid point
    assert {mode for *_, mode in first} == {'hogan', 'force_cancel'}
    assert all(case.seed == 3 for case in spec.cases)


def test_periods_set_the_duration_from_the_reference(tmp_path):
    spec = load_sweep_spec(write_spec(tmp_path, {
        'scenarios': ['case2_adaptive'], 'periods': 3,
        'vary': {'trajectory.period_s': {'values': [2.0, 4.0],
                                         'also': ['impedance_controller.adaptive.basis_period_s']}}}))
    for case in spec.cases:
        scenario = load_case(case.payload(spec))
        assert scenario.simulator['duration_s'] == 3 * scenario.trajectory['period_s']
    columns = [name for name, _ in row_columns(spec)]
    assert 'period_3.peak_contact_force_n' in columns and 'period_4.peak_contact_force_n' not in columns


def test_case_hash_follows_the_parameters_and_the_code(tmp_path, monkeypatch):
    path = write_spec(tmp_path, FOUR_CASES)
    first = [case.case_hash for case in load_sweep_spec(path).cases]
    assert first == [case.case_hash for case in load_sweep_spec(path).cases]
    changed = dict(FOUR_CASES, set={'simulator.duration_s': 0.4})
    assert not set(first) & {case.case_hash for case in load_sweep_spec(write_spec(tmp_path, changed, 'b.yaml')).cases}
    import fc_impedance.tools.sweep_spec as sweep_spec
    monkeypatch.setattr(sweep_spec, '_CODE_VERSION', 'fc_impedance+another')
    assert not set(first) & {case.case_hash for case in load_sweep_spec(path).cases}


def test_code_version_follows_the_numbers_sources_not_the_figures(tmp_path, monkeypatch):
    import fc_impedance.tools.sweep_spec as sweep_spec
    for folder in ('fc_impedance', 'fc_sim'):
        shutil.copytree(ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns('__pycache__'))
    monkeypatch.setattr(sweep_spec, 'SOURCE_ROOT', tmp_path)

    def version():
        monkeypatch.setattr(sweep_spec, '_CODE_VERSION', None)
        return sweep_spec.code_version()
    first = version()
    with (tmp_path / 'fc_impedance' / 'analysis' / 'sweep_report.py').open('a') as stream:
        stream.write('# a figure changed\n')
    assert version() == first
    with (tmp_path / 'fc_sim' / 'core' / 'plant.py').open('a') as stream:
        stream.write('# the plant changed\n')
    assert version() != first


@pytest.mark.parametrize('change, message', [
    ({'vary': {'simulator.wall.stifness': {'values': [1.0]}}}, "unknown parameter 'wall.stifness' for node "
                                                               'simulator (did you mean wall.stiffness'),
    ({'vary': {'simulator.wall.stiffness': {'values': [-5.0]}}}, 'must be >= 0'),
    ({'vary': {'simulator.wall.stiffness': {'grid': {'start': 1.0, 'stop': 2.0, 'num': 0}}}}, 'a grid of zero cases'),
    ({'vary': {'simulator.wall.stiffness': {'values': []}}}, 'a grid of zero cases'),
    ({'random': {'samples': 0, 'parameters': {'simulator.wall.damping': {'uniform': [0.0, 1.0]}}}},
     'a grid of zero cases'),
    ({'vary': {'simulator.engine': {'values': ['builtin', 'bullet']}}}, 'must be one of builtin, mujoco'),
    ({'vary': {'controller.mode': {'values': ['hogan']}}}, "unknown node 'controller'"),
    ({'vary': {'/**.no_such_thing': {'values': [1.0]}}}, "no node declares parameter 'no_such_thing'"),
    ({'vary': {'simulator.wall.stiffness': {'grid': {'start': -1.0, 'stop': 2.0, 'num': 3, 'scale': 'log'}}}},
     'a log grid needs start and stop > 0'),
    ({'vary': {'simulator.wall.stiffness': {'values': [1.0], 'grid': {'start': 1.0, 'stop': 2.0, 'num': 2}}}},
     'exactly one of values or grid'),
    ({'vary': {'simulator.control_rate_hz': {'values': [500.0]}}}, 'control_rate_hz differs'),
    ({'periods': 2}, 'periods sets simulator.duration_s'),
    ({'vary': {'impedance_controller.impedance.inertia': {'values': [0.1], 'entries': [5]}}}, 'has 2 entries'),
    ({'sweep': 1}, 'unknown key(s) sweep'),
    ({'scenarios': ['no_such_scenario']}, "scenario 'no_such_scenario' not found"),
])
def test_a_bad_spec_is_one_line_before_any_case_runs(tmp_path, capsys, monkeypatch, change, message):
    started = []
    monkeypatch.setattr(sweep, 'execute', lambda *args, **kwargs: started.append(args))
    path = write_spec(tmp_path, {**FOUR_CASES, **change})
    assert sweep.main([str(path), '--out', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and ': error: ' in err
    assert not started and not (tmp_path / 'out').exists()


def test_an_unreadable_spec_is_one_line(tmp_path, capsys):
    path = tmp_path / 'broken.yaml'
    path.write_text('scenarios: [case1_hogan\n')
    assert sweep.main([str(path), '--out', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert 'not valid YAML' in err and len(err.splitlines()) == 1
    with pytest.raises(SweepSpecError) as raised:  # what the tool turns into that line: a ValueError subclass
        load_sweep_spec(path)
    assert isinstance(raised.value, ValueError)


# ---- one case, one row ----------------------------------------------------------------------------------------
def test_a_row_holds_the_runners_own_numbers(tmp_path):
    """The row's metrics against an independent run: the base file, the values set by hand, run_scenario."""
    spec = load_sweep_spec(write_spec(tmp_path, {**FOUR_CASES, 'set': {'simulator.duration_s': 4.0}}))
    case = spec.cases[3]
    row = run_case(case.payload(spec), row_columns(spec))
    scenario = load_scenario(CONFIG / 'case1_force_cancel.yaml')
    scenario.simulator.update({'duration_s': 4.0, 'wall.stiffness': 5.0e4})
    scenario.controller.update({'impedance.inertia': [0.2, 0.2], 'stability.contact_stiffness': 5.0e4})
    metrics = compute_metrics(run_scenario(scenario))
    assert row['status'] == 'ok' and row['sampled_stable'] is True and row['simulated_stable'] is True
    for name in ('peak_contact_force_n', 'free_space_rms_error_m', 'settling_time_s', 'first_contact_s'):
        assert row[name] == metrics[name], name
    assert row['peak_contact_force_n'] > 50.0  # the contact (1.35 to 3.6 s) is whole
    assert abs(row['peak_relative_to_prediction']) < 0.01  # eq. 13's prediction holds on the model-exact arm


def test_unstable_diverged_and_refused_cases_are_rows(tmp_path):
    spec = load_sweep_spec(write_spec(tmp_path, {
        'scenarios': ['case1_force_cancel'], 'set': {'simulator.duration_s': 0.5}, 'predict': False,
        'vary': {'/**.control_rate_hz': {'values': [150.0, 1000.0]},
                 'impedance_controller.impedance.damping': {'values': [100.0, -100.0]}}}))
    columns = row_columns(spec)
    rows = [run_case(case.payload(spec), columns) for case in spec.cases]
    by_key = {(r['/**.control_rate_hz'], r['impedance_controller.impedance.damping']): r for r in rows}
    unstable = by_key[(150.0, 100.0)]
    assert unstable['status'] == 'unstable' and unstable['sampled_stable'] is False
    assert unstable['spectral_radius'] > 1.0 and unstable['peak_contact_force_n'] is None  # not run
    assert by_key[(1000.0, 100.0)]['status'] == 'ok'
    refused = by_key[(1000.0, -100.0)]
    assert refused['status'] == 'refused' and 'positive definite' in refused['message']
    assert 'case1_force_cancel (case' in refused['message']  # names the case, not its temp file
    ran = load_sweep_spec(write_spec(tmp_path, {**spec_document(spec), 'run_unstable': True}, 'u.yaml'))
    diverged = run_case(ran.cases[0].payload(ran), columns)
    assert diverged['status'] == 'diverged' and diverged['simulated_stable'] is False
    assert 0.0 < diverged['divergence_time_s'] < 0.5 and f"{diverged['divergence_time_s']:.4f}" in diverged['message']


def spec_document(spec):
    return yaml.safe_load(spec.path.read_text())


def test_torque_roughness_separates_a_smooth_command_from_an_alternating_one():
    t = np.arange(0.0, 1.0, 1e-3)
    smooth = np.column_stack([10.0 + np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)])
    alternating = smooth + 2.0 * (-1.0) ** np.arange(len(t))[:, None]
    zeros = np.zeros((len(t), 2))

    def series(torque):
        return TimeSeries('s', 'hogan', t, zeros, zeros, zeros, zeros, zeros, torque)
    # hand value: second difference of sin(w t) is about -(w h)^2 sin; of (-1)^k it is 4 (-1)^k
    assert torque_roughness(series(smooth)) < 1e-3
    assert torque_roughness(series(alternating)) > 0.5


def test_period_metrics_by_hand():
    period, h = 2.0, 0.5
    t = np.arange(0.0, 5.0, h)  # 2.5 periods: the half period at the end is left out
    force = np.zeros((len(t), 2))
    force[3, 0], force[6, 0] = 40.0, 25.0  # t = 1.5 (period 1) and 3.0 (period 2)
    x_d = np.zeros((len(t), 2))
    x = np.column_stack([0.01 * np.arange(len(t)), np.zeros(len(t))])
    weights = np.arange(len(t), dtype=float)[:, None, None] * np.ones((1, 3, 2))
    weights[1] *= -10.0  # |w| = 10 at t = 0.5
    zeros = np.zeros((len(t), 2))
    series = TimeSeries('s', 'adaptive', t, zeros, zeros, x, x_d, force, zeros, weights=weights)
    periods = period_metrics(series, period)
    assert [p['period'] for p in periods] == [1, 2]
    assert [p['peak_contact_force_n'] for p in periods] == [40.0, 25.0]
    assert [p['max_tracking_error_m'] for p in periods] == pytest.approx([0.03, 0.07])
    # free space after 0.2 s, outside contact: period 1 at t = 0.5, 1.0 (1.5 in contact); 2 at t = 2.0, 2.5, 3.5
    assert periods[0]['free_space_rms_error_m'] == pytest.approx(math.sqrt((0.01 ** 2 + 0.02 ** 2) / 2))
    assert periods[1]['free_space_rms_error_m'] == pytest.approx(math.sqrt((0.04 ** 2 + 0.05 ** 2 + 0.07 ** 2) / 3))
    assert [p['max_abs_weight'] for p in periods] == [10.0, 7.0]
    assert 'max_abs_weight' not in period_metrics(TimeSeries('s', 'hogan', t, zeros, zeros, x, x_d, force, zeros),
                                                  period)[0]


def test_serial_cli_writes_the_table_csv_and_report(tmp_path, capsys):
    path = write_spec(tmp_path, FOUR_CASES)
    assert sweep.main([str(path), '--out', str(tmp_path / 'out'), '--serial']) == 0
    out = tmp_path / 'out'
    table = pq.read_table(out / 'rows.parquet')
    assert table.num_rows == 4 and table.column('case_index').to_pylist() == [0, 1, 2, 3]
    csv_lines = (out / 'rows.csv').read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith('"case_index"')
    report = (out / 'report.md').read_text()
    assert 'cases: 4; rows: 4 (ok 4)' in report and '![peak_contact_force_n]' in report
    assert (out / 'figures' / 'peak_contact_force_n.png').stat().st_size > 1000
    assert not list((out / 'parts').iterdir())
    printed = capsys.readouterr().out
    assert '4 case(s), 0 finished earlier, 4 to run (serial)' in printed
    assert sweep.main([str(path), '--out', str(out), '--serial', '--no-figures']) == 0
    assert '4 finished earlier, 0 to run' in capsys.readouterr().out
    same_rows(pq.read_table(out / 'rows.parquet').to_pylist(), table.to_pylist())


def test_a_killed_serial_sweep_resumes_from_its_parts(tmp_path):
    """kill -9 of the command itself: the parts written so far are kept and not run again."""
    spec_path = write_spec(tmp_path, {**FOUR_CASES, 'set': {'simulator.duration_s': 6.0,
                                                            'simulator.physics_substeps': 8}})
    out = tmp_path / 'out'
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    process = subprocess.Popen([sys.executable, '-m', 'fc_impedance.tools.sweep', str(spec_path), '--out', str(out),
                                '--serial', '--no-figures'], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    def parts():
        return list((out / 'parts').glob('part-*.parquet')) if (out / 'parts').is_dir() else []
    deadline = time.monotonic() + 120.0
    while not parts():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.02)
    process.kill()
    process.communicate()
    kept = sum(pq.read_table(p).num_rows for p in (out / 'parts').glob('part-*.parquet'))
    assert 1 <= kept < 4
    summary = sweep.execute(load_sweep_spec(spec_path), out, serial=True, progress=False, say=lambda _: None)
    assert summary['skipped'] == kept and summary['ran'] == 4 - kept
    assert not (out / '.cases').exists()  # the killed run's case file went with the next run's scratch folder
    assert summary['table'].column('status').to_pylist() == ['ok'] * 4


# ---- on Ray -----------------------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def ray_session(tmp_path_factory):
    pytest.importorskip('ray')
    from fc_impedance.tools.sweep_ray import RaySession
    folder = tmp_path_factory.mktemp('ray')
    had_variable = 'RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER' in os.environ
    token_file = Path.home() / '.ray' / 'auth_token'
    had_token = token_file.exists()
    sigterm = signal.getsignal(signal.SIGTERM)
    with RaySession(workers=2, temp_dir=folder) as session:
        yield session
    shutil.rmtree(folder, ignore_errors=True)
    assert token_file.exists() == had_token  # the cluster's token stayed in this process's environment
    assert signal.getsignal(signal.SIGTERM) is sigterm  # ray.init's handler went with the session
    assert 'RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER' not in os.environ or had_variable


def test_ray_stays_on_loopback_with_workers_at_normal_priority(ray_session):
    import psutil
    import ray

    @ray.remote
    def niceness():
        return os.nice(0)
    assert ray.get([niceness.remote() for _ in range(2)]) == [0, 0]  # Ray's own default would be 15
    addresses, owners = set(), {}
    # Ray's processes only: this process and the nodes other tests start hold the middleware's own sockets (DDS
    # binds 0.0.0.0 and the host's address for its unicast locators whatever the discovery range).
    for child in psutil.Process().children(recursive=True):
        try:
            command = ' '.join(child.cmdline())[:120]
            if 'ray' not in command:
                continue
            found = ({c.laddr.ip for c in child.net_connections('inet')}
                     | {c.raddr.ip for c in child.net_connections('inet') if c.raddr})
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        addresses |= found
        for address in found:
            owners.setdefault(address, set()).add(f'{child.pid}: {command}')
    loopback = {'127.0.0.1', '::ffff:127.0.0.1'}
    assert addresses and addresses <= loopback, {a: owners[a] for a in addresses - loopback}  # who holds which


def test_four_cases_on_ray_equal_the_serial_loop(tmp_path, ray_session):
    spec = load_sweep_spec(write_spec(tmp_path, FOUR_CASES))
    quiet = {'progress': False, 'say': lambda _: None}
    serial = sweep.execute(spec, tmp_path / 'serial', serial=True, **quiet)['table'].to_pylist()
    on_ray = sweep.execute(spec, tmp_path / 'ray', session=ray_session, **quiet)
    assert on_ray['ran'] == 4
    rows = on_ray['table'].to_pylist()
    assert [row['status'] for row in rows] == ['ok'] * 4
    assert len({row['worker'] for row in rows} - {row['worker'] for row in serial}) >= 1  # ran elsewhere
    same_rows(rows, serial)


def _case_processes():
    """This test's Ray workers while they run a case: title 'ray::fc-sweep case <index>'."""
    import psutil
    found = {}
    for child in psutil.Process().children(recursive=True):
        try:
            title = child.cmdline()[0] if child.cmdline() else ''
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        if title.startswith('ray::fc-sweep case '):
            found[child.pid] = int(title.rsplit(' ', 1)[1])
    return found


def _case_folders():
    import tempfile
    return set(Path(tempfile.gettempdir()).glob('fc-sweep-case-*'))


def test_a_killed_worker_is_retried_and_the_sweep_completes(tmp_path, ray_session):
    before = _case_folders()
    spec = load_sweep_spec(write_spec(tmp_path, {**FOUR_CASES, 'set': {'simulator.duration_s': 6.0,
                                                                       'simulator.physics_substeps': 8}}))
    killed = {}

    def kill_one():
        deadline = time.monotonic() + 120.0
        while not killed and time.monotonic() < deadline:
            for pid, index in _case_processes().items():
                os.kill(pid, signal.SIGKILL)
                killed[pid] = index
                break
            time.sleep(0.01)
    killer = threading.Thread(target=kill_one)
    killer.start()
    summary = sweep.execute(spec, tmp_path / 'out', session=ray_session, progress=False, say=lambda _: None)
    killer.join()
    assert killed, 'no worker was seen running a case'
    (pid, index), = killed.items()
    rows = summary['table'].to_pylist()
    assert [row['status'] for row in rows] == ['ok'] * 4
    assert rows[index]['worker'].rsplit(':', 1)[1] != str(pid)  # the killed case ran again, in another worker
    serial = [run_case(case.payload(spec), row_columns(spec)) for case in spec.cases[index:index + 1]]
    same_rows(rows[index:index + 1], serial)
    assert _case_folders() == before  # the killed worker's case file was in the session's scratch folder


def test_an_interrupted_ray_sweep_keeps_its_rows_and_resumes(tmp_path, ray_session, monkeypatch):
    spec = load_sweep_spec(write_spec(tmp_path, {
        **FOUR_CASES, 'set': {'simulator.duration_s': 5.0},
        'vary': {**FOUR_CASES['vary'], 'impedance_controller.impedance.damping': {'values': [90.0, 110.0]}}}))
    out = tmp_path / 'out'
    add_row, rows_added = sweep_table.RowStore.add, []

    def add_then_interrupt(store, row):
        """Ctrl-C right after the first row, whenever it comes: a signal timed from another thread can arrive after
        the last row (rows that finish together are taken in one turn)."""
        add_row(store, row)
        rows_added.append(row)
        if len(rows_added) == 1:
            signal.raise_signal(signal.SIGINT)  # the signal itself: Python raises KeyboardInterrupt in the main thread

    # Ctrl-C as a fresh fc-sweep process takes it (Python's KeyboardInterrupt): a node run in this test process
    # earlier (run_node) leaves its own SIGINT handler installed, which only asks the node to stop.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        monkeypatch.setattr(sweep_table.RowStore, 'add', add_then_interrupt)
        with pytest.raises(KeyboardInterrupt):
            sweep.execute(spec, out, session=ray_session, progress=False, say=lambda _: None)
        monkeypatch.undo()
    finally:
        signal.signal(signal.SIGINT, previous)
    kept = pq.read_table(out / 'rows.parquet').to_pylist()
    assert 1 <= len(kept) < 8 and all(row['status'] == 'ok' for row in kept)
    summary = sweep.execute(spec, out, session=ray_session, progress=False, say=lambda _: None)
    assert summary['skipped'] == len(kept) and summary['ran'] == 8 - len(kept)
    rows = summary['table'].to_pylist()
    assert [row['case_index'] for row in rows] == list(range(8)) and all(row['status'] == 'ok' for row in rows)
    same_rows([row for row in rows if row['case_hash'] in {k['case_hash'] for k in kept}], kept)
