"""Figures of runs with force control: the force and its estimate against the set-point, the path and the surface.

``press_figure_plan(runs)`` groups the runs that carry a set-point (``TimeSeries.force_target``) by scenario (the
file stem without its mode) and returns (file name, draw) pairs for ``fc_impedance.analysis.figures.write_figures``:
- fig_<group>_force.png: the force along the surface's normal (the plant's), the sensorless estimate (sensorless
  modes) and the set-point over time, the slide shaded; below, the force error while pressing;
- fig_<group>_path.png: the tool and the reference in the plane of the surface's normal and the slide, and the
  surface itself (which the controller never knew).
"""

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402 (the backend must be chosen first)
import numpy as np  # noqa: E402

MODE_STYLES = {'hogan': dict(color='tab:blue', linestyle='--'), 'force_cancel': dict(color='tab:red', linestyle='-'),
               'adaptive': dict(color='tab:green', linestyle='-')}


def press_figure_plan(runs: dict) -> list:
    groups = {}
    for name, series in runs.items():
        if series.force_target is not None:
            group = name.removesuffix('_force_cancel').removesuffix('_hogan').removesuffix('_adaptive')
            groups.setdefault(group, []).append(name)
    plan = []
    for group, names in groups.items():
        plan += [(f'fig_{group}_force.png', lambda names=names, group=group: _force(runs, names, group)),
                 (f'fig_{group}_path.png', lambda names=names, group=group: _path(runs, names, group))]
    return plan


def _normal(series) -> np.ndarray:
    normal = np.asarray(series.wall_normal, dtype=float)[:series.wrench.shape[1]]
    return normal / np.linalg.norm(normal)


def _sliding_span(series):
    moving = np.nonzero(np.any(np.diff(series.x_d, axis=0) != 0.0, axis=1))[0]
    return (series.t[moving[0]], series.t[moving[-1] + 1]) if moving.size else None


def _force(runs, names, group):
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9.0, 6.5), sharex=True, height_ratios=(2, 1),
                                         layout='constrained')
    for name in names:
        series = runs[name]
        normal = _normal(series)
        style = MODE_STYLES.get(series.mode, {})
        force = series.wrench @ normal
        setpoint = series.force_target[:, :len(normal)] @ normal
        top.plot(series.t, force, label=f'{series.mode}: force on the surface', linewidth=1.2, **style)
        if series.force_estimate is not None and np.isfinite(series.force_estimate).any():
            top.plot(series.t, series.force_estimate[:, :len(normal)] @ normal, color=style.get('color'),
                     linestyle=':', linewidth=1.0, label=f'{series.mode}: sensorless estimate')
        bottom.plot(series.t, np.where(np.isfinite(setpoint) & (force > 0.0), force - setpoint, np.nan),
                    linewidth=1.0, label=series.mode, **style)
    first = runs[names[0]]
    normal = _normal(first)
    top.plot(first.t, first.force_target[:, :len(normal)] @ normal, color='black', linestyle='-.', linewidth=1.0,
             label='set-point')
    span = _sliding_span(first)
    for ax in (top, bottom):
        if span is not None:
            ax.axvspan(*span, color='0.92', zorder=0, label='sliding' if ax is top else None)
        ax.grid(True, alpha=0.3)
    top.set_ylabel('force along the normal (N)')
    bottom.set_ylabel('force error (N)')
    bottom.set_xlabel('t (s)')
    top.set_title(f'{group}: force control, force against the set-point')
    top.legend(loc='lower right', fontsize=8)
    bottom.legend(loc='lower right', fontsize=8)
    return figure


def _path(runs, names, group):
    figure, ax = plt.subplots(figsize=(9.0, 4.5), layout='constrained')
    first = runs[names[0]]
    normal = _normal(first)
    moved = np.max(first.x_d, axis=0) - np.min(first.x_d, axis=0)
    along = moved / np.linalg.norm(moved) if np.linalg.norm(moved) > 0 else np.array([1.0, 0.0, 0.0][:len(normal)])
    up = -normal  # out of the surface, into free space

    def plane(points):
        return points @ along, points @ up

    for name in names:
        series = runs[name]
        ax.plot(*plane(series.x), label=f'{series.mode}: tool', linewidth=1.2, **MODE_STYLES.get(series.mode, {}))
    ax.plot(*plane(first.x_d), color='black', linestyle='-.', linewidth=1.0, label='reference')
    contact = (first.wrench @ normal) > 0.0
    if contact.any():
        # the surface where the tool met it (the tool's points there, within the surface's give of 0.2 mm)
        s, h = plane(first.x[contact])
        level = float(np.median(h))
        ax.plot([s.min() - 0.02, s.max() + 0.02], [level, level], color='0.3', linewidth=3.0, alpha=0.5,
                label='surface, where the tool met it (unknown to the controller)')
    ax.set_xlabel('along the slide (m)')
    ax.set_ylabel('off the surface (m)')
    ax.set_title(f'{group}: the path and the surface')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    return figure
