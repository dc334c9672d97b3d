"""End to end: the paper's scenarios recorded through the ROS graph (its recorder node, as fc-bringup --record runs
it: conftest's paper_runs), read back with the bag reader by fc-report, equal the offline runner within 1e-6
relative, and bad bags fail with one line."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import PAPER_SCENARIOS

from fc_impedance.tools import bringup, report, reproduce

CONFIG = Path(__file__).resolve().parents[1] / 'config'
SCENARIOS = PAPER_SCENARIOS

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def recorded(paper_runs, tmp_path_factory):
    """Bags of the three scenarios (full 10 s, lockstep) and the offline reproduction of the same three beside them."""
    root = tmp_path_factory.mktemp('demo')
    (root / 'bags').symlink_to(paper_runs['bags'], target_is_directory=True)
    named = [arg for name in SCENARIOS for arg in ('--scenario', name)]
    assert reproduce.main(['--out', str(root / 'offline'), *named, '--no-figures', '--jobs', '1']) == 0
    return root


def test_bags_hold_the_scenario_and_a_complete_bag(recorded):
    for name in SCENARIOS:
        bag = recorded / 'bags' / name
        assert (bag / 'metadata.yaml').is_file() and (bag / 'scenario.yaml').is_file()
        assert (bag / 'scenario.yaml').read_text() == (CONFIG / f'{name}.yaml').read_text()


def test_metrics_from_bags_equal_the_offline_runner(recorded, capfd):
    out = recorded / 'report'
    bags = [str(recorded / 'bags' / name) for name in SCENARIOS]
    code = report.main([*bags, '--offline', str(recorded / 'offline'), '--out', str(out), '--no-figures'])
    printed = capfd.readouterr().out
    assert code == 0, printed
    graph = json.loads((out / 'metrics.json').read_text())
    offline = json.loads((recorded / 'offline' / 'metrics.json').read_text())
    differences = graph['_comparisons']['offline_vs_graph_relative_difference']
    assert set(differences) == set(SCENARIOS)
    assert max(differences.values()) <= 1e-6
    for name in SCENARIOS:
        assert graph[name]['samples'] == offline[name]['samples'] == 10000
        assert graph[name]['peak_contact_force_n'] == pytest.approx(offline[name]['peak_contact_force_n'], rel=1e-6)
    assert 0.0 < graph['case2_adaptive']['max_abs_weight'] < 1e3
    rows = [line for line in (out / 'report.md').read_text().splitlines() if line.startswith('|')]
    assert rows and not [row for row in rows if '❌' in row]


def test_bag_errors_are_one_line(recorded, tmp_path, capsys):
    assert report.main([str(tmp_path), '--out', str(tmp_path / 'out')]) == 2
    assert 'not a bag directory' in capsys.readouterr().err
    truncated = tmp_path / 'truncated'
    shutil.copytree(recorded / 'bags' / 'case1_hogan', truncated)
    mcap = next(truncated.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    assert report.main([str(truncated), '--out', str(tmp_path / 'out2'), '--no-figures']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err


def test_a_panda_bag_on_mujoco_reads_back_as_the_offline_mujoco_run(tmp_path, capfd):
    """The 7-joint Panda recorded through the graph on MuJoCo; fc-report reads 7 joints by name, takes
    the engine from the bag's parameter file, compares it with the offline MuJoCo run (difference 0) and lists it
    in the arm table with the target impedance's prediction."""
    import yaml
    name = 'panda_wall_force_cancel'
    document = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    document['simulator']['ros__parameters']['duration_s'] = 2.6  # contact from 1.48 s, the peak at 2.44 s
    config_dir = tmp_path / 'config'
    config_dir.mkdir()
    (config_dir / f'{name}.yaml').write_text(yaml.safe_dump(document))
    bag = tmp_path / 'bags' / name
    assert bringup.main([str(config_dir / f'{name}.yaml'), '--engine', 'mujoco', '--record', str(bag)]) == 0
    assert yaml.safe_load((bag / 'scenario.yaml').read_text())['simulator']['ros__parameters']['engine'] == 'mujoco'
    assert reproduce.main(['--config-dir', str(config_dir), '--engine', 'mujoco', '--out', str(tmp_path / 'mujoco'),
                           '--no-figures', '--jobs', '1']) == 0
    assert reproduce.main(['--config-dir', str(config_dir), '--out', str(tmp_path / 'builtin'), '--no-figures',
                           '--jobs', '1']) == 0
    capfd.readouterr()
    out = tmp_path / 'report'
    code = report.main([str(bag), '--offline', str(tmp_path / 'builtin'), '--mujoco', str(tmp_path / 'mujoco'),
                        '--out', str(out), '--no-figures'])
    printed = capfd.readouterr().out
    assert code == 0, printed
    graph = json.loads((out / 'metrics.json').read_text())
    assert graph['_comparisons']['offline_vs_graph_relative_difference'] == {name: 0.0}
    assert graph[name]['joint_count'] == 7 and graph[name]['engine'] == 'mujoco'
    assert graph[name]['peak_contact_force_n'] > 10.0  # it reached the wall
    assert graph[name]['peak_contact_force_n'] == pytest.approx(graph[name]['predicted_peak_contact_force_n'],
                                                                rel=0.03)
    assert 'offline vs ROS graph (mujoco), panda_wall_force_cancel: largest relative difference 0.00e+00' in printed
    report_text = (out / 'report.md').read_text()
    assert 'ROS graph (bags):' in report_text
    assert '| panda_wall_force_cancel | force_cancel | 7 | mujoco |' in report_text
