"""Figures and report.md of a sweep's table: lines for a 1-D sweep, heatmaps for a 2-D one (one panel per base
scenario when there are several), the per-period figures when periods were asked, and the agreement of the
sampled-stability check with the simulated outcome and of the measured peak with its prediction.
"""

import json
import math
from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402 (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402

DPI = 110
#: The metrics drawn, when the table has a finite value of them: (column, label, scale factor).
METRICS = (('peak_contact_force_n', 'peak contact force (N)', 1.0),
           ('predicted_peak_contact_force_n', 'predicted peak, eq. 9/13 (N)', 1.0),
           ('peak_relative_to_prediction', 'measured / predicted - 1 (%)', 100.0),
           ('free_space_rms_error_m', 'free-space RMS error (mm)', 1e3),
           ('settling_time_s', 'settling time (s)', 1.0),
           ('max_abs_weight', 'largest |w|', 1.0))
#: Outcome classes of the stability figure: the sampled check's verdict against the run (simulated_stable: ran to
#: its end without chattering, fc_impedance.tools.sweep_case.torque_roughness).
OUTCOMES = (('both stable', '#4c9a2a'), ('both unstable', '#7b3294'),
            ('check stable, run unstable', '#d7191c'), ('check unstable, run stable', '#fdae61'),
            ('refused / not run', '#bdbdbd'))
#: Per-period figures draw one line per case up to this many cases (beyond it: the median and the range).
PERIOD_LINES = 16


def outcome_class(row) -> int:
    """Index into OUTCOMES of one row (the verdict of the sampled check against the run's outcome)."""
    if row['status'] not in ('ok', 'diverged') or row['sampled_stable'] is None or row['simulated_stable'] is None:
        return 4
    if row['sampled_stable']:
        return 0 if row['simulated_stable'] else 2
    return 3 if row['simulated_stable'] else 1


def _finite(values):
    return [v for v in values if v is not None and isinstance(v, (int, float)) and math.isfinite(v)]


def _label(value) -> str:
    """Short tick and table text: 0.15, 613, 63096, 6.31e+05."""
    if not isinstance(value, float) or not math.isfinite(value):
        return str(value)
    magnitude = abs(value)
    if 100.0 <= magnitude < 1e5:
        return f'{value:.0f}'
    return f'{value:.3g}' if magnitude == 0.0 or 1e-2 <= magnitude < 100.0 else f'{value:.2e}'


def _grid(rows, dims, column):
    """(values on the grid of the two dims, found?) for one column; NaN where no row or no value."""
    (x_name, x_values, _), (y_name, y_values, _) = dims
    grid = np.full((len(y_values), len(x_values)), np.nan)
    found = False
    for row in rows:
        try:
            i, j = y_values.index(row[y_name]), x_values.index(row[x_name])
        except (KeyError, ValueError):
            continue
        value = column(row) if callable(column) else row.get(column)
        if value is not None and isinstance(value, (int, float)) and math.isfinite(value):
            grid[i, j] = float(value)
            found = True
    return grid, found


def _axes_ticks(axes, dims):
    (x_name, x_values, _), (y_name, y_values, _) = dims
    for values, set_ticks, set_labels in ((x_values, axes.set_xticks, axes.set_xticklabels),
                                          (y_values, axes.set_yticks, axes.set_yticklabels)):
        step = max(1, math.ceil(len(values) / 6))
        ticks = list(range(0, len(values), step))
        set_ticks(ticks)
        set_labels([_label(values[k]) for k in ticks], fontsize=7)
    axes.set_xlabel(x_name, fontsize=8)
    axes.set_ylabel(y_name, fontsize=8)


def _panels(groups, dims, draw, title, path: Path, legend=None):
    """One heatmap panel per group (a base scenario) with ``draw(axes, rows)``; saved to ``path``.
    ``legend``: [(label, colour)] drawn under the panels."""
    figure, axes_list = plt.subplots(1, len(groups), figsize=(4.6 * len(groups) + 0.8, 4.2 + (0.5 if legend else 0)),
                                     dpi=DPI, squeeze=False)
    for axes, (name, rows) in zip(axes_list[0], groups.items(), strict=True):
        image = draw(axes, rows)
        _axes_ticks(axes, dims)
        axes.set_title(name, fontsize=9)
        if image is not None:
            figure.colorbar(image, ax=axes, shrink=0.85)
    figure.suptitle(title, fontsize=10)
    if legend:
        figure.legend([plt.Rectangle((0, 0), 1, 1, color=color) for _, color in legend],
                      [label for label, _ in legend], loc='lower center', ncol=3, fontsize=7, frameon=False)
        figure.tight_layout(rect=(0, 0.1, 1, 1))
    else:
        figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path


def heatmaps(groups, dims, out: Path) -> list:
    paths = []
    for column, label, factor in METRICS:
        if not any(_grid(rows, dims, column)[1] for rows in groups.values()):
            continue

        def draw(axes, rows, column=column, factor=factor):
            grid, _ = _grid(rows, dims, column)
            return axes.imshow(grid * factor, origin='lower', aspect='auto', cmap='viridis',
                               interpolation='nearest')
        paths.append(_panels(groups, dims, draw, f'{label}; blank: not run or no value', out / f'{column}.png'))
    if any(row['sampled_stable'] is not None for rows in groups.values() for row in rows):
        colors = ListedColormap([color for _, color in OUTCOMES])
        norm = BoundaryNorm(np.arange(len(OUTCOMES) + 1) - 0.5, len(OUTCOMES))

        def draw(axes, rows):
            grid, _ = _grid(rows, dims, outcome_class)
            axes.imshow(grid, origin='lower', aspect='auto', cmap=colors, norm=norm, interpolation='nearest')
            return None
        paths.append(_panels(groups, dims, draw, 'sampled-stability verdict against the simulated outcome',
                             out / 'stability_outcome.png', legend=OUTCOMES))
    return paths


def lines(groups, dim, out: Path) -> list:
    name, values, scale = dim
    paths = []
    numeric = scale != 'category'
    for column, label, factor in METRICS:
        series = {group: [(row[name], row[column] * factor) for row in rows if row.get(column) is not None and
                          math.isfinite(row[column]) and row.get(name) in values] for group, rows in groups.items()}
        if not any(series.values()):
            continue
        figure, axes = plt.subplots(figsize=(6.4, 4.0), dpi=DPI)
        for group, points in series.items():
            points.sort(key=lambda point: values.index(point[0]))
            xs = [p[0] if numeric else values.index(p[0]) for p in points]
            axes.plot(xs, [p[1] for p in points], 'o-', markersize=3, label=group)
        if numeric and scale == 'log':
            axes.set_xscale('log')
        if not numeric:
            axes.set_xticks(range(len(values)))
            axes.set_xticklabels([_label(v) for v in values])
        axes.set_xlabel(name)
        axes.set_ylabel(label)
        axes.grid(True, alpha=0.3)
        if len(groups) > 1:
            axes.legend(fontsize=8)
        paths.append(_save(figure, out / f'{column}.png'))
    return paths


LINE_STYLES = ('-', '--', ':', '-.')


def _curve_style(row, dims) -> dict:
    """A case's line: colour from its value of the first swept dimension, dash from the second."""
    if not dims:
        return {}
    style = {}
    name, values, _ = dims[0]
    if row.get(name) in values:
        style['color'] = plt.get_cmap('viridis')(values.index(row[name]) / max(1, len(values) - 1))
    if len(dims) > 1 and row.get(dims[1][0]) in dims[1][1]:
        style['linestyle'] = LINE_STYLES[dims[1][1].index(row[dims[1][0]]) % len(LINE_STYLES)]
    return style


def period_figures(groups, periods: int, dims, names, out: Path) -> list:
    """Per-period peak force, free-space RMS and largest |w| against the period number, one panel per base
    scenario: a line per case, or the range and the median when a panel would hold more than PERIOD_LINES."""
    paths = []
    for key, label, factor in (('peak_contact_force_n', 'peak contact force (N)', 1.0),
                               ('free_space_rms_error_m', 'free-space RMS error (mm)', 1e3),
                               ('max_abs_weight', 'largest |w| in the period', 1.0)):
        columns = [f'period_{k}.{key}' for k in range(1, periods + 1)]
        panels = {}
        for scenario, rows in groups.items():
            curves = [(row, [row.get(c) for c in columns]) for row in rows if row['status'] == 'ok']
            curves = [(row, [np.nan if v is None else v * factor for v in values]) for row, values in curves]
            if any(_finite(values) for _, values in curves):
                panels[scenario] = curves
        if not panels:
            continue
        figure, axes_row = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.0), dpi=DPI, sharey=True,
                                        squeeze=False)
        k = np.arange(1, periods + 1)
        for axes, (scenario, curves) in zip(axes_row[0], panels.items(), strict=True):
            if len(curves) <= PERIOD_LINES:
                for row, values in curves:
                    style = {'linestyle': '-', **_curve_style(row, dims)}
                    axes.plot(k, values, marker='o', markersize=3, linewidth=1.2, **style,
                              label=', '.join(f'{n.rsplit(".", 1)[-1]}={_label(row.get(n))}' for n in names))
                axes.legend(fontsize=6, ncol=2)
            else:
                stack = np.array([values for _, values in curves], dtype=float)
                axes.fill_between(k, np.nanmin(stack, axis=0), np.nanmax(stack, axis=0), alpha=0.3, label='range')
                axes.plot(k, np.nanmedian(stack, axis=0), 'o-', markersize=3, label=f'median of {len(curves)} cases')
                axes.legend(fontsize=8)
            if len(panels) > 1:
                axes.set_title(scenario, fontsize=9)
            axes.set_xlabel('period of the reference')
            axes.grid(True, alpha=0.3)
        axes_row[0][0].set_ylabel(label)
        paths.append(_save(figure, out / f'periods_{key}.png'))
    return paths


def _save(figure, path: Path) -> Path:
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path


def stability_agreement(rows, dims) -> dict | None:
    """Counts of the sampled verdict against the run, over every case run and over those away from the boundary
    (a grid cell whose four neighbours share its verdict), for 2-D grids; None if the check was not run."""
    judged = [row for row in rows if row['sampled_stable'] is not None and row['status'] in ('ok', 'diverged')]
    if not judged:
        return None
    result = {'all': Counter(OUTCOMES[outcome_class(row)][0] for row in judged)}
    if len(dims) == 2:
        (x_name, x_values, _), (y_name, y_values, _) = dims
        verdicts = {(row[x_name], row[y_name], row['scenario']): row['sampled_stable'] for row in rows
                    if row['sampled_stable'] is not None}
        interior = []
        for row in judged:
            i, j = x_values.index(row[x_name]), y_values.index(row[y_name])
            neighbours = [(x_values[a], y_values[b], row['scenario']) for a, b in
                          ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                          if 0 <= a < len(x_values) and 0 <= b < len(y_values)]
            if all(verdicts.get(key, row['sampled_stable']) == row['sampled_stable'] for key in neighbours):
                interior.append(row)
        result['away from the boundary'] = Counter(OUTCOMES[outcome_class(row)][0] for row in interior)
    return result


def write_sweep_report(spec, table, out: Path) -> Path:
    """figures/*.png and report.md in ``out`` from the sweep's table; returns the report's path."""
    out = Path(out)
    figures = out / 'figures'
    figures.mkdir(parents=True, exist_ok=True)
    rows = table.to_pylist()
    dims = [dim for dim in spec.dimensions if dim[0] != 'scenario']
    groups = {}
    for row in rows:
        groups.setdefault(row['scenario'], []).append(row)
    paths = []
    if rows and len(dims) == 2:
        paths += heatmaps(groups, dims, figures)
    elif rows and len(dims) == 1:
        paths += lines(groups, dims[0], figures)
    if rows and spec.periods and spec.periods > 1:
        paths += period_figures(groups, spec.periods, dims, [d[0] for d in dims] or spec.varied_names, figures)
    counts = Counter(row['status'] for row in rows)
    text = [f'# Sweep {spec.name}', '']
    if spec.description:
        text += [spec.description, '']
    text += [f'- SPEC: `{spec.path.name}`; base scenario(s): ' + ', '.join(f'`{p.stem}`' for p in spec.scenario_paths),
             f'- cases: {len(spec.cases)}; rows: {len(rows)} (' + ', '.join(f'{s} {n}' for s, n in counts.items())
             + ')',
             '- code version: ' + ', '.join(sorted({f'`{row["code_version"]}`' for row in rows})),
             f'- runtime per case: median {np.median([r["runtime_s"] for r in rows]):.2f} s, total '
             f'{sum(r["runtime_s"] for r in rows):.1f} s of worker time' if rows else '- no rows',
             '- swept: ' + ('; '.join(f'{name} ({len(values)} values, {_label(values[0])} .. {_label(values[-1])})'
                                     for name, values, _ in spec.dimensions) or 'nothing (one case per scenario)'),
             '']
    agreement = stability_agreement(rows, dims)
    if agreement:
        text += ['## Sampled-stability check against the simulated outcome', '',
                 '| cases | ' + ' | '.join(name for name, _ in OUTCOMES[:4]) + ' |',
                 '|---|' + '---|' * 4]
        for subset, counter in agreement.items():
            text.append(f'| {subset} ({sum(counter.values())}) | ' + ' | '.join(str(counter[name]) for name, _ in
                                                                               OUTCOMES[:4]) + ' |')
        text.append('')
    compared = [row for row in rows if row['status'] == 'ok' and row.get('peak_relative_to_prediction') is not None
                and row['peak_contact_force_n'] > 0.0]
    if compared:
        worst = max(compared, key=lambda row: abs(row['peak_relative_to_prediction']))
        text += ['## Measured peak against the prediction (eq. 9 / 13)', '',
                 f'{len(compared)} case(s) in contact; largest |measured / predicted - 1| = '
                 f"{100 * abs(worst['peak_relative_to_prediction']):.2f} % (case {worst['case_index']}: "
                 f"{worst['peak_contact_force_n']:.2f} N measured, {worst['predicted_peak_contact_force_n']:.2f} N "
                 'predicted)', '']
    if paths:
        text += ['## Figures', ''] + [f'![{path.stem}](figures/{path.name})' for path in paths] + ['']
    elif len(dims) > 2:
        text += [f'{len(dims)} swept dimensions: no figure (the table has every case).', '']
    if len(rows) <= 60:
        text += ['## Cases', ''] + _case_table(rows, spec) + ['']
    report = out / 'report.md'
    report.write_text('\n'.join(text))
    return report


def _case_table(rows, spec) -> list:
    names = spec.varied_names
    shown = [c for c, _, _ in METRICS if any(row.get(c) is not None for row in rows)]
    lines_ = ['| case | ' + ' | '.join(names) + ' | status | ' + ' | '.join(shown) + ' |',
              '|---|' + '---|' * (len(names) + 1 + len(shown))]
    for row in rows:
        values = [_label(json.loads(row[n]) if isinstance(row.get(n), str) and row[n][:1] == '[' else row.get(n))
                  for n in names]
        metrics = ['' if row.get(c) is None else f'{row[c]:.4g}' for c in shown]
        lines_.append(f"| {row['case_index']} | " + ' | '.join(values) + f" | {row['status']} | "
                      + ' | '.join(metrics) + ' |')
    return lines_
