"""Long runs: per-period metrics against a run built by hand, the long scenarios and what is refused at load, the gate
on the paper's arm stopping the drift that the paper's law shows, and the gated law equal on both code paths."""

import math

import numpy as np
import pytest
import yaml
from conftest import CONFIG

from fc_impedance.analysis.metrics import compute_metrics, period_metrics
from fc_impedance.analysis.periods import paper_arm_targets, release_force, summarize
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.timeseries import TimeSeries
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario


def hand_built_run():
    """3.5 periods of 1 s at 100 Hz. Period p (1-based): free-space error p mm, a contact of 10 p N from t = p - 0.5
    lasting 0.1 s with an error of 10 p mm, |w| up to p. Period 1 starts with 50 mm (t <= 0.2 s: not free space);
    the sample at t = 1.00 s (the first of period 2) has 9 mm; the half period 4 pushes 99 N (not a whole period)."""
    t = np.arange(350) / 100.0
    period = np.floor(t).astype(int) + 1
    error = period * 1e-3
    force = np.zeros(350)
    contact = (t - (period - 1) >= 0.5) & (t - (period - 1) < 0.6)
    force[contact] = 10.0 * period[contact]
    error[contact] = 10e-3 * period[contact]
    error[t <= 0.2] = 0.05
    error[100] = 9e-3
    force[period == 4] = 99.0
    weights = np.zeros((350, 3, 2))
    weights[:, 1, 0] = -period.astype(float)  # the largest |w| is negative: abs, not max
    x = np.column_stack([error, np.zeros(350)])
    zeros = np.zeros((350, 2))
    return TimeSeries('hand', 'adaptive', t, zeros, zeros, x, zeros, np.column_stack([force, np.zeros(350)]), zeros,
                      None, weights, 0.95)


def test_period_metrics_of_a_run_built_by_hand():
    periods = period_metrics(hand_built_run(), 1.0)
    assert [entry['period'] for entry in periods] == [1, 2, 3]
    assert [entry['peak_contact_force_n'] for entry in periods] == [10.0, 20.0, 30.0]
    assert [entry['max_tracking_error_m'] for entry in periods] == [0.05, 0.02, 0.03]
    assert [entry['max_abs_weight'] for entry in periods] == [1.0, 2.0, 3.0]
    # Period 1: 69 free samples after 0.2 s (t = 0.21 ... 0.99 without the 10 of contact), all 1 mm.
    assert periods[0]['free_space_rms_error_m'] == pytest.approx(1e-3, rel=1e-12)
    # Period 2: 90 free samples, one of 9 mm (t = 1.00 s belongs to period 2) and 89 of 2 mm.
    assert periods[1]['free_space_rms_error_m'] == pytest.approx(math.sqrt((81 + 89 * 4) / 90) * 1e-3, rel=1e-12)
    assert periods[2]['free_space_rms_error_m'] == pytest.approx(3e-3, rel=1e-12)


def test_compute_metrics_adds_the_periods_only_when_asked():
    series = hand_built_run()
    assert 'periods' not in compute_metrics(series)
    assert compute_metrics(series, 1.0)['periods'] == period_metrics(series, 1.0)
    assert period_metrics(series, 10.0) == []  # shorter than one period
    for bad in (0.0, -1.0, math.nan, 'ten'):
        with pytest.raises(ConfigurationError, match='reference period'):
            period_metrics(series, bad)


def test_summary_and_targets_of_hand_made_periods():
    peaks = [140.0, 146.0, 133.5] + [140.0] * 17
    rms = [0.004, 0.0029] + [0.001] * 18
    weights = [50.0] * 10 + [50.0] * 9 + [56.0]
    periods = [{'period': p + 1, 'peak_contact_force_n': peaks[p], 'free_space_rms_error_m': rms[p],
                'max_tracking_error_m': 0.05, 'max_abs_weight': weights[p]} for p in range(20)]
    summary = summarize(periods)
    assert summary['peak_largest_change'] == pytest.approx(6.5 / 140.0)
    assert summary['free_rms_max_after_first_m'] == 0.0029  # the first period's 4 mm does not count
    assert (summary['weight_first_ten'], summary['weight_last_ten']) == (50.0, 56.0)
    # peaks within 4.6 % of the first and 5.7 % of Hogan's, 2.9 mm after the first period, but |w| 56 / 50 > 1.1
    assert [target.passed for target in paper_arm_targets(periods, 141.63)] == [True, True, True, False]
    periods[1]['peak_contact_force_n'] = 147.1  # 5.07 % above the first period
    periods[2]['free_space_rms_error_m'] = 0.00301
    assert [target.passed for target in paper_arm_targets(periods, 141.63)] == [False, True, False, False]


def test_release_force_counts_only_a_withdrawing_reference():
    series = hand_built_run()
    t = series.t
    series.x_d = np.column_stack([0.95 + 0.01 * np.cos(2 * np.pi * t), np.zeros(350)])  # in the wall around t = k
    series.wrench[:] = 0.0
    series.wrench[(t > 0.3) & (t < 0.32), 0] = 7.0   # reference withdrawing (cos falling) outside the wall: counted
    series.wrench[(t > 0.7) & (t < 0.72), 0] = 11.0  # reference approaching (cos rising) outside the wall: the impact
    series.wrench[(t > 1.0) & (t < 1.1), 0] = 50.0   # reference inside the wall: ordinary contact
    assert release_force(series) == 7.0


@pytest.mark.parametrize('name, periods', [('case2_adaptive_long', 60), ('panda_wall_adaptive_long', 20)])
def test_the_long_scenarios_are_whole_periods_with_the_gate(name, periods):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    assert scenario.whole_periods >= periods
    assert scenario.simulator['duration_s'] == scenario.whole_periods * scenario.reference_period
    assert scenario.controller['adaptive.contact_force_n'] > 0.0 and scenario.controller['adaptive.leak_rate'] > 0.0


def test_the_long_case2_is_case2_with_the_gate_and_60_periods():
    short, long = (load_scenario(CONFIG / f'{name}.yaml') for name in ('case2_adaptive', 'case2_adaptive_long'))
    assert short.law().gate is None  # the paper's law, for the reproduction
    gate_keys = {'adaptive.contact_force_n', 'adaptive.contact_hold_s', 'adaptive.contact_lookback_s',
                 'adaptive.leak_rate'}
    differing = {key for key in short.controller if short.controller[key] != long.controller[key]}
    assert differing <= gate_keys
    assert {key for key in short.simulator if short.simulator[key] != long.simulator[key]} == {'duration_s'}
    assert short.trajectory == long.trajectory


def write_variant(tmp_path, name, section, **changes):
    document = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    parameters = document[section]['ros__parameters']
    for dotted, value in changes.items():
        *path, leaf = dotted.split('__')
        target = parameters
        for part in path:
            target = target.setdefault(part, {})
        target[leaf] = value
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.mark.parametrize('section, changes, match', [
    ('simulator', {'duration_s': 25.0}, 'duration_s 25 s is not a whole number of reference periods .* make it 20 '
                                        'or 30 s'),
    ('simulator', {'duration_s': 600.5}, 'make it 600 or 610 s'),
    ('impedance_controller', {'adaptive__basis_period_s': 5.0},
     "adaptive.basis_period_s 5 s is not the reference's period .* set basis_period_s to 10"),
    ('impedance_controller', {'adaptive__contact_force_n': -1.0}, 'adaptive.contact_force_n must be >= 0'),
    ('impedance_controller', {'adaptive__leak_rate': 200.0}, 'adaptive.leak_rate must be <= 100'),
    ('impedance_controller', {'adaptive__contact_hold_s': 3.0, 'adaptive__contact_lookback_s': 2.0},
     'half of the basis period'),
    ('impedance_controller', {'adaptive__feedforward': 'inertia'}, 'adaptive.feedforward must be one of none, '
                                                                   'gravity'),
])
def test_bad_long_scenarios_are_refused_at_load_with_the_reason(tmp_path, section, changes, match):
    path = write_variant(tmp_path, 'case2_adaptive_long', section, **changes)
    with pytest.raises(ConfigurationError, match=match) as caught:
        load_scenario(path)
    assert '\n' not in str(caught.value)


def test_what_the_period_rules_leave_alone(tmp_path):
    for changes in ({'duration_s': 5.0}, {'duration_s': 30.0}, {'duration_s': 0.0}):  # part of one period, whole
        load_scenario(write_variant(tmp_path, 'case2_adaptive_long', 'simulator', **changes))
    # A fixed point has no period; a law that is not adaptive has no basis to check.
    load_scenario(write_variant(tmp_path, 'case2_adaptive_long', 'trajectory', kind='fixed_point', center=[0.8, 0.9]))
    load_scenario(write_variant(tmp_path, 'case1_hogan', 'impedance_controller', adaptive__basis_period_s=5.0))


def first_periods(name, periods, **controller):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    scenario.simulator['duration_s'] = periods * scenario.reference_period
    scenario.controller.update(controller)
    return scenario


def test_the_gate_stops_the_drift_of_the_papers_law_on_case2():
    """Three periods: the paper's law pushes 9 % harder in the third contact than in the first; the gate keeps the
    peaks within 0.2 % and the free-space error below the first period's."""
    paper = period_metrics(run_scenario(first_periods('case2_adaptive', 3)), 10.0)
    gated = period_metrics(run_scenario(first_periods('case2_adaptive_long', 3)), 10.0)
    paper_peaks = [entry['peak_contact_force_n'] for entry in paper]
    gated_peaks = [entry['peak_contact_force_n'] for entry in gated]
    print(f'peaks: paper {np.round(paper_peaks, 2)} N, gated {np.round(gated_peaks, 2)} N')
    assert paper_peaks[2] > 1.08 * paper_peaks[0]
    assert max(abs(peak / gated_peaks[0] - 1) for peak in gated_peaks) < 2e-3
    assert gated[2]['free_space_rms_error_m'] < gated[0]['free_space_rms_error_m'] < 2e-3


def test_the_gated_case2_through_the_urdf_path_equals_the_closed_form():
    """One period, contact and gate included (the detection, the hold, the leak in free space after it): the
    task-space law on the paper's URDF and the 2-link law agree."""
    scenario = first_periods('case2_adaptive_long', 1)
    closed_form = period_metrics(run_scenario(scenario), 10.0)
    scenario.controller['robot_description_file'] = 'urdf/two_link_arm.urdf'
    generic = period_metrics(run_scenario(scenario), 10.0)
    for expected, actual in zip(closed_form, generic, strict=True):
        for key, value in expected.items():
            assert actual[key] == pytest.approx(value, rel=1e-9), key


def test_reproduce_writes_the_periods_of_a_long_run_and_its_figure(tmp_path):
    from fc_impedance.tools import reproduce
    configs = tmp_path / 'config'
    configs.mkdir()
    write_variant(configs, 'case2_adaptive_long', 'simulator', duration_s=20.0)
    write_variant(configs, 'case1_hogan', 'simulator')  # one period: no per-period figures
    out = tmp_path / 'out'
    # --long: the default set leaves the *_long scenarios out (test_long_scenario_selection.py)
    assert reproduce.main(['--config-dir', str(configs), '--out', str(out), '--jobs', '1', '--long']) == 0
    metrics = yaml.safe_load((out / 'metrics.json').read_text())
    assert [entry['period'] for entry in metrics['case2_adaptive_long']['periods']] == [1, 2]
    assert 'periods' not in metrics['case1_hogan']
    assert (out / 'figures' / 'fig_case2_adaptive_long_periods.png').stat().st_size > 0
    report = (out / 'report.md').read_text()
    assert '| case2_adaptive_long | 2 |' in report and 'fig_case2_adaptive_long_periods.png' in report


def test_the_gated_panda_keeps_its_contact_force_and_learns_free_space():
    """Three periods of the Panda scenario (the paper's law with these gains diverges in its third contact,
    bench/adaptive_long_run.py): every peak within 2 % of Hogan's prediction for the same impedance, the free-space
    error falling, the weights small (the URDF's gravity is fed forward)."""
    from fc_impedance.analysis.contact_prediction import predict_peak_contact_force
    scenario = first_periods('panda_wall_adaptive_long', 3)
    periods = period_metrics(run_scenario(scenario), 10.0)
    hogan = predict_peak_contact_force(scenario, 'hogan')
    print([(round(entry['peak_contact_force_n'], 3), round(entry['free_space_rms_error_m'] * 1e3, 3))
           for entry in periods], f'Hogan {hogan:.3f} N')
    assert all(abs(entry['peak_contact_force_n'] / hogan - 1) < 0.02 for entry in periods)  # 1.1 % below
    assert periods[2]['free_space_rms_error_m'] < periods[0]['free_space_rms_error_m'] < 1e-3
    assert max(entry['max_abs_weight'] for entry in periods) < 1.0


@pytest.mark.ros
@pytest.mark.parametrize('name, duration', [('case2_adaptive_long', 4.0), ('panda_wall_adaptive_long', 2.0)])
def test_the_gated_law_through_the_ros_graph_equals_the_offline_runner(name, duration):
    """Simulator, trajectory and controller in lockstep, through the first contact (its detection, the look-back
    and the hold): the same torques as the offline runner, bit for bit."""
    from fc_impedance.tools.bringup import Graph
    with Graph(CONFIG / f'{name}.yaml', duration=duration) as graph:
        graph.run(timeout_sec=300)
        through_graph = graph.time_series()
    offline = load_scenario(CONFIG / f'{name}.yaml')
    offline.simulator['duration_s'] = duration
    offline = run_scenario(offline)
    assert len(through_graph.t) == len(offline.t)
    np.testing.assert_array_equal(through_graph.torque, offline.torque)
