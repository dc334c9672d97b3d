"""The command-line tools: exit codes, one-line errors, and the files they promise."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fc_impedance.core.timeseries import TimeSeries
from fc_impedance.tools import reproduce

CONFIG = Path(__file__).resolve().parents[1] / 'config'
METRIC_KEYS = {'peak_contact_force_n', 'contact_duration_s', 'tracking_error_at_0p1s_m', 'free_space_rms_error_m',
               'max_abs_torque_nm'}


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
