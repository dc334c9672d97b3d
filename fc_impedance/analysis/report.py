"""The Markdown report: the paper's claims beside the measured values, the metrics, our readings, the figures.

The verdict logic lives in ``CLAIMS`` (one record per claim of the paper's section 5) so that the report, the
command-line summary (``format_claims_table``) and the tests judge a run the same way.

``metrics`` is what ``compute_metrics`` gives per scenario (scenario name -> dict), e.g. the content of
metrics.json. ``extra`` may carry:
- ``free_space_torque_agreement``: float, or {column title: float} (metrics.free_space_torque_agreement of the two
  Case 1 runs). A plain float belongs to the first measured column.
- ``choices``: list of strings replacing the default "Readings of the paper we had to choose".
- ``title`` and ``description``: replace the generated heading and first paragraph.
"""

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from fc_impedance.analysis.periods import format_period_table

HOGAN = 'case1_hogan'
FORCE_CANCEL = 'case1_force_cancel'
ADAPTIVE = 'case2_adaptive'

PASS = '✅'
FAIL = '❌'
MISSING = '—'

#: Either an inclusive (low, high) range or a predicate on the measured value.
Check = tuple[float, float] | Callable[[float], bool]
#: How a claim reads its value: (metrics of one source, extra of that source) -> value, or None if not available.
Measure = Callable[[dict, dict], float | None]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper with the range we accept for it.

    The measured value is ``metrics[scenario][key]`` unless ``measure`` says otherwise; it is shown multiplied by
    ``scale`` with ``unit``.
    """

    key: str
    scenario: str | None
    description: str
    paper: str
    accepted: str
    check: Check
    unit: str = ''
    scale: float = 1.0
    digits: str = '.1f'
    measure: Measure | None = None

    def value(self, metrics: dict, extra: dict | None = None) -> float | None:
        """The measured value in SI units (before ``scale``), or None when the source does not have it."""
        if self.measure is not None:
            return self.measure(metrics, extra or {})
        entry = metrics.get(self.scenario, {}).get(self.key) if self.scenario is not None else None
        return None if entry is None else float(entry)

    def passes(self, value: float | None) -> bool | None:
        """True / False, or None when there is no value to judge."""
        if value is None:
            return None
        if math.isnan(value):
            return False
        if callable(self.check):
            return bool(self.check(value))
        low, high = self.check
        return low <= value <= high

    def text(self, value: float | None) -> str:
        if value is None:
            return MISSING
        if math.isnan(value):
            return 'nan'
        shown = format(value * self.scale, self.digits)
        return f'{shown} {self.unit}'.strip()


def _max_over_runs(key: str) -> Measure:
    def measure(metrics: dict, _extra: dict) -> float | None:
        values = [float(m[key]) for m in metrics.values() if isinstance(m, dict) and m.get(key) is not None]
        return max(values) if values else None
    return measure


def _from_extra(key: str) -> Measure:
    def measure(_metrics: dict, extra: dict) -> float | None:
        value = extra.get(key)
        return None if value is None else float(value)
    return measure


def _case2_peak_vs_hogan(metrics: dict, _extra: dict) -> float | None:
    try:
        adaptive = float(metrics[ADAPTIVE]['peak_contact_force_n'])
        hogan = float(metrics[HOGAN]['peak_contact_force_n'])
    except KeyError:
        return None
    return adaptive / hogan - 1.0 if hogan > 0.0 else float('nan')


def _weights_bounded(value: float) -> bool:
    return math.isfinite(value) and value < 1e3


_LAW_NAMES = {HOGAN: 'Case 1, Hogan', FORCE_CANCEL: 'Case 1, force-cancel', ADAPTIVE: 'Case 2, adaptive'}


def _transient_claims(scenario: str) -> list[Claim]:
    paper = 'transient within 0.1 s' if scenario == ADAPTIVE else 'transients end in about 0.1 s'
    return [
        Claim('tracking_error_at_0p1s_m', scenario, f'{_LAW_NAMES[scenario]}: tracking error at t = 0.1 s',
              paper, '< 5 mm', (0.0, 0.005), 'mm', 1e3, '.2f'),
        Claim('settling_time_s', scenario, f'{_LAW_NAMES[scenario]}: settling time (error stays below 5 mm)',
              'about 0.1 s', '≤ 0.15 s', (0.0, 0.15), 's', 1.0, '.3f'),
    ]


#: (claim, measured value, verdict): the verdict is None when the value is not available.
Verdict = tuple[Claim, float | None, bool | None]

#: The paper's section 5 claims, in the order the report lists them.
CLAIMS: list[Claim] = [
    Claim('peak_contact_force_n', HOGAN, 'Case 1, Hogan: peak contact force', 'about 140 N', '135–148 N',
          (135.0, 148.0), 'N'),
    Claim('peak_contact_force_n', FORCE_CANCEL, 'Case 1, force-cancel: peak contact force', 'about 160 N',
          '150–168 N', (150.0, 168.0), 'N'),
    Claim('peak_tangential_force_n', None, 'tangential force on the smooth wall (largest over all runs)', 'zero',
          '≤ 1e-6 N', (0.0, 1e-6), 'N', 1.0, '.3g', _max_over_runs('peak_tangential_force_n')),
    *_transient_claims(HOGAN),
    *_transient_claims(FORCE_CANCEL),
    Claim('free_space_torque_agreement', None,
          'Case 1: free-space torques, Hogan vs force-cancel (largest relative difference)', 'identical',
          '< 1e-9', (0.0, 1e-9), '', 1.0, '.2e', _from_extra('free_space_torque_agreement')),
    Claim('peak_contact_force_vs_hogan', None, 'Case 2: peak contact force relative to Case 1 Hogan',
          'the same as in Case 1', 'within ±15 %', (-0.15, 0.15), '%', 100.0, '+.1f', _case2_peak_vs_hogan),
    *_transient_claims(ADAPTIVE),
    Claim('free_space_rms_error_m', ADAPTIVE, 'Case 2: free-space RMS tracking error after 0.2 s',
          'free-space tracking converges (Figs. 6, 7)', '< 5 mm', (0.0, 0.005), 'mm', 1e3, '.2f'),
    Claim('max_abs_weight', ADAPTIVE, 'Case 2: weights bounded (largest |w| over the run)',
          'all estimates bounded (Fig. 10)', 'finite, < 1000', _weights_bounded, '', 1.0, '.1f'),
]

#: What we had to decide where the paper is silent or ambiguous (overridden by extra['choices']).
DEFAULT_CHOICES = [
    'Fourier basis constant term 0.1, so that ĥ(0) = [-3, 5] agrees with the first entries of ŵ(0), [-30, 50].',
    'Basis period = the reference period, 10 s.',
    'Basis order [c, cos ωt, sin ωt, cos 2ωt, sin 2ωt, …] (21 terms: the constant and 10 harmonics).',
    'The sign of eq. (17): +B_e W̃ᵀz, as eq. (15) gives (the paper prints −B_e(ĥ − h)); the update law (19) is '
    'what that sign gives.',
    'Γ = 0.1 I (21×21) per axis: W is 21×2, one column per Cartesian axis.',
    'Euler integration of the update law at the control rate.',
    'Zero-order-hold torque at 1 kHz, the plant integrated with RK4 substeps between control samples.',
    "The wall force sampled at the control instant for Hogan's force feedback.",
    'The circle x_d = c + r [sin ωt, −cos ωt] (c = (0.8, 1.0) m, r = 0.2 m, ω = 2π/10 rad/s), starting at the '
    'bottom, (0.8, 0.8) m.',
]

_CAPTIONS = {
    'fig02_case1_cartesian': "Paper Fig. 2 — Case 1, path in Cartesian space: reference (dash-dot), force-cancel "
                             "(solid), Hogan (dashed), the wall hatched.",
    'fig03_case1_joints': 'Paper Fig. 3 — Case 1, joint angles (q_d: inverse kinematics of x_d) and the Cartesian '
                          'tracking error with the start-up transient.',
    'fig04_case1_torques': 'Paper Fig. 4 — Case 1, control efforts (joint torques) of both laws.',
    'fig05_case1_contact_force': 'Paper Fig. 5 — Case 1, contact forces on the wall (normal and tangential).',
    'fig06_case2_cartesian': 'Paper Fig. 6 — Case 2, path in Cartesian space under the adaptive law.',
    'fig07_case2_joints': 'Paper Fig. 7 — Case 2, joint angles (q_d: inverse kinematics of x_d) and the Cartesian '
                          'tracking error.',
    'fig08_case2_torques': 'Paper Fig. 8 — Case 2, control efforts.',
    'fig09_case2_contact_force': "Paper Fig. 9 — Case 2, contact force (Case 1 Hogan's as a thin reference).",
    'fig10_case2_approximation': 'Paper Fig. 10 — Case 2, function approximation: ĥ(t) and the weights.',
    'fig_overview': 'Overview (no paper counterpart): paths, contact forces, tracking errors and joint 1 torque of '
                    'all runs.',
}

#: Units of the compute_metrics keys; other keys fall back on their suffix.
_UNITS = {
    'mode': '', 'samples': '', 'max_abs_torque_nm': 'N m', 'max_abs_weight': 'N',
}
_SUFFIX_UNITS = (('_nm', 'N m'), ('_n', 'N'), ('_s', 's'), ('_m', 'm'), ('_hz', 'Hz'), ('_rad', 'rad'))
_KEY_ORDER = (
    'mode', 'samples', 'duration_s', 'peak_contact_force_n', 'peak_tangential_force_n', 'contact_duration_s',
    'first_contact_s', 'tracking_error_at_0p1s_m', 'settling_time_s', 'free_space_rms_error_m',
    'max_contact_deviation_m', 'max_abs_torque_nm', 'max_abs_weight', 'max_orientation_error_rad',
)


def evaluate_claims(metrics: dict[str, dict], extra: dict | None = None) -> list[Verdict]:
    """(claim, measured value, verdict) for every claim; verdict None when the value is not available."""
    results = []
    for claim in CLAIMS:
        value = claim.value(metrics, extra)
        results.append((claim, value, claim.passes(value)))
    return results


def format_claims_table(metrics: dict[str, dict], extra: dict | None = None,
                        columns: dict[str, dict[str, dict]] | None = None) -> str:
    """The table "The paper's claims beside the measured values" as Markdown, one measured column per source."""
    sources = _sources(metrics, extra, columns)
    header = ['claim', 'paper', 'accepted']
    for title, _, _ in sources:
        header += [title, 'verdict']
    lines = [_row(header), _row(['---'] * len(header))]
    for claim in CLAIMS:
        cells = [claim.description, claim.paper, claim.accepted]
        for _, source_metrics, source_extra in sources:
            value = claim.value(source_metrics, source_extra)
            verdict = claim.passes(value)
            cells += [claim.text(value), MISSING if verdict is None else (PASS if verdict else FAIL)]
        lines.append(_row(cells))
    return '\n'.join(lines)


def write_report(metrics: dict[str, dict], out_path: Path, figures: list[Path], extra: dict | None = None,
                 columns: dict[str, dict[str, dict]] | None = None) -> Path:
    """Write the Markdown report to ``out_path``; figure links are made relative to its folder."""
    out_path = Path(out_path)
    extra = extra or {}
    sources = _sources(metrics, extra, columns)
    parts = [f"# {extra.get('title', 'Force-sensorless impedance control: reproduction of section 5')}", '',
             extra.get('description') or _description(metrics, columns), '',
             "## The paper's claims beside the measured values", '',
             format_claims_table(metrics, extra, columns), '',
             f'{PASS} inside the accepted range, {FAIL} outside it, {MISSING} not measured in this source.', '',
             '## Metrics per scenario', '']
    for title, source_metrics, _ in sources:
        if len(sources) > 1:
            parts += [f'### {title}', '']
        parts += [_metrics_table(source_metrics), '']
    period_rows = format_period_table(metrics)
    if period_rows:
        parts += ['## Long runs, period by period', '',
                  'The adaptive law left running (docs/adaptive.md): the figures of each period of the reference, '
                  'summarized (metrics.json holds every period).', '', period_rows, '']
    arm_rows = _arm_table(metrics)
    if arm_rows and extra.get('arm_title'):
        arm_rows = f"{extra['arm_title']}:\n\n" + arm_rows
    for title, arm_metrics in (extra.get('arm_sources') or {}).items():
        rows = _arm_table(arm_metrics)
        if rows:
            arm_rows = (arm_rows + '\n\n' if arm_rows else '') + f'{title}:\n\n' + rows
    if arm_rows:
        parts += ['## Other arms: the target impedance against the measured contact force', '',
                  'Hogan and force-cancel in task space (operational-space form, docs/task_space.md); predicted: '
                  "the target impedance's own closed loop against the wall (eq. 9 / eq. 13 with Λ), required "
                  'within 3 %.', '', arm_rows, '']
    parts += ['## Readings of the paper we had to choose', '']
    parts += [f'- {choice}' for choice in extra.get('choices') or DEFAULT_CHOICES]
    parts.append('')
    if figures:
        parts += ['## Figures', '']
        for figure in figures:
            link = Path(os.path.relpath(Path(figure), out_path.parent)).as_posix()
            caption = _CAPTIONS.get(Path(figure).stem, Path(figure).stem)
            parts += [f'![{caption}]({link})', '', f'*{caption}*', '']
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text('\n'.join(parts), encoding='utf-8')
    return out_path


# ---------------------------------------------------------------------------------------------------------- helpers

def _sources(metrics: dict, extra: dict | None, columns: dict | None) -> list[tuple[str, dict, dict]]:
    """(column title, metrics, extra of that column) per measured column."""
    extra = extra or {}
    named = columns if columns else {'measured': metrics}
    sources = []
    for index, (title, source_metrics) in enumerate(named.items()):
        source_extra = dict(extra)
        agreement = extra.get('free_space_torque_agreement')
        if isinstance(agreement, dict):
            source_extra['free_space_torque_agreement'] = agreement.get(title)
        elif index > 0:
            source_extra.pop('free_space_torque_agreement', None)
        sources.append((title, source_metrics, source_extra))
    return sources


def _description(metrics: dict, columns: dict | None) -> str:
    runs = []
    for name, entry in metrics.items():
        if not isinstance(entry, dict):
            continue
        details = [f"mode {entry['mode']}" if 'mode' in entry else '',
                   f"{entry['duration_s']:g} s" if 'duration_s' in entry else '',
                   f"{entry['samples']} samples" if 'samples' in entry else '']
        runs.append(f"`{name}` ({', '.join(d for d in details if d)})")
    text = ('Closed-loop simulations of section 5 of Huang, Lee & Du: a two-link arm in the vertical plane tracks a '
            'circle of radius 0.2 m in 10 s that cuts 5 cm into a stiff (5e4 N/m), smooth wall at x = 0.95 m, under '
            "Hogan's impedance controller (eq. 10) and the force-cancel controller (eq. 12) with the model known "
            '(Case 1), and under the adaptive controller (eqs. 14, 19) without the model (Case 2). Target impedance '
            f"M = 0.15 I, B = 100 I, K = 3000 I. Runs: {'; '.join(runs) if runs else 'none'}.")
    if columns:
        text += f" Measured columns: {', '.join(columns)}."
    return text


def _metrics_table(metrics: dict) -> str:
    names = [name for name, entry in metrics.items() if isinstance(entry, dict)]
    keys = [key for key in _KEY_ORDER if any(key in metrics[n] for n in names)]
    keys += sorted({key for n in names for key in metrics[n]} - set(keys) - {'periods'})  # their own table
    lines = [_row(['metric', 'unit', *names]), _row(['---'] * (len(names) + 2))]
    for key in keys:
        lines.append(_row([key, _unit(key), *(_format_value(metrics[n].get(key)) for n in names)]))
    return '\n'.join(lines)


def _unit(key: str) -> str:
    if key in _UNITS:
        return _UNITS[key]
    for suffix, unit in _SUFFIX_UNITS:
        if key.endswith(suffix):
            return unit
    return ''


def _format_value(value) -> str:
    if value is None:
        return MISSING
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return MISSING if math.isnan(value) else f'{value:.4g}'
    if isinstance(value, Sequence):
        return ', '.join(_format_value(v) for v in value)
    return str(value)


def _row(cells: Sequence[str]) -> str:
    return '| ' + ' | '.join(str(cell).replace('|', r'\|') for cell in cells) + ' |'


def _arm_table(metrics: dict) -> str:
    """Markdown rows for the scenarios of arms other than the paper's (joint_count != 2); '' if there are none."""
    names = [name for name, values in metrics.items() if not name.startswith('_')
             and values.get('joint_count', 2) != 2]
    if not names:
        return ''
    lines = [_row(['scenario', 'law', 'joints', 'engine', 'peak force (N)', 'predicted (N)', 'difference',
                   'free-space RMS error (mm)', 'largest |torque| (N m)']),
             _row(['---'] * 9)]
    for name in names:
        values = metrics[name]
        predicted = values.get('predicted_peak_contact_force_n')
        measured = values['peak_contact_force_n']
        difference = f'{measured / predicted - 1:+.3%}' if predicted else '—'
        lines.append(_row([name, values['mode'], str(values['joint_count']), values.get('engine', 'builtin'),
                           f'{measured:.3f}', f'{predicted:.3f}' if predicted else '—', difference,
                           f"{values['free_space_rms_error_m'] * 1e3:.3f}",
                           ', '.join(f'{v:.1f}' for v in values['max_abs_torque_nm'])]))
    return '\n'.join(lines)
