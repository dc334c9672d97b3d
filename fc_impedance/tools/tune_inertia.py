"""fc-tune-inertia: the force-cancel contact force as a function of the target inertia M, predicted and simulated.

For each M (M = m I) it prints the quasi-static prediction (fc_impedance.analysis.inertia_tuning: the refined value
and the closed form K k_w delta / (K + M A_xx k_w)), the peak of an offline run of the scenario with that M, their
relative difference, and Hogan's law for reference; it writes DIR/inertia_tuning.png and DIR/inertia_tuning.json.
Values the sampled-stability check refuses at the scenario's control rate are marked and not run.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from fc_impedance.analysis.inertia_tuning import (
    force_cancel_quasi_static_force,
    measured_peak_force,
    predict_for_scenario,
)
from fc_impedance.tools.cli import UsageError, default_config_dir, exits_cleanly, scenario_files
from fc_sim.core.scenario import load_scenario

DEFAULT_INERTIAS = (0.05, 0.1, 0.15, 0.2, 0.3)
#: Defaults for the 7-joint Panda scenarios (apparent mass along the wall normal about 1 kg).
DEFAULT_ARM_INERTIAS = (0.25, 0.5, 1.0, 2.0)


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line (through exits_cleanly), exit 2."""

    def error(self, message):
        raise UsageError(message)


def parse_args(argv):
    parser = _Parser(prog='fc-tune-inertia', description=__doc__.splitlines()[0])
    parser.add_argument('--inertia', type=float, nargs='+', default=None, metavar='M',
                        help='target inertias to tabulate, kg (M = m I on the translations); default: '
                             f'{list(DEFAULT_INERTIAS)} for the paper\'s arm, {list(DEFAULT_ARM_INERTIAS)} for a URDF '
                             'arm')
    parser.add_argument('--out', type=Path, default=Path('runs/tune_inertia'), help='output directory (created)')
    parser.add_argument('--scenario', default='case1_force_cancel', metavar='NAME',
                        help='scenario file stem in the config directory (run as force-cancel and as Hogan)')
    parser.add_argument('--config-dir', type=Path, default=None, help='scenario directory (default: config/)')
    args = parser.parse_args(argv)
    bad = [value for value in args.inertia or () if not (math.isfinite(value) and value > 0.0)]
    if bad:
        raise UsageError(f'--inertia values must be positive numbers (kg), got {bad}')
    return args


def tabulate(scenario, inertias) -> list:
    """One row per M: predictions and measured peaks (force-cancel and Hogan) as a JSON-ready dict."""
    rows = []
    for m_value in inertias:
        prediction = predict_for_scenario(scenario, m_value)
        force_cancel = measured_peak_force(m_value, scenario, mode='force_cancel')
        hogan = measured_peak_force(m_value, scenario, mode='hogan')
        rows.append({
            'inertia_kg': m_value,
            'predicted_n': prediction.force_n,
            'closed_form_n': prediction.closed_form_n,
            'measured_n': force_cancel.force_n,
            'relative_difference': prediction.force_n / force_cancel.force_n - 1.0,
            'hogan_predicted_n': prediction.hogan_n,
            'hogan_measured_n': hogan.force_n,
            'hogan_relative_difference': prediction.hogan_n / hogan.force_n - 1.0,
            'hogan_closed_form_n': prediction.hogan_closed_form_n,
            'skipped': force_cancel.skipped or hogan.skipped,
            'apparent_mass_kg': prediction.apparent_mass_kg,
            'depth_m': prediction.depth_m,
        })
    return rows


def _number(value, fmt, suffix=''):
    return '—' if not math.isfinite(value) else format(value, fmt) + suffix


def _json_ready(value):
    """NaN (a skipped run) as null: JSON has no NaN."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def format_table(rows) -> str:
    header = (f"{'M (kg)':>8} {'predicted N':>12} {'closed form':>12} {'measured N':>11} {'diff':>8}   "
              f"{'Hogan pred':>10} {'Hogan meas':>10} {'diff':>8}")
    lines = [header, '-' * len(header)]
    for row in rows:
        line = (f"{row['inertia_kg']:8.4g} {row['predicted_n']:12.2f} {row['closed_form_n']:12.2f} "
                f"{_number(row['measured_n'], '.2f'):>11} {_number(100 * row['relative_difference'], '+.3f', '%'):>8}"
                f"   {row['hogan_predicted_n']:10.2f} {_number(row['hogan_measured_n'], '.2f'):>10} "
                f"{_number(100 * row['hogan_relative_difference'], '+.3f', '%'):>8}")
        if row['skipped']:
            line += f"   not run: {row['skipped']}"
        lines.append(line)
    return '\n'.join(lines)


def write_plot(rows, scenario, path: Path) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    inertias = np.array([row['inertia_kg'] for row in rows])
    reference = predict_for_scenario(scenario, float(inertias[0]))
    stiffness_x = scenario.controller['impedance.stiffness'][0]
    grid = np.geomspace(inertias.min() * 0.8, inertias.max() * 1.25, 200)
    curve = force_cancel_quasi_static_force(grid, stiffness_x, scenario.wall().stiffness, reference.depth_m,
                                            1.0 / reference.apparent_mass_kg)
    figure, axes = plt.subplots(figsize=(7.0, 4.5), dpi=110)
    axes.plot(grid, curve, color='C0', linewidth=1.4, label=r'closed form $K k_w \delta / (K + M A_{xx} k_w)$')
    axes.plot(inertias, [row['predicted_n'] for row in rows], 'o', mfc='none', color='C0', markersize=8,
              label='refined quasi-static prediction')
    measured = [(row['inertia_kg'], row['measured_n']) for row in rows if not row['skipped']]
    if measured:
        axes.plot(*zip(*measured, strict=True), 'x', color='k', markersize=8, mew=1.8,
                  label='simulated peak (offline runner)')
    for row in rows:
        if row['skipped']:
            axes.annotate('unstable\nat this rate', (row['inertia_kg'], row['predicted_n']), textcoords='offset points',
                          xytext=(8, -4), fontsize=8, color='0.4')
    axes.axhline(reference.hogan_n, color='C3', linestyle='--', linewidth=1.2, label="Hogan's law, eq. (9)")
    axes.axvline(reference.apparent_mass_kg, color='0.5', linestyle=':', linewidth=1.0,
                 label=f'apparent mass $m_x$ = {reference.apparent_mass_kg:.3f} kg')
    axes.set_xscale('log')
    plain = FuncFormatter(lambda value, _: f'{value:g}')
    axes.xaxis.set_major_formatter(plain)
    axes.xaxis.set_minor_formatter(plain)
    axes.tick_params(axis='x', which='minor', labelsize=7)
    axes.set_xlabel('target inertia M (kg)')
    axes.set_ylabel('peak contact force (N)')
    axes.set_title(f'{scenario.name}: force-cancel contact force vs M (depth {1000 * reference.depth_m:.0f} mm)')
    axes.grid(True, which='both', alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return path


@exits_cleanly
def main(argv=None) -> int:
    args = parse_args(argv)
    (path,) = scenario_files(args.config_dir or default_config_dir(), [args.scenario])
    scenario = load_scenario(path, check_stability=False)
    inertias = args.inertia or (DEFAULT_ARM_INERTIAS if scenario.uses_urdf else DEFAULT_INERTIAS)
    rows = tabulate(scenario, inertias)
    first = rows[0]
    print(f"fc-tune-inertia: {scenario.name} ({path}); K_x = {scenario.controller['impedance.stiffness'][0]:g} N/m, "
          f"k_w = {scenario.wall().stiffness:g} N/m, depth {first['depth_m']:.4f} m, apparent mass "
          f"m_x = {first['apparent_mass_kg']:.4f} kg (force-cancel > Hogan iff M < m_x); Hogan's closed form "
          f"K k_w delta / (K + k_w) = {first['hogan_closed_form_n']:.2f} N")
    print(format_table(rows))
    args.out.mkdir(parents=True, exist_ok=True)
    document = {'scenario': scenario.name,
                'rows': [{key: _json_ready(value) for key, value in row.items()} for row in rows]}
    (args.out / 'inertia_tuning.json').write_text(json.dumps(document, indent=2, allow_nan=False) + '\n')
    plot = write_plot(rows, scenario, args.out / 'inertia_tuning.png')
    print(f'plot: {plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
