"""The paper's Figs. 2-10 (section 5) and one overview picture, drawn from TimeSeries with matplotlib (Agg, headless).

``write_figures(runs, out_dir)`` takes scenario name -> TimeSeries. The paper's figures need particular scenarios
('case1_hogan', 'case1_force_cancel', 'case2_adaptive'); a figure whose runs are all missing is skipped, a figure
with some of its runs missing is drawn with the ones present. Other runs appear in the overview only.

Line styles follow the paper's Fig. 2: the reference dash-dot, the force-cancel law solid, Hogan's law dashed.
"""

from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402 (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator  # noqa: E402

from fc_impedance.analysis.periods import draw_periods  # noqa: E402
from fc_impedance.analysis.press_figures import press_figure_plan  # noqa: E402
from fc_impedance.core.timeseries import TimeSeries  # noqa: E402

HOGAN = 'case1_hogan'
FORCE_CANCEL = 'case1_force_cancel'
ADAPTIVE = 'case2_adaptive'

DPI = 110
#: Torque axes are scaled to the data after this time; the start-up spike (about 500 N m) gets its own panel.
TORQUE_CLIP_AFTER_S = 0.02
#: The start-up transient panels show t in [0, TRANSIENT_WINDOW_S].
TRANSIENT_WINDOW_S = 0.3
#: The band the metrics use for the settling time (metrics.SETTLING_BAND_M), drawn on the transient panels.
SETTLING_BAND_MM = 5.0
#: Log-scale error axes show errors down to this (mm); smaller values, exact zeros included, sit on it.
ERROR_FLOOR_MM = 1e-6

_STYLES = {
    FORCE_CANCEL: {'color': 'C0', 'linestyle': '-', 'linewidth': 1.8, 'label': 'force-cancel, eq. (12)'},
    HOGAN: {'color': 'C3', 'linestyle': '--', 'linewidth': 1.4, 'label': "Hogan, eq. (10)"},
    ADAPTIVE: {'color': 'C2', 'linestyle': '-', 'linewidth': 1.6, 'label': 'adaptive, eqs. (14), (19)'},
}
_MODE_STYLES = {'force_cancel': FORCE_CANCEL, 'hogan': HOGAN, 'adaptive': ADAPTIVE}
_EXTRA_COLORS = ('C1', 'C4', 'C5', 'C6', 'C8', 'C9', 'C7')
_REFERENCE = {'color': 'k', 'linestyle': '-.', 'linewidth': 1.1, 'label': 'desired $x_d$'}
_CONTACT_SHADE = {'color': '0.85', 'alpha': 0.6, 'linewidth': 0}
_AXIS_COLORS = ('C0', 'C1')  # x and y components


def write_figures(runs: dict[str, TimeSeries], out_dir: Path, predictions: dict | None = None,
                  periods: dict | None = None) -> list[Path]:
    """Write the PNGs of the paper's figures that ``runs`` allows, plus fig_overview.png; returns their paths.

    Runs of other arms (not 2 joints: the Panda) get three figures per scenario group (the file stem without its
    mode): contact force with ``predictions[name]`` (predicted peak, N) drawn, tracking error, joint torques.
    Runs named in ``periods`` (name: per-period metrics; the long runs) get one figure against the period instead."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    periods = periods or {}
    plan: list[tuple[str, Callable[[], Figure]]] = [
        (f'fig_{name}_periods.png', lambda name=name: draw_periods(name, periods[name])) for name in periods]
    runs = {name: series for name, series in runs.items() if name not in periods}
    styles = _assign_styles(runs)
    case1 = [name for name in (FORCE_CANCEL, HOGAN) if name in runs]
    case2 = [ADAPTIVE] if ADAPTIVE in runs else []
    if case1:
        plan += [
            ('fig02_case1_cartesian.png',
             lambda: _cartesian(runs, case1, styles, 'Fig. 2: Cartesian tracking, Case 1')),
            ('fig03_case1_joints.png', lambda: _joints(runs, case1, styles, 'Fig. 3: joint-space tracking, Case 1')),
            ('fig04_case1_torques.png', lambda: _torques(runs, case1, styles, 'Fig. 4: control efforts, Case 1')),
            ('fig05_case1_contact_force.png',
             lambda: _contact_force(runs, case1, styles, 'Fig. 5: contact force on the wall, Case 1')),
        ]
    if case2:
        reference_runs = [HOGAN] if HOGAN in runs else []
        plan += [
            ('fig06_case2_cartesian.png',
             lambda: _cartesian(runs, case2, styles, 'Fig. 6: Cartesian tracking, Case 2')),
            ('fig07_case2_joints.png', lambda: _joints(runs, case2, styles, 'Fig. 7: joint-space tracking, Case 2')),
            ('fig08_case2_torques.png', lambda: _torques(runs, case2, styles, 'Fig. 8: control efforts, Case 2')),
            ('fig09_case2_contact_force.png',
             lambda: _contact_force(runs, case2, styles, 'Fig. 9: contact force on the wall, Case 2',
                                    thin=reference_runs)),
        ]
        if runs[ADAPTIVE].h_hat is not None or runs[ADAPTIVE].weights is not None:
            plan.append(('fig10_case2_approximation.png', lambda: _approximation(runs[ADAPTIVE])))
    planar = {name: series for name, series in runs.items() if series.q.shape[1] == 2}
    if planar:
        plan.append(('fig_overview.png', lambda: _overview(planar, styles)))
    plan += press_figure_plan(runs)
    arms = {}
    for name, series in runs.items():
        if series.q.shape[1] != 2 and series.force_target is None:
            arms.setdefault(name.rsplit('_', 1)[0] if name.endswith(('_hogan', '_adaptive')) else
                            name.removesuffix('_force_cancel'), []).append(name)
    for group, names in arms.items():
        plan += [(f'fig_{group}_contact_force.png', lambda names=names, group=group: _arm_contact_force(
                      runs, names, styles, predictions or {}, f'{group}: contact force, measured and predicted')),
                 (f'fig_{group}_tracking.png', lambda names=names, group=group: _arm_tracking(
                      runs, names, styles, f'{group}: tracking error')),
                 (f'fig_{group}_torques.png', lambda names=names, group=group: _arm_torques(
                      runs, names, styles, f'{group}: joint torques'))]
    written = []
    for filename, draw in plan:
        figure = draw()
        path = out_dir / filename
        try:
            figure.savefig(path, dpi=DPI)
        finally:
            plt.close(figure)
        written.append(path)
    return written


# ---------------------------------------------------------------------------------------------------------- styles

def _assign_styles(runs: dict[str, TimeSeries]) -> dict[str, dict]:
    """One style per run: the paper's three scenarios fixed, any other run a free colour and its mode's line style."""
    styles = {}
    extra_colors = iter(_EXTRA_COLORS * (1 + len(runs) // len(_EXTRA_COLORS)))
    for name, series in runs.items():
        if name in _STYLES:
            styles[name] = dict(_STYLES[name])
        else:
            base = _STYLES.get(_MODE_STYLES.get(series.mode, ''), {'linestyle': ':', 'linewidth': 1.4})
            styles[name] = {**base, 'color': next(extra_colors), 'label': f'{name} ({series.mode})'}
    return styles


def _line(style: dict, **overrides) -> dict:
    return {**style, **overrides}


# ---------------------------------------------------------------------------------------------------------- helpers

def _new_figure(size: tuple[float, float]) -> Figure:
    return plt.figure(figsize=size, layout='constrained')


def _contact_spans(series: TimeSeries) -> list[tuple[float, float]]:
    """Time intervals in which the arm pushes on the wall (Fx > 0)."""
    contact = series.wrench[:, 0] > 0.0
    if not contact.any():
        return []
    edges = np.diff(contact.astype(np.int8))
    starts = list(np.nonzero(edges == 1)[0] + 1)
    ends = list(np.nonzero(edges == -1)[0] + 1)
    if contact[0]:
        starts.insert(0, 0)
    if contact[-1]:
        ends.append(len(contact) - 1)
    return [(float(series.t[a]), float(series.t[min(b, len(series.t) - 1)])) for a, b in zip(starts, ends, strict=True)]


def _shade_contact(ax: Axes, series: TimeSeries, label: bool = True) -> None:
    for index, (start, end) in enumerate(_contact_spans(series)):
        ax.axvspan(start, end, **_CONTACT_SHADE, zorder=0,
                   label='in contact ($F_x > 0$)' if label and index == 0 else None)


def _finish_time_axis(ax: Axes, series: TimeSeries, ylabel: str) -> None:
    period = float(np.median(np.diff(series.t))) if len(series.t) > 1 else 1.0
    ax.set_xlim(float(series.t[0]), float(series.t[-1]) + period)
    ax.set_xlabel('time t (s)')
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.4)


def _draw_wall(ax: Axes, wall_x: float) -> None:
    """The wall plane as a thick line with the solid side (x > wall) hatched; call after the limits are set."""
    if not np.isfinite(wall_x):
        return
    left, right = ax.get_xlim()
    right = max(right, wall_x + 0.02 * (right - left))
    ax.axvspan(wall_x, right, facecolor='0.9', edgecolor='0.55', hatch='///', linewidth=0, zorder=0)
    ax.axvline(wall_x, color='0.25', linewidth=3.0, zorder=1, label=f'wall x = {wall_x:.3g} m')
    ax.set_xlim(left, right)


def _wall_x(runs: dict[str, TimeSeries], names: Sequence[str]) -> float:
    for name in names:
        if np.isfinite(runs[name].wall_position_x):
            return float(runs[name].wall_position_x)
    return float('nan')


def _error_mm(series: TimeSeries, floor: float = 0.0) -> np.ndarray:
    """|x - x_d| in mm; ``floor`` keeps exact zeros off a log axis."""
    return np.maximum(series.tracking_error * 1e3, floor)


def _figure_legend(figure: Figure, where: str = 'outside lower center', ncols: int = 4) -> None:
    """One legend for the whole figure, each label once, so no legend hides a curve."""
    entries = {}
    for ax in figure.axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    if entries:
        figure.legend(list(entries.values()), list(entries), loc=where, ncols=min(ncols, len(entries)),
                      fontsize='small', frameon=False)


def _desired_joints(series: TimeSeries) -> np.ndarray | None:
    """q_d by inverse kinematics of x_d, with the link lengths fitted to the run's (q, x); None if that fails.

    The TimeSeries carries no link lengths and no desired joint path; for a 2-link arm both follow from the data:
    x = l1 [cos q1, sin q1] + l2 [cos(q1+q2), sin(q1+q2)] is linear in (l1, l2). The elbow side is the run's own.
    """
    q1, q12 = series.q[:, 0], series.q[:, 0] + series.q[:, 1]
    design = np.concatenate([np.column_stack([np.cos(q1), np.cos(q12)]), np.column_stack([np.sin(q1), np.sin(q12)])])
    target = np.concatenate([series.x[:, 0], series.x[:, 1]])
    lengths, *_ = np.linalg.lstsq(design, target, rcond=None)
    l1, l2 = (float(v) for v in lengths)
    if l1 <= 0.0 or l2 <= 0.0 or np.max(np.abs(design @ lengths - target)) > 1e-4:
        return None
    xd, yd = series.x_d[:, 0], series.x_d[:, 1]
    cos_q2 = (xd ** 2 + yd ** 2 - l1 ** 2 - l2 ** 2) / (2.0 * l1 * l2)
    if np.any(np.abs(cos_q2) > 1.0 + 1e-9):
        return None
    elbow = 1.0 if np.median(np.sin(series.q[:, 1])) >= 0.0 else -1.0
    q2d = elbow * np.arccos(np.clip(cos_q2, -1.0, 1.0))
    q1d = np.arctan2(yd, xd) - np.arctan2(l2 * np.sin(q2d), l1 + l2 * np.cos(q2d))
    desired = np.column_stack([q1d, q2d])
    return desired + 2.0 * np.pi * np.round((series.q - desired) / (2.0 * np.pi))


def _torque_limits(runs: dict[str, TimeSeries], names: Sequence[str], joint: int) -> tuple[float, float, float] | None:
    """(low, high, spike): y-limits that fit the torque after the start-up spike and the spike's size, or None
    when the spike does not dominate the plot (it spans less than twice the later range)."""
    full_lo = min(float(np.min(runs[n].torque[:, joint])) for n in names)
    full_hi = max(float(np.max(runs[n].torque[:, joint])) for n in names)
    later = [runs[n].torque[runs[n].t >= runs[n].t[0] + TORQUE_CLIP_AFTER_S, joint] for n in names]
    later = [values for values in later if values.size]
    if not later:
        return None
    lo = min(float(np.min(v)) for v in later)
    hi = max(float(np.max(v)) for v in later)
    margin = 0.08 * max(hi - lo, 1e-9)
    lo, hi = lo - margin, hi + margin
    if full_hi - full_lo <= 2.0 * (hi - lo):
        return None
    spike = max(float(np.max(np.abs(runs[n].torque[runs[n].t < runs[n].t[0] + TORQUE_CLIP_AFTER_S, joint]),
                                initial=0.0)) for n in names)
    return lo, hi, spike


def _tracking_error_panel(ax, runs, names, styles, first, title) -> None:
    """|x - x_d| of each run on a log scale, contact shaded."""
    _shade_contact(ax, first)
    for name in names:
        ax.semilogy(runs[name].t, _error_mm(runs[name], ERROR_FLOOR_MM), **styles[name])
    _finish_time_axis(ax, first, r'$|x - x_d|$ (mm, log scale)')
    _log_error_axis(ax)
    ax.set_title(title)


def _log_error_axis(ax: Axes) -> None:
    """Readable log ticks: 1-2-5 steps when the axis spans few decades, plain decades otherwise; no minor ticks
    (they cost more drawing time than they add)."""
    low, high = ax.get_ylim()
    if np.log10(high / low) <= 3.0:
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f'{value:g}'))
    ax.yaxis.set_minor_locator(NullLocator())


# ---------------------------------------------------------------------------------------------------------- figures

def _cartesian(runs: dict[str, TimeSeries], names: Sequence[str], styles: dict, title: str) -> Figure:
    figure = _new_figure((7.4, 7.4))
    ax = figure.add_subplot()
    _plot_paths(ax, runs, names, styles)
    _wall_inset(ax, runs, names, styles)
    ax.set_title(title + '\nend-effector path in the vertical plane')
    _figure_legend(figure, ncols=3)
    return figure


def _plot_paths(ax: Axes, runs: dict[str, TimeSeries], names: Sequence[str], styles: dict,
                legend_detail: bool = True) -> None:
    first = runs[names[0]]
    ax.plot(first.x_d[:, 0], first.x_d[:, 1], **_REFERENCE, zorder=2)
    for name in names:
        series = runs[name]
        ax.plot(series.x[:, 0], series.x[:, 1], **styles[name], zorder=3)
    ax.plot(*first.x[0], marker='o', color='k', markersize=6, linestyle='none', zorder=4,
            label=f'start ({first.x[0, 0]:.2f}, {first.x[0, 1]:.2f}) m' if legend_detail else 'start')
    ax.plot(*first.x_d[0], marker='x', color='k', markersize=7, linestyle='none', zorder=4,
            label=f'reference start ({first.x_d[0, 0]:.2f}, {first.x_d[0, 1]:.2f}) m' if legend_detail else None)
    ax.set_aspect('equal', adjustable='box')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.grid(True, alpha=0.4)
    everything = np.concatenate([first.x_d] + [runs[n].x for n in names])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    pad = 0.08 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    _draw_wall(ax, _wall_x(runs, names))


def _wall_inset(ax: Axes, runs: dict[str, TimeSeries], names: Sequence[str], styles: dict) -> None:
    """A magnified view of the paths along the wall (penetration in mm), placed inside the circle."""
    wall_x = _wall_x(runs, names)
    touching = [runs[n].x[runs[n].x[:, 0] > wall_x] for n in names] if np.isfinite(wall_x) else []
    touching = [points for points in touching if len(points)]
    if not touching:
        return
    points = np.concatenate(touching)
    depth_mm = float(np.max(points[:, 0]) - wall_x) * 1e3
    y_lo, y_hi = float(np.min(points[:, 1])), float(np.max(points[:, 1]))
    y_pad = 0.15 * max(y_hi - y_lo, 1e-3)
    inset = ax.inset_axes((0.25, 0.36, 0.34, 0.42))
    first = runs[names[0]]
    inset.plot((first.x_d[:, 0] - wall_x) * 1e3, first.x_d[:, 1], **_REFERENCE)
    for name in names:
        inset.plot((runs[name].x[:, 0] - wall_x) * 1e3, runs[name].x[:, 1], **styles[name])
    x_lo, x_hi = -1.5 * depth_mm, 2.5 * depth_mm
    inset.axvspan(0.0, x_hi, facecolor='0.9', edgecolor='0.55', hatch='///', linewidth=0, zorder=0)
    inset.axvline(0.0, color='0.25', linewidth=2.0)
    inset.set_xlim(x_lo, x_hi)
    inset.set_ylim(y_lo - y_pad, y_hi + y_pad)
    inset.set_xlabel(f'x - {wall_x:.3g} m (mm)', fontsize='x-small')
    inset.set_ylabel('y (m)', fontsize='x-small')
    inset.tick_params(labelsize='x-small')
    inset.grid(True, alpha=0.4)
    inset.set_title(f'along the wall, x magnified (max {depth_mm:.2f} mm in)', fontsize='x-small')
    ax.add_patch(Rectangle((wall_x + x_lo * 1e-3, y_lo - y_pad), (x_hi - x_lo) * 1e-3,
                                              y_hi - y_lo + 2 * y_pad, fill=False, edgecolor='0.3',
                                              linewidth=0.8, zorder=5))


def _joints(runs: dict[str, TimeSeries], names: Sequence[str], styles: dict, title: str) -> Figure:
    figure = _new_figure((11.0, 7.8))
    grid = figure.add_gridspec(2, 2)
    first = runs[names[0]]
    desired = _desired_joints(first)
    for joint in range(2):
        ax = figure.add_subplot(grid[0, joint])
        _shade_contact(ax, first)
        if desired is not None:
            ax.plot(first.t, desired[:, joint],
                    **_line(_REFERENCE, label='desired $q_d$ (inverse kinematics of $x_d$)'))
        for name in names:
            ax.plot(runs[name].t, runs[name].q[:, joint], **styles[name])
        _finish_time_axis(ax, first, f'$q_{joint + 1}$ (rad)')
        ax.set_title(f'joint {joint + 1} angle')
    _tracking_error_panel(figure.add_subplot(grid[1, 0]), runs, names, styles, first, 'Cartesian tracking error')
    ax = figure.add_subplot(grid[1, 1])
    end = float(first.t[0]) + TRANSIENT_WINDOW_S
    for name in names:
        mask = runs[name].t <= end
        ax.plot(runs[name].t[mask], _error_mm(runs[name])[mask], **styles[name])
    ax.axhline(SETTLING_BAND_MM, color='0.4', linestyle=':', linewidth=1.2, label=f'{SETTLING_BAND_MM:g} mm band')
    ax.axvline(first.t[0] + 0.1, color='0.4', linestyle='--', linewidth=1.0, label='t = 0.1 s (paper: transient over)')
    ax.set_xlim(float(first.t[0]), end)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel('time t (s)')
    ax.set_ylabel(r'$|x - x_d|$ (mm)')
    ax.grid(True, alpha=0.4)
    ax.set_title(f'start-up transient, first {TRANSIENT_WINDOW_S:g} s (linear)')
    figure.suptitle(title)
    _figure_legend(figure, ncols=4)
    return figure


def _torques(runs: dict[str, TimeSeries], names: Sequence[str], styles: dict, title: str) -> Figure:
    figure = _new_figure((11.0, 7.2))
    grid = figure.add_gridspec(2, 2, width_ratios=(3.0, 1.0))
    first = runs[names[0]]
    zoom_s = 0.1
    for joint in range(2):
        ax = figure.add_subplot(grid[joint, 0])
        _shade_contact(ax, first)
        for name in names:
            ax.plot(runs[name].t, runs[name].torque[:, joint], **styles[name])
        _finish_time_axis(ax, first, rf'$\tau_{joint + 1}$ (N m)')
        limits = _torque_limits(runs, names, joint)
        heading = f'joint {joint + 1} torque'
        if limits is not None:
            ax.set_ylim(*limits[:2])
            heading += (f' (y axis clipped: the start-up spike, up to {limits[2]:.0f} N m in the first '
                        f'{TORQUE_CLIP_AFTER_S * 1e3:.0f} ms, is shown on the right)')
        ax.set_title(heading, fontsize='medium')
        zoom = figure.add_subplot(grid[joint, 1])
        for name in names:
            mask = runs[name].t <= runs[name].t[0] + zoom_s
            zoom.plot(runs[name].t[mask] * 1e3, runs[name].torque[mask, joint], **styles[name])
        zoom.set_xlim(float(first.t[0]) * 1e3, (float(first.t[0]) + zoom_s) * 1e3)
        zoom.set_xlabel('time t (ms)')
        zoom.set_ylabel(rf'$\tau_{joint + 1}$ (N m)')
        zoom.grid(True, alpha=0.4)
        zoom.set_title(f'first {zoom_s * 1e3:.0f} ms, full range', fontsize='medium')
    figure.suptitle(title)
    _figure_legend(figure, ncols=4)
    return figure


def _annotate_peak(ax: Axes, series: TimeSeries, style: dict, slot: int, prefix: str = '') -> None:
    """Mark the largest Fx and write its value to the right of it, one text line per ``slot``."""
    peak = int(np.argmax(series.wrench[:, 0]))
    value = float(series.wrench[peak, 0])
    if value <= 0.0:
        return
    span = float(series.t[-1] - series.t[0]) or 1.0
    ax.plot(series.t[peak], value, marker='v', color=style['color'], markersize=7, linestyle='none')
    ax.annotate(f'{prefix}peak {value:.1f} N at t = {series.t[peak]:.2f} s', xy=(series.t[peak], value),
                xytext=(series.t[peak] + 0.14 * span, value * (1.08 - 0.12 * slot)), textcoords='data',
                ha='left', va='center', color=style['color'], fontsize='small',
                arrowprops={'arrowstyle': '->', 'color': style['color'], 'linewidth': 0.8})


def _contact_force(runs: dict[str, TimeSeries], names: Sequence[str], styles: dict, title: str,
                   thin: Sequence[str] = ()) -> Figure:
    figure = _new_figure((10.0, 7.0))
    grid = figure.add_gridspec(2, 1, height_ratios=(3.0, 1.0))
    first = runs[names[0]]
    ax = figure.add_subplot(grid[0])
    for name in thin:
        ax.plot(runs[name].t, runs[name].wrench[:, 0],
                **_line(styles[name], linewidth=0.9, alpha=0.8, label=styles[name]['label'] + ' (Case 1, reference)'))
    for name in names:
        ax.plot(runs[name].t, runs[name].wrench[:, 0], **styles[name])
    for slot, name in enumerate(names):
        _annotate_peak(ax, runs[name], styles[name], slot)
    for slot, name in enumerate(thin, start=len(names)):
        _annotate_peak(ax, runs[name], styles[name], slot, prefix='Case 1 Hogan: ' if name == HOGAN else f'{name}: ')
    _finish_time_axis(ax, first, '$F_x$ (N), normal to the wall')
    top = max(float(np.max(runs[n].wrench[:, 0])) for n in [*names, *thin])
    ax.set_ylim(min(-0.05 * top, -1.0), 1.2 * max(top, 1.0))
    ax.set_title('normal force of the arm on the wall')
    ax = figure.add_subplot(grid[1], sharex=ax)
    for name in names:
        ax.plot(runs[name].t, runs[name].wrench[:, 1], **styles[name])
    largest = max(float(np.max(np.abs(runs[n].wrench[:, 1]))) for n in names)
    ax.set_ylim(-max(1.0, 1.2 * largest), max(1.0, 1.2 * largest))
    _finish_time_axis(ax, first, '$F_y$ (N)')
    ax.set_title(f'tangential force (smooth wall; largest $|F_y|$ = {largest:.3g} N)', fontsize='medium')
    figure.suptitle(title)
    _figure_legend(figure, ncols=3)
    return figure


def _approximation(series: TimeSeries) -> Figure:
    panels = (series.h_hat is not None) + (2 if series.weights is not None else 0)
    figure = _new_figure((10.0, 2.8 + 2.4 * panels))
    grid = figure.add_gridspec(panels, 1)
    row = 0
    shared = None
    if series.h_hat is not None:
        ax = shared = figure.add_subplot(grid[row])
        _shade_contact(ax, series)
        for axis, name in enumerate(('x', 'y')):
            ax.plot(series.t, series.h_hat[:, axis], color=_AXIS_COLORS[axis], linewidth=1.4,
                    label=rf'{name} axis: $\hat h_{name}$, $\hat w_{{{name},k}}$')
        _finish_time_axis(ax, series, r'$\hat h$ (N)')
        ax.set_title(r'estimate $\hat h(t) = \hat W^T z(t)$ of the lumped dynamics, per Cartesian axis')
        row += 1
    if series.weights is not None:
        ax = figure.add_subplot(grid[row], sharex=shared)
        shared = shared or ax
        _shade_contact(ax, series, label=series.h_hat is None)
        for axis, name in enumerate(('x', 'y')):
            ax.plot(series.t, series.weights[:, 0, axis], color=_AXIS_COLORS[axis], linewidth=1.4,
                    label=None if series.h_hat is not None else rf'$\hat w_{name}$')
            final = float(series.weights[-1, 0, axis])
            ax.annotate(rf'$\hat w_{{{name},1}}$ = {final:.4g}', xy=(series.t[-1], final), ha='right',
                        xytext=(-6, -14 if final > 0 else 6), textcoords='offset points', color=_AXIS_COLORS[axis])
        _finish_time_axis(ax, series, r'$\hat w_{\cdot,1}$ (N)')
        ax.set_title('weight of the first (constant) basis term, per axis')
        ax = figure.add_subplot(grid[row + 1], sharex=shared)
        _shade_contact(ax, series, label=False)
        terms = series.weights.shape[1]
        for axis in range(2):
            ax.plot(series.t, series.weights[:, 1:, axis], color=_AXIS_COLORS[axis], linewidth=0.6, alpha=0.7)
        bound = float(np.max(np.abs(series.weights)))
        _finish_time_axis(ax, series, rf'$\hat w_{{\cdot,2..{terms}}}$ (N)')
        ax.set_title(f'the other {2 * (terms - 1)} weights (harmonic terms), thin lines; '
                     f'max |w| over all {2 * terms} weights: {bound:.3g}')
    figure.suptitle('Fig. 10: function approximation, Case 2')
    _figure_legend(figure, ncols=3)
    return figure


def _overview(runs: dict[str, TimeSeries], styles: dict) -> Figure:
    order = [n for n in (FORCE_CANCEL, HOGAN, ADAPTIVE) if n in runs] + [n for n in runs if n not in _STYLES]
    figure = _new_figure((13.0, 9.6))
    grid = figure.add_gridspec(2, 2, width_ratios=(1.0, 1.45))
    first = runs[order[0]]
    ax = figure.add_subplot(grid[0, 0])
    _plot_paths(ax, runs, order, styles, legend_detail=False)
    ax.set_title('end-effector paths (Figs. 2, 6)')
    forces = figure.add_subplot(grid[0, 1])
    _shade_contact(forces, first, label=False)
    for name in order:
        forces.plot(runs[name].t, runs[name].wrench[:, 0], **_line(styles[name], label='_' + styles[name]['label']))
    _finish_time_axis(forces, first, '$F_x$ (N)')
    forces.set_title('contact force on the wall (Figs. 5, 9)')
    handles = [Line2D([], [], **_line(styles[n], label=f'{styles[n]["label"]}: peak '
                                                                       f'{np.max(runs[n].wrench[:, 0]):.1f} N'))
               for n in order]
    forces.legend(handles=handles, loc='upper right', fontsize='small')
    _tracking_error_panel(figure.add_subplot(grid[1, 0]), runs, order, styles, first,
                          'Cartesian tracking error (Figs. 3, 7)')
    ax = figure.add_subplot(grid[1, 1])
    _shade_contact(ax, first, label=False)
    for name in order:
        ax.plot(runs[name].t, runs[name].torque[:, 0], **styles[name])
    _finish_time_axis(ax, first, r'$\tau_1$ (N m)')
    limits = _torque_limits(runs, order, 0)
    heading = 'joint 1 torque (Figs. 4, 8)'
    if limits is not None:
        ax.set_ylim(*limits[:2])
        heading += f'; y clipped, start-up spike up to {limits[2]:.0f} N m'
    ax.set_title(heading)
    figure.suptitle('Force-sensorless impedance control (Huang, Lee & Du, section 5): '
                    '2-link arm tracking a circle into a stiff wall', fontsize='large')
    _figure_legend(figure, ncols=7)
    return figure


# ------------------------------------------------------------------------------------------------------ other arms

def _arm_contact_force(runs, names, styles, predictions, title) -> Figure:
    figure = _new_figure((10.0, 5.5))
    ax = figure.add_subplot(1, 1, 1)
    for name in names:
        series = runs[name]
        ax.plot(series.t, series.normal_force, **styles[name])
        predicted = predictions.get(name)
        if predicted is not None:
            ax.axhline(predicted, color=styles[name]['color'], linestyle=':', linewidth=1.0,
                       label=f'{name}: predicted peak {predicted:.2f} N (target impedance, eq. 9/13)')
        peak = float(np.max(series.normal_force))
        ax.annotate(f'{peak:.2f} N', (series.t[int(np.argmax(series.normal_force))], peak),
                    color=styles[name]['color'], textcoords='offset points', xytext=(6, 4))
    _finish_time_axis(ax, runs[names[0]], 'force along the wall normal (N)')
    figure.suptitle(title)
    _figure_legend(figure, ncols=2)
    return figure


def _arm_tracking(runs, names, styles, title) -> Figure:
    figure = _new_figure((10.0, 5.0))
    ax = figure.add_subplot(1, 1, 1)
    for name in names:
        series = runs[name]
        ax.semilogy(series.t, np.maximum(series.tracking_error * 1e3, ERROR_FLOOR_MM), **styles[name])
    _finish_time_axis(ax, runs[names[0]], '$|x - x_d|$ (mm)')
    figure.suptitle(title)
    _figure_legend(figure, ncols=3)
    return figure


def _arm_torques(runs, names, styles, title) -> Figure:
    figure = _new_figure((10.0, 2.6 * len(names) + 1.0))
    for row, name in enumerate(names):
        series = runs[name]
        ax = figure.add_subplot(len(names), 1, row + 1)
        for joint in range(series.torque.shape[1]):
            ax.plot(series.t, series.torque[:, joint], linewidth=1.0, label=f'joint {joint + 1}' if row == 0 else None)
        _finish_time_axis(ax, series, 'torque (N m)')
        ax.set_title(styles[name]['label'], fontsize='medium')
    figure.suptitle(title)
    _figure_legend(figure, ncols=7)
    return figure
