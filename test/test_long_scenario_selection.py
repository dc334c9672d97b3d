"""fc-reproduce's default set leaves the long runs out; named or with --long they run."""

from fc_impedance.tools.cli import scenario_files
from fc_impedance.tools.reproduce import parse_args


def test_the_long_runs_are_left_out_unless_asked_for(tmp_path):
    for stem in ('case1_hogan', 'case2_adaptive', 'case2_adaptive_long'):
        (tmp_path / f'{stem}.yaml').write_text('{}\n')
    assert [path.stem for path in scenario_files(tmp_path)] == ['case1_hogan', 'case2_adaptive']
    assert [path.stem for path in scenario_files(tmp_path, long_runs=True)] == \
        ['case1_hogan', 'case2_adaptive', 'case2_adaptive_long']
    assert [path.stem for path in scenario_files(tmp_path, ['case2_adaptive_long'])] == ['case2_adaptive_long']
    assert parse_args(['--long']).long and not parse_args([]).long
