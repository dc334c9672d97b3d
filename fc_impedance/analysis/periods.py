"""Long runs, period by period: the summary that shows whether a law drifts, the targets a law left running for hours
must meet (docs/adaptive.md), the report's table and the figure against the period.

Per-period figures come from fc_impedance.analysis.metrics.period_metrics (keys period, peak_contact_force_n,
free_space_rms_error_m, max_tracking_error_m, max_abs_weight).
"""

import math
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.timeseries import TimeSeries

#: The paper's arm: every period's peak within this fraction of the first period's ...
PEAK_STEADINESS = 0.05
#: ... and of Hogan's peak for the same impedance.
PEAK_AGAINST_HOGAN = 0.15
#: Free-space RMS tracking error of every period after the first (m).
PAPER_FREE_RMS_M = 0.003
#: Largest |w| over the last ten periods against the first ten.
WEIGHT_GROWTH = 1.1
#: Other arms: every period's peak at most this multiple of Hogan's prediction for the same impedance.
PEAK_OVER_HOGAN = 1.3
#: Contact force while the reference is already out of the wall, as a fraction of Hogan's peak: above it, the law
#: pushes on after the reference has left (a spike when the tool leaves the wall).
RELEASE_FRACTION = 0.1


@dataclass(frozen=True)
class Target:
    """One target of a long run: what is measured, its value, the limit and whether it holds."""

    name: str
    value: float
    limit: str
    passed: bool

    def text(self) -> str:
        return f"{'pass' if self.passed else 'FAIL'}  {self.name}: {self.value:.4g} ({self.limit})"


def summarize(periods: list[dict]) -> dict:
    """The per-period figures in a few numbers: first, extreme and last values (SI units)."""
    peaks = np.array([entry['peak_contact_force_n'] for entry in periods])
    rms = np.array([entry['free_space_rms_error_m'] for entry in periods])
    summary = {
        'periods': len(periods),
        'peak_first_n': float(peaks[0]), 'peak_min_n': float(peaks.min()), 'peak_max_n': float(peaks.max()),
        'peak_last_n': float(peaks[-1]),
        'peak_largest_change': float(np.max(np.abs(peaks / peaks[0] - 1.0))) if peaks[0] > 0 else math.nan,
        'free_rms_first_m': float(rms[0]), 'free_rms_last_m': float(rms[-1]),
        'free_rms_max_after_first_m': float(np.nanmax(rms[1:])) if len(rms) > 1 else math.nan,
    }
    if 'max_abs_weight' in periods[0]:
        weights = [entry['max_abs_weight'] for entry in periods]
        summary['weight_first_ten'] = float(max(weights[:10]))
        summary['weight_last_ten'] = float(max(weights[-10:]))
    return summary


def release_force(series: TimeSeries) -> float:
    """Largest contact force (N) while the reference withdraws outside the wall (x_d below the wall's x and
    decreasing): a push the law makes on its own when the tool should leave the wall. (Approaching, the tool may
    touch before the reference: that is the impact, not the release.) NaN for a wall that is not a plane x = const."""
    if not np.allclose(series.wall_normal, np.eye(len(series.wall_normal))[0]) or math.isnan(series.wall_position_x):
        return math.nan
    if len(series.t) < 2:
        return 0.0
    reference = series.x_d[:, 0]
    withdrawing = (reference < series.wall_position_x) & (np.gradient(reference) < 0.0)
    return float(np.max(np.where(withdrawing, series.normal_force, 0.0)))


def paper_arm_targets(periods: list[dict], hogan_peak_n: float) -> list[Target]:
    """The paper's arm: peaks steady and near Hogan's, free-space error small after the first period, weights not
    growing."""
    summary = summarize(periods)
    first = summary['peak_first_n']
    hogan_change = max(abs(summary['peak_min_n'] / hogan_peak_n - 1), abs(summary['peak_max_n'] / hogan_peak_n - 1))
    targets = [
        Target('largest change of a period peak from the first period', summary['peak_largest_change'],
               f'<= {PEAK_STEADINESS:.0%} of {first:.2f} N', summary['peak_largest_change'] <= PEAK_STEADINESS),
        Target("largest distance of a period peak from Hogan's", hogan_change,
               f'<= {PEAK_AGAINST_HOGAN:.0%} of {hogan_peak_n:.2f} N', hogan_change <= PEAK_AGAINST_HOGAN),
        Target('largest free-space RMS error after the first period (mm)', summary['free_rms_max_after_first_m'] * 1e3,
               f'<= {PAPER_FREE_RMS_M * 1e3:g} mm', summary['free_rms_max_after_first_m'] <= PAPER_FREE_RMS_M),
    ]
    if 'weight_first_ten' in summary:
        growth = summary['weight_last_ten'] / summary['weight_first_ten']
        targets.append(Target('max |w| of the last ten periods over the first ten', growth,
                              f'<= {WEIGHT_GROWTH:g}', growth <= WEIGHT_GROWTH))
    return targets


def arm_targets(periods: list[dict], hogan_peak_n: float, last_rms_limit_m: float,
                release_force_n: float) -> list[Target]:
    """Any other arm (the Panda): bounded peaks, a small last-period free-space error, no push after the release.
    A run that diverged has no periods to judge: the caller reports that."""
    summary = summarize(periods)
    limit = PEAK_OVER_HOGAN * hogan_peak_n
    return [
        Target('largest period peak (N)', summary['peak_max_n'], f'<= {PEAK_OVER_HOGAN:g} x {hogan_peak_n:.2f} N',
               summary['peak_max_n'] <= limit),
        Target('free-space RMS error of the last period (mm)', summary['free_rms_last_m'] * 1e3,
               f'<= {last_rms_limit_m * 1e3:g} mm', summary['free_rms_last_m'] <= last_rms_limit_m),
        Target('contact force with the reference out of the wall (N)', release_force_n,
               f'<= {RELEASE_FRACTION:.0%} of {hogan_peak_n:.2f} N',
               release_force_n <= RELEASE_FRACTION * hogan_peak_n),
    ]


def format_period_table(metrics: dict) -> str:
    """Markdown rows, one per scenario that has ``periods`` ('' if none): the summary of its per-period figures."""
    names = [name for name, values in metrics.items() if isinstance(values, dict) and values.get('periods')]
    if not names:
        return ''
    header = ['scenario', 'periods', 'peak: first / min / max (N)', 'largest change', 'free RMS: first / last / '
              'max after first (mm)', 'max abs w: first ten / last ten']
    lines = ['| ' + ' | '.join(header) + ' |', '|' + ' --- |' * len(header)]
    for name in names:
        s = summarize(metrics[name]['periods'])
        weights = f"{s['weight_first_ten']:.2f} / {s['weight_last_ten']:.2f}" if 'weight_first_ten' in s else '—'
        lines.append(f"| {name} | {s['periods']} | {s['peak_first_n']:.2f} / {s['peak_min_n']:.2f} / "
                     f"{s['peak_max_n']:.2f} | {s['peak_largest_change']:.2%} | {s['free_rms_first_m'] * 1e3:.3f} / "
                     f"{s['free_rms_last_m'] * 1e3:.3f} / {s['free_rms_max_after_first_m'] * 1e3:.3f} | {weights} |")
    return '\n'.join(lines)


def draw_periods(name: str, periods: list[dict]):
    """Figure: peak contact force, free-space RMS error and max |w| against the period."""
    import matplotlib.pyplot as plt  # slow to import: only when drawing
    index = [entry['period'] for entry in periods]
    panels = [('peak_contact_force_n', 'peak contact force (N)', 1.0),
              ('free_space_rms_error_m', 'free-space RMS error (mm)', 1e3),
              ('max_tracking_error_m', 'largest tracking error (mm)', 1e3)]
    if 'max_abs_weight' in periods[0]:
        panels.append(('max_abs_weight', 'largest |w|', 1.0))
    figure, axes = plt.subplots(len(panels), 1, figsize=(8.0, 2.2 * len(panels)), sharex=True, layout='constrained')
    for ax, (key, label, scale) in zip(axes, panels, strict=True):
        ax.plot(index, [entry[key] * scale for entry in periods], marker='o', markersize=3)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('period of the reference')
    figure.suptitle(f'{name}: per period of the reference')
    return figure
