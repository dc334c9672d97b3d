"""The command-line tools: exit codes, one-line errors, and the files they promise (design.md § 3)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.timeseries import TimeSeries
from fc_impedance.tools import reproduce

CONFIG = Path(__file__).resolve().parents[1] / 'config'
METRIC_KEYS = {'peak_contact_force_n', 'contact_duration_s', 'tracking_error_at_0p1s_m', 'free_space_rms_error_m',
               'max_abs_torque_nm'}


def test_fused_plant_terms_equal_the_separate_model_terms():
    arm = TwoLinkArm()
    rng = np.random.default_rng(3)
    for q1, q2, dq1, dq2 in rng.uniform([-3, 0.2, -4, -4], [3, 3.0, 4, 4], size=(50, 4)):
        x, _, j11, j12, *_ = arm.kinematics_scalars(q1, q2, dq1, dq2)
        d11, d12, d22, cdq1, cdq2, g1, g2 = arm.dynamics_scalars(q1, q2, dq1, dq2)
        np.testing.assert_allclose(arm.plant_terms_scalars(q1, q2, dq1, dq2),
                                   (x, j11, j12, d11, d12, d22, cdq1 + g1, cdq2 + g2), rtol=1e-12, atol=1e-12)


def test_reproduce_writes_metrics_series_and_report(tmp_path, capsys):
    out = tmp_path / 'out'
    code = reproduce.main(['--out', str(out), '--scenario', 'case1_force_cancel', '--no-figures', '--jobs', '1'])
    assert code == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert METRIC_KEYS <= set(metrics['case1_force_cancel'])
    assert 150.0 <= metrics['case1_force_cancel']['peak_contact_force_n'] <= 168.0
    series = TimeSeries.load_npz(out / 'series' / 'case1_force_cancel.npz')
    assert series.t.shape == (10000,) and series.mode == 'force_cancel'
    assert (out / 'report.md').read_text().count('case1_force_cancel') >= 1
    assert 'report:' in capsys.readouterr().out


@pytest.mark.parametrize('argv, message', [
    (['--scenario', 'no_such_case'], 'unknown scenario'),
    (['--config-dir', '/nonexistent/dir'], 'does not exist'),
])
def test_reproduce_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, message):
    assert reproduce.main(['--out', str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_reproduce_malformed_yaml_is_one_line_from_the_console_script(tmp_path):
    configs = tmp_path / 'config'
    configs.mkdir()
    shutil.copy(CONFIG / 'case1_hogan.yaml', configs)
    (configs / 'broken.yaml').write_text('simulator:\n  ros__parameters: {duration_s: [1, \n')
    result = subprocess.run([sys.executable, '-m', 'fc_impedance.tools.reproduce', '--config-dir', str(configs),
                             '--out', str(tmp_path / 'out')], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert 'broken.yaml' in result.stderr and 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
