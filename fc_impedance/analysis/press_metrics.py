"""The numbers of a run with force control: how well the tool pressed the set-point while it slid.

Every force is the true one along the surface's normal n (the plant's wall force, ``TimeSeries.normal_force``), the
set-point its projection on n (``force_target`` · n; NaN while force control is off), the estimate the sensorless
estimate's (``force_estimate`` · n). Keys (SI units):

- ``force_setpoint_n``: the set-point at first contact; ``force_setpoint_changes``: [[t, value], ...] after it;
- ``first_contact_s``, ``first_contact_overshoot_n``: the largest force above the set-point from first contact until
  the slide starts (or the set-point changes), 0 when it stays below;
- ``settling_time_s``: from first contact until the force stays within SETTLING_BAND of the set-point (at least
  MIN_BAND_N) for the rest of that window; NaN if it never does;
- while sliding (the reference moves), after settling, and outside the re-settling after each change of the
  set-point (until the force is back in the band, ``setpoint_step_settling_s``): ``mean_force_error_n`` (signed,
  force minus set-point), ``rms_force_error_n``, the same in per cent of the mean set-point (``*_pct``),
  ``estimate_rms_error_n`` (estimate against the true force, sensorless runs), ``tangential_rms_error_m`` (the
  tool's error across n: x - x_d without its normal part), ``sliding_samples``;
- ``contact_losses``: how often the force fell to 0 after first contact while force control was on;
- ``free_space_estimate_median_n``, ``free_space_estimate_max_n``: |estimate| before first contact (pure model
  error, what a calibration removes).
"""

import numpy as np

#: The force has settled once it stays within this fraction of the set-point ...
SETTLING_BAND = 0.05
#: ... or this many newtons, whichever is larger.
MIN_BAND_N = 0.1


def press_metrics(series) -> dict:
    """The metrics of the module docstring for a TimeSeries with ``force_target``."""
    linear = series.wrench.shape[1]
    normal = np.asarray(series.wall_normal, dtype=float)[:linear]
    normal = normal / np.linalg.norm(normal)
    t = series.t
    force = series.wrench @ normal
    setpoint = np.asarray(series.force_target, dtype=float)[:, :linear] @ normal
    active = np.isfinite(setpoint)
    contact = force > 0.0
    moving = np.zeros(len(t), dtype=bool)
    moving[:-1] = np.any(np.diff(series.x_d, axis=0) != 0.0, axis=1)
    metrics = {'force_setpoint_n': float('nan'), 'force_setpoint_changes': [], 'first_contact_s': float('nan'),
               'first_contact_overshoot_n': float('nan'), 'settling_time_s': float('nan'), 'contact_losses': 0,
               'mean_force_error_n': float('nan'), 'rms_force_error_n': float('nan'),
               'mean_force_error_pct': float('nan'), 'rms_force_error_pct': float('nan'),
               'tangential_rms_error_m': float('nan'), 'sliding_samples': 0, 'setpoint_step_settling_s': []}
    touching = np.nonzero(active & contact)[0]
    if not touching.size:
        return metrics
    first = int(touching[0])
    band = np.maximum(SETTLING_BAND * np.abs(setpoint), MIN_BAND_N)
    within = np.abs(force - setpoint) <= band
    changes = [k for k in range(first + 1, len(t)) if active[k] and active[k - 1] and setpoint[k] != setpoint[k - 1]]
    later_slide = np.nonzero(moving[first:])[0]
    end = min([len(t)] + ([first + int(later_slide[0])] if later_slide.size else []) + changes[:1])
    outside = np.nonzero(~within[first:end])[0]
    settled = first if not outside.size else first + int(outside[-1]) + 1
    metrics.update(force_setpoint_n=float(setpoint[first]), first_contact_s=float(t[first]),
                   first_contact_overshoot_n=max(0.0, float(np.max(force[first:end]) - setpoint[first])),
                   settling_time_s=float(t[settled] - t[first]) if settled < end else float('nan'),
                   force_setpoint_changes=[[float(t[k]), float(setpoint[k])] for k in changes])
    counted = moving & active & (np.arange(len(t)) >= settled)
    for k in changes:
        back = np.nonzero(within[k:])[0]
        resettled = k + int(back[0]) if back.size else len(t)
        counted[k:resettled] = False
        metrics['setpoint_step_settling_s'].append(float(t[resettled] - t[k]) if back.size else float('nan'))
    after = np.arange(len(t)) > first
    metrics['contact_losses'] = int(np.count_nonzero(after[1:] & active[1:] & contact[:-1] & ~contact[1:]))
    if series.force_estimate is not None:
        estimate = np.asarray(series.force_estimate, dtype=float)[:, :linear] @ normal
        free = active & (np.arange(len(t)) < first) & np.isfinite(estimate)
        if free.any():
            metrics['free_space_estimate_median_n'] = float(np.median(np.abs(estimate[free])))
            metrics['free_space_estimate_max_n'] = float(np.max(np.abs(estimate[free])))
        if (counted & np.isfinite(estimate)).any():
            rows = counted & np.isfinite(estimate)
            metrics['estimate_rms_error_n'] = float(np.sqrt(np.mean((estimate[rows] - force[rows]) ** 2)))
    if counted.any():
        error = force[counted] - setpoint[counted]
        scale = float(np.mean(np.abs(setpoint[counted])))
        offset = series.x[counted] - series.x_d[counted]
        across = offset - np.outer(offset @ normal, normal)
        metrics.update(mean_force_error_n=float(np.mean(error)), rms_force_error_n=float(np.sqrt(np.mean(error ** 2))),
                       mean_force_error_pct=100.0 * float(np.mean(error)) / scale,
                       rms_force_error_pct=100.0 * float(np.sqrt(np.mean(error ** 2))) / scale,
                       tangential_rms_error_m=float(np.sqrt(np.mean(np.sum(across ** 2, axis=1)))),
                       sliding_samples=int(np.count_nonzero(counted)))
    return metrics
