"""The force-cancel contact force as a function of M: quasi-static prediction vs the offline runner (Case 1)."""

import json
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.analysis.inertia_tuning import (
    contact_mobility,
    force_cancel_quasi_static_force,
    hogan_quasi_static_force,
    measured_peak_force,
    predict_for_scenario,
)
from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.tools import tune_inertia
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
#: Stable at 1 kHz with B = 100, K = 3000 (0.05 is refused by the sampled-stability check).
STABLE_INERTIAS = (0.1, 0.15, 0.2, 0.3)


@pytest.fixture(scope='module')
def scenario():
    return load_scenario(CONFIG / 'case1_force_cancel.yaml')


@pytest.fixture(scope='module')
def measured(scenario):
    return {m: measured_peak_force(m, scenario) for m in STABLE_INERTIAS}


def test_the_papers_m_predicts_the_measured_force_cancel_peak(scenario, measured):
    prediction = predict_for_scenario(scenario)
    assert prediction.inertia == (0.15, 0.15)
    assert measured[0.15].force_n == pytest.approx(157.7, abs=0.1)  # the offline runner's Case 1 peak
    # The brief asks for 5 %; measured: refined 0.003 %, closed form 0.23 %.
    assert prediction.force_n == pytest.approx(measured[0.15].force_n, rel=0.05)
    assert prediction.force_n == pytest.approx(measured[0.15].force_n, rel=5e-4)
    assert prediction.closed_form_n == pytest.approx(measured[0.15].force_n, rel=5e-3)
    # The peak comes B/K (33 ms) before the deepest point of the reference (t = 2.5 s), as measured (2.472 s).
    assert prediction.time_s == pytest.approx(2.5 - 100.0 / 3000.0, abs=3e-3)
    assert measured[0.15].time_s == pytest.approx(prediction.time_s, abs=5e-3)
    # The arm slides about 7 mm up the wall off the reference (the D_x^-1 coupling), as measured (1.007 m).
    assert prediction.contact_point[1] == pytest.approx(1.007, abs=1e-3)


def test_hogans_prediction_matches_its_measured_peak(scenario):
    prediction = predict_for_scenario(scenario)
    hogan = measured_peak_force(0.15, scenario, mode='hogan')
    assert hogan.mode == 'hogan' and hogan.force_n == pytest.approx(141.6, abs=0.1)
    assert prediction.hogan_n == pytest.approx(hogan.force_n, rel=5e-4)
    assert prediction.hogan_closed_form_n == pytest.approx(hogan.force_n, rel=1e-3)
    assert prediction.hogan_closed_form_n == pytest.approx(3000.0 * 5e4 / (3000.0 + 5e4) * 0.05)


def test_prediction_follows_the_measured_peaks_over_m(scenario, measured):
    for m_value, peak in measured.items():
        prediction = predict_for_scenario(scenario, m_value)
        assert peak.skipped is None
        assert prediction.force_n == pytest.approx(peak.force_n, rel=5e-4), m_value
        assert prediction.closed_form_n == pytest.approx(peak.force_n, rel=5e-3), m_value
    forces = [measured[m].force_n for m in STABLE_INERTIAS]
    assert all(np.diff(forces) < 0.0)  # measured: a heavier target inertia pushes less


def test_the_force_falls_monotonically_with_m_and_crosses_hogans_at_the_apparent_mass(scenario):
    inertias = np.geomspace(0.01, 10.0, 40)
    refined = np.array([predict_for_scenario(scenario, m).force_n for m in inertias[::8]])
    assert np.all(np.diff(refined) < 0.0)
    prediction = predict_for_scenario(scenario)
    mobility_xx = 1.0 / prediction.apparent_mass_kg
    closed = force_cancel_quasi_static_force(inertias, 3000.0, 5e4, 0.05, mobility_xx)
    assert np.all(np.diff(closed) < 0.0)
    # Limits: M -> 0 the arm reaches the reference inside the wall (f -> k_w delta); M -> infinity, f -> 0.
    assert force_cancel_quasi_static_force(1e-9, 3000.0, 5e4, 0.05, mobility_xx) == pytest.approx(5e4 * 0.05)
    assert force_cancel_quasi_static_force(1e9, 3000.0, 5e4, 0.05, mobility_xx) < 1e-3
    # Force-cancel equals Hogan where M A_xx = 1, i.e. M = the arm's apparent mass along the wall normal.
    m_x = prediction.apparent_mass_kg
    assert m_x == pytest.approx(TwoLinkArm().apparent_mass(TwoLinkArm().inverse_kinematics([0.95, 1.0])))
    assert m_x == pytest.approx(0.168, abs=1e-3)
    assert force_cancel_quasi_static_force(m_x, 3000.0, 5e4, 0.05, mobility_xx) == pytest.approx(
        hogan_quasi_static_force(3000.0, 5e4, 0.05))
    assert predict_for_scenario(scenario, 0.9 * m_x).force_n > prediction.hogan_n
    assert predict_for_scenario(scenario, 1.1 * m_x).force_n < prediction.hogan_n


def test_contact_mobility_is_the_inverse_cartesian_inertia():
    arm = TwoLinkArm()
    q = arm.inverse_kinematics([0.95, 1.0])
    np.testing.assert_allclose(contact_mobility(arm, [0.95, 1.0]), np.linalg.inv(arm.cartesian_dynamics(q, [0, 0])[0]))


def test_an_inertia_too_small_for_the_control_rate_is_skipped_not_run(scenario):
    result = measured_peak_force(0.05, scenario)
    assert result.skipped is not None and 'unstable at 1000 Hz' in result.skipped
    assert np.isnan(result.force_n)
    with pytest.raises(ValueError, match='target inertia M'):  # bad input is an error, not a skip
        measured_peak_force(-0.1, scenario)


def test_a_reference_that_never_touches_the_wall_has_nothing_to_predict(scenario):
    far = load_scenario(CONFIG / 'case1_force_cancel.yaml')
    far.simulator['wall.point'] = [1.2, 0.0, 0.0]
    with pytest.raises(ConfigurationError, match='never enters the wall'):
        predict_for_scenario(far)


def test_cli_prints_the_table_and_writes_the_plot(tmp_path, capsys):
    assert tune_inertia.main(['--inertia', '0.05', '0.15', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'apparent mass' in out and 'not run: unstable at 1000 Hz' in out
    row = next(line for line in out.splitlines() if line.split()[:1] == ['0.15'])
    assert '157.73' in row and '141.6' in row
    document = json.loads((tmp_path / 'inertia_tuning.json').read_text())
    assert [row['inertia_kg'] for row in document['rows']] == [0.05, 0.15]
    assert document['rows'][0]['measured_n'] is None
    assert (tmp_path / 'inertia_tuning.png').stat().st_size > 10_000


@pytest.mark.parametrize('argv, message', [
    (['--inertia', '0'], 'must be positive'),
    (['--inertia', 'abc'], 'invalid float value'),
    (['--scenario', 'nope'], 'unknown scenario'),
    (['--config-dir', '/nonexistent/dir'], 'does not exist'),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    assert tune_inertia.main([*argv, '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
