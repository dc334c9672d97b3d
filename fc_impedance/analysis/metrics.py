"""The numbers a reader of the paper checks, computed the same way for every source of a TimeSeries.

Keys (SI units, plain floats): peak_contact_force_n, peak_tangential_force_n, contact_duration_s,
tracking_error_at_0p1s_m, settling_time_s, free_space_rms_error_m (after 0.2 s, outside contact),
max_abs_torque_nm (per joint), for adaptive runs max_abs_weight and, for runs that carry the tool's orientation
error (the pose task), max_orientation_error_rad: the largest |log(R R_d^T)|. Runs with force control add the keys of
fc_impedance.analysis.press_metrics (their settling_time_s is the force's; the tracking one is then
tracking_settling_time_s). With a reference period, ``periods``: the same figures for each whole period of the
reference (``period_metrics``), what shows whether a law drifts.
"""

import numpy as np

from fc_impedance.analysis.press_metrics import press_metrics
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.timeseries import TimeSeries

#: Free-space RMS error is taken after this time, past the start-up transient.
FREE_SPACE_AFTER_S = 0.2
#: The start-up transient has settled once the error stays below this (10 % of the paper's 5 cm initial error).
SETTLING_BAND_M = 0.005


def _sample_period(series: TimeSeries) -> float:
    return float(np.median(np.diff(series.t))) if len(series.t) > 1 else 0.0


def compute_metrics(series: TimeSeries, period_s: float | None = None) -> dict:
    """Metrics of one run as a JSON-ready dict; with ``period_s`` (the reference's period) also ``periods``."""
    error = series.tracking_error
    normal_force = series.normal_force
    in_contact = normal_force > 0.0
    free_after = (series.t > FREE_SPACE_AFTER_S) & ~in_contact
    first_contact = int(np.argmax(in_contact)) if in_contact.any() else len(series.t)
    index_0p1 = int(np.argmin(np.abs(series.t - 0.1)))
    outside_band = np.nonzero(error[:first_contact] >= SETTLING_BAND_M)[0]
    settling = float(series.t[outside_band[-1] + 1]) if outside_band.size and outside_band[-1] + 1 < len(series.t) \
        else (0.0 if not outside_band.size else float('nan'))
    metrics = {
        'mode': series.mode,
        'joint_count': int(series.q.shape[1]),
        'samples': int(len(series.t)),
        'duration_s': float(series.t[-1] - series.t[0] + _sample_period(series)) if len(series.t) else 0.0,
        'peak_contact_force_n': float(np.max(np.linalg.norm(series.wrench, axis=1))),
        'peak_tangential_force_n': float(np.max(series.tangential_force)),
        'contact_duration_s': float(np.count_nonzero(in_contact) * _sample_period(series)),
        'first_contact_s': float(series.t[first_contact]) if in_contact.any() else float('nan'),
        'tracking_error_at_0p1s_m': float(error[index_0p1]),
        'settling_time_s': settling,
        'free_space_rms_error_m': float(np.sqrt(np.mean(error[free_after] ** 2))) if free_after.any() else float('nan'),
        'max_contact_deviation_m': float(np.max(error[in_contact])) if in_contact.any() else 0.0,
        'max_abs_torque_nm': [float(v) for v in np.max(np.abs(series.torque), axis=0)],
    }
    if series.weights is not None:
        metrics['max_abs_weight'] = float(np.max(np.abs(series.weights)))
    if series.orientation_error is not None and len(series.t):
        metrics['max_orientation_error_rad'] = float(np.max(np.linalg.norm(series.orientation_error, axis=1)))
    if series.force_target is not None and len(series.t):  # force control: settling_time_s is the force's then
        metrics['tracking_settling_time_s'] = metrics.pop('settling_time_s')
        metrics.update(press_metrics(series))
    if period_s is not None:
        metrics['periods'] = period_metrics(series, period_s)
    return metrics


def period_metrics(series: TimeSeries, period_s: float) -> list[dict]:
    """One dict per whole period of the reference (a partial last period is left out): ``period`` (1-based),
    ``peak_contact_force_n``, ``free_space_rms_error_m`` (after FREE_SPACE_AFTER_S of the run and outside contact, as
    compute_metrics; NaN if no such sample), ``max_tracking_error_m`` and, for adaptive runs, ``max_abs_weight``.

    Period p holds the samples with t in [(p - 1) T, p T), T = ``period_s``."""
    if not (isinstance(period_s, (int, float)) and np.isfinite(period_s) and period_s > 0.0):
        raise ConfigurationError(f'the reference period must be a finite number of seconds > 0, got {period_s!r}')
    if len(series.t) == 0:
        return []
    step = _sample_period(series)
    # Sample k (time t_k) belongs to period floor(t_k / T); the rounding guards t_k = p T computed as p T - 1e-15.
    index = np.floor(series.t / period_s + 1e-9).astype(int)
    whole = int(np.floor((series.t[-1] + step) / period_s + 1e-9))
    error = series.tracking_error
    force = np.linalg.norm(series.wrench, axis=1)
    in_contact = series.normal_force > 0.0
    free_after = (series.t > FREE_SPACE_AFTER_S) & ~in_contact
    result = []
    for period in range(whole):
        rows = index == period
        free = rows & free_after
        entry = {
            'period': period + 1,
            'peak_contact_force_n': float(np.max(force[rows])),
            'free_space_rms_error_m': float(np.sqrt(np.mean(error[free] ** 2))) if free.any() else float('nan'),
            'max_tracking_error_m': float(np.max(error[rows])),
        }
        if series.weights is not None:
            entry['max_abs_weight'] = float(np.max(np.abs(series.weights[rows])))
        result.append(entry)
    return result


def free_space_torque_agreement(first: TimeSeries, second: TimeSeries) -> float:
    """Largest relative torque difference between two runs before either touches the wall (paper: identical)."""
    contact = (first.normal_force > 0.0) | (second.normal_force > 0.0)
    end = int(np.argmax(contact)) if contact.any() else len(first.t)
    difference = np.abs(first.torque[:end] - second.torque[:end])
    scale = np.maximum(np.abs(first.torque[:end]), 1e-12)
    return float(np.max(difference / scale))

