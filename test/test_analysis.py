"""Figures and report from small synthetic runs: files written, verdicts right, links resolving."""

import re
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.analysis.figures import write_figures
from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.analysis.report import CLAIMS, evaluate_claims, format_claims_table, write_report
from fc_impedance.core.timeseries import TimeSeries

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
CASE1_FIGURES = {'fig02_case1_cartesian.png', 'fig03_case1_joints.png', 'fig04_case1_torques.png',
                 'fig05_case1_contact_force.png'}
CASE2_FIGURES = {'fig06_case2_cartesian.png', 'fig07_case2_joints.png', 'fig08_case2_torques.png',
                 'fig09_case2_contact_force.png', 'fig10_case2_approximation.png'}
WALL_X = 0.95
LINK = 0.75


def synthetic_run(name: str, mode: str, stiffness_scale: float = 1.0, samples: int = 2000) -> TimeSeries:
    """A circle with a decaying start-up error, clipped by the wall into a contact bump; q by inverse kinematics."""
    t = np.linspace(0.0, 10.0, samples, endpoint=False)
    omega = 2.0 * np.pi / 10.0
    x_d = np.column_stack([0.8 + 0.2 * np.sin(omega * t), 1.0 - 0.2 * np.cos(omega * t)])
    x = x_d.copy()
    x[:, 1] -= 0.05 * np.exp(-t / 0.02)
    penetration = 0.003 * stiffness_scale * np.clip((x_d[:, 0] - WALL_X) / 0.05, 0.0, None)
    x[:, 0] = np.where(x_d[:, 0] > WALL_X, WALL_X + penetration, x[:, 0])
    cos_q2 = (x[:, 0] ** 2 + x[:, 1] ** 2 - 2 * LINK ** 2) / (2 * LINK ** 2)
    q2 = np.arccos(np.clip(cos_q2, -1.0, 1.0))
    q1 = np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(LINK * np.sin(q2), LINK + LINK * np.cos(q2))
    q = np.column_stack([q1, q2])
    dq = np.gradient(q, t, axis=0)
    wrench = np.column_stack([5e4 * np.clip(x[:, 0] - WALL_X, 0.0, None), np.zeros(samples)])
    torque = np.column_stack([5.0 - 0.9 * wrench[:, 0], 0.5 - 0.6 * wrench[:, 0]])
    torque[:3, 0] += [500.0, 160.0, 40.0]
    h_hat = weights = None
    if mode == 'adaptive':
        weights = np.zeros((samples, 21, 2))
        weights[:, 0, 0], weights[:, 0, 1] = -30.0, 50.0
        weights[:, 1:, 0] = np.outer(np.tanh(t / 3.0), np.linspace(-2.0, 2.0, 20))
        h_hat = np.column_stack([-3.0 + np.sin(t), 5.0 + 0.5 * np.cos(t)])
    return TimeSeries(name, mode, t, q, dq, x, x_d, wrench, torque, h_hat, weights, WALL_X)


@pytest.fixture(scope='module')
def runs() -> dict[str, TimeSeries]:
    return {'case1_hogan': synthetic_run('case1_hogan', 'hogan'),
            'case1_force_cancel': synthetic_run('case1_force_cancel', 'force_cancel', 1.12),
            'case2_adaptive': synthetic_run('case2_adaptive', 'adaptive', 0.98)}


@pytest.fixture(scope='module')
def full_set(runs, tmp_path_factory) -> tuple[Path, list[Path]]:
    """All figures of the three scenarios plus an extra run that never touches the wall (overview only)."""
    out = tmp_path_factory.mktemp('reproduce')
    free = synthetic_run('free_space', 'hogan')
    free.wrench[:] = 0.0
    return out, write_figures({**runs, 'free_space': free}, out / 'figures')


def good_metrics() -> dict[str, dict]:
    """Metrics inside every accepted range."""
    base = {'samples': 10000, 'duration_s': 10.0, 'peak_tangential_force_n': 0.0, 'contact_duration_s': 2.27,
            'first_contact_s': 1.35, 'tracking_error_at_0p1s_m': 0.0022, 'settling_time_s': 0.075,
            'free_space_rms_error_m': 0.0001, 'max_contact_deviation_m': 0.047, 'max_abs_torque_nm': [509.8, 98.9]}
    return {'case1_hogan': {**base, 'mode': 'hogan', 'peak_contact_force_n': 141.6},
            'case1_force_cancel': {**base, 'mode': 'force_cancel', 'peak_contact_force_n': 157.7},
            'case2_adaptive': {**base, 'mode': 'adaptive', 'peak_contact_force_n': 139.6,
                               'tracking_error_at_0p1s_m': 0.0031, 'free_space_rms_error_m': 0.0021,
                               'max_abs_weight': 50.2}}


def claim_row(table: str, description: str) -> list[str]:
    for line in table.splitlines():
        cells = [cell.strip() for cell in line.strip().strip('|').split(' | ')]
        if cells[0] == description:
            return cells
    raise AssertionError(f'no row {description!r} in\n{table}')


def assert_png(path: Path) -> None:
    assert path.is_file()
    assert path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG_SIGNATURE


# ---------------------------------------------------------------------------------------------------------- figures

def test_full_set_writes_every_figure(full_set):
    out, paths = full_set
    assert {p.name for p in paths} == CASE1_FIGURES | CASE2_FIGURES | {'fig_overview.png'}
    assert all(p.parent == out / 'figures' for p in paths)
    for path in paths:
        assert_png(path)


def test_subset_writes_only_the_figures_it_can(runs, tmp_path):
    paths = write_figures({'case1_hogan': runs['case1_hogan']}, tmp_path)
    assert {p.name for p in paths} == CASE1_FIGURES | {'fig_overview.png'}
    for path in paths:
        assert_png(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_no_runs_no_figures(tmp_path):
    assert write_figures({}, tmp_path / 'figures') == []


# ---------------------------------------------------------------------------------------------------------- claims

def test_claims_pass_inside_the_ranges():
    results = evaluate_claims(good_metrics(), {'free_space_torque_agreement': 0.0})
    assert len(results) == len(CLAIMS)
    assert all(verdict is True for _, _, verdict in results), [(c.description, v) for c, v, ok in results if not ok]


@pytest.mark.parametrize(('scenario', 'key', 'value', 'description'), [
    ('case1_hogan', 'peak_contact_force_n', 134.0, 'Case 1, Hogan: peak contact force'),
    ('case1_hogan', 'peak_contact_force_n', 148.5, 'Case 1, Hogan: peak contact force'),
    ('case1_force_cancel', 'peak_contact_force_n', 170.0, 'Case 1, force-cancel: peak contact force'),
    ('case1_hogan', 'peak_tangential_force_n', 0.5, 'tangential force on the smooth wall (largest over all runs)'),
    ('case1_force_cancel', 'tracking_error_at_0p1s_m', 0.006, 'Case 1, force-cancel: tracking error at t = 0.1 s'),
    ('case1_hogan', 'settling_time_s', float('nan'),
     'Case 1, Hogan: settling time (error stays below 5 mm)'),
    ('case2_adaptive', 'peak_contact_force_n', 165.0, 'Case 2: peak contact force relative to Case 1 Hogan'),
    ('case2_adaptive', 'free_space_rms_error_m', 0.01, 'Case 2: free-space RMS tracking error after 0.2 s'),
    ('case2_adaptive', 'max_abs_weight', float('inf'), 'Case 2: weights bounded (largest |w| over the run)'),
])
def test_a_value_outside_its_range_fails_only_its_row(scenario, key, value, description):
    metrics = good_metrics()
    metrics[scenario][key] = value
    table = format_claims_table(metrics, {'free_space_torque_agreement': 0.0})
    escaped = description.replace('|', r'\|')
    assert claim_row(table, escaped)[-1] == '❌'
    others = [line for line in table.splitlines()[2:] if not line.startswith(f'| {escaped} |')]
    assert all(line.endswith('| ✅ |') for line in others), table


def test_boundaries_and_scaled_display():
    metrics = good_metrics()
    metrics['case1_hogan']['peak_contact_force_n'] = 135.0
    metrics['case2_adaptive']['peak_contact_force_n'] = 135.0 * 1.149
    table = format_claims_table(metrics)
    assert claim_row(table, 'Case 1, Hogan: peak contact force')[-2:] == ['135.0 N', '✅']
    assert claim_row(table, 'Case 2: peak contact force relative to Case 1 Hogan')[-2:] == ['+14.9 %', '✅']
    assert claim_row(table, 'Case 1, Hogan: tracking error at t = 0.1 s')[-2] == '2.20 mm'


def test_torque_agreement_comes_from_extra():
    description = 'Case 1: free-space torques, Hogan vs force-cancel (largest relative difference)'
    assert claim_row(format_claims_table(good_metrics()), description)[-2:] == ['—', '—']
    assert claim_row(format_claims_table(good_metrics(), {'free_space_torque_agreement': 1e-6}),
                     description)[-1] == '❌'
    assert claim_row(format_claims_table(good_metrics(), {'free_space_torque_agreement': 1e-12}),
                     description)[-1] == '✅'


def test_missing_scenarios_are_not_judged():
    metrics = {'case1_hogan': good_metrics()['case1_hogan']}
    table = format_claims_table(metrics)
    assert claim_row(table, 'Case 1, Hogan: peak contact force')[-1] == '✅'
    assert claim_row(table, 'Case 1, force-cancel: peak contact force')[-2:] == ['—', '—']
    assert claim_row(table, 'Case 2: peak contact force relative to Case 1 Hogan')[-2:] == ['—', '—']


def test_columns_show_one_measured_column_per_source():
    offline = good_metrics()
    graph = good_metrics()
    graph['case1_force_cancel']['peak_contact_force_n'] = 175.0
    del graph['case2_adaptive']
    table = format_claims_table(offline, {'free_space_torque_agreement': {'offline runner': 0.0, 'ROS graph': 2e-9}},
                                columns={'offline runner': offline, 'ROS graph': graph})
    header = claim_row(table, 'claim')
    assert header == ['claim', 'paper', 'accepted', 'offline runner', 'verdict', 'ROS graph', 'verdict']
    assert claim_row(table, 'Case 1, force-cancel: peak contact force')[3:] == ['157.7 N', '✅', '175.0 N', '❌']
    assert claim_row(table, 'Case 2: weights bounded (largest \\|w\\| over the run)')[3:] == ['50.2', '✅', '—', '—']
    agreement = claim_row(table, 'Case 1: free-space torques, Hogan vs force-cancel (largest relative difference)')
    assert agreement[4] == '✅' and agreement[6] == '❌'


# ---------------------------------------------------------------------------------------------------------- report

def test_report_from_synthetic_runs(runs, full_set):
    out, figures = full_set
    metrics = {name: compute_metrics(series) for name, series in runs.items()}
    path = write_report(metrics, out / 'report.md', figures, {'free_space_torque_agreement': 0.0})
    text = path.read_text(encoding='utf-8')
    assert text.startswith('# ')
    assert "## The paper's claims beside the measured values" in text
    assert format_claims_table(metrics, {'free_space_torque_agreement': 0.0}) in text
    assert '## Readings of the paper we had to choose' in text and 'constant term 0.1' in text
    for key in ('peak_contact_force_n', 'tracking_error_at_0p1s_m', 'max_abs_torque_nm', 'max_abs_weight'):
        assert f'| {key} |' in text
    links = re.findall(r'!\[([^\]]+)\]\(([^)]+)\)', text)
    assert len(links) == len(figures)
    for caption, link in links:
        assert not Path(link).is_absolute() and link.startswith('figures/')
        assert_png(path.parent / link)
        assert caption
    assert 'Paper Fig. 10' in text


def test_report_verdicts_columns_and_choices(tmp_path, full_set):
    _, figures = full_set
    bad = good_metrics()
    bad['case1_hogan']['peak_contact_force_n'] = 100.0
    path = write_report(good_metrics(), tmp_path / 'nested' / 'report.md', figures,
                        extra={'choices': ['our own reading'], 'free_space_torque_agreement': 0.0},
                        columns={'offline runner': good_metrics(), 'ROS graph': bad})
    text = path.read_text(encoding='utf-8')
    row = claim_row(text, 'Case 1, Hogan: peak contact force')
    assert row[3:] == ['141.6 N', '✅', '100.0 N', '❌']
    assert '### offline runner' in text and '### ROS graph' in text
    assert '- our own reading' in text and 'constant term 0.1' not in text
    for _, link in re.findall(r'!\[([^\]]+)\]\(([^)]+)\)', text):
        assert (path.parent / link).resolve().is_file()
