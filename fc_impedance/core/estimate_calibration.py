"""Calibration of the sensorless estimate: what the model does not know, identified in free space and removed in
contact (the counterpart of taring a force/torque sensor and compensating its tool).

The estimate reads the contact force back from the acceleration the arm falls short by (eq. 13): with the plant
D q'' + n = tau - J^T F - tau_u, where tau_u is every joint torque the controller's model lacks (friction, damping,
rotor inertia), the laws' task acceleration becomes x'' = a - Λ^-1 F - J D^-1 tau_u, so

    F^ = Λ (a - x'') = F + Λ J D^-1 tau_u        (Hogan's eq. 9 form: F + M J D^-1 tau_u).

In free space F = 0 and the estimate is pure model error. ``JointResidual`` models tau_u per joint,

    tau_u,i = c0_i + b_i q'_i + c_i tanh(q'_i / v_s) + a_i q''_i

(an offset, viscous damping, smoothed Coulomb friction, an armature), fitted by least squares to the joint-space
residual tau - D q'' - n that ``ResidualRecorder`` measures over a short free-space motion (``Excitation``, a motion
the controller adds to the reference for a few seconds). The estimator then subtracts J D^-1 tau^_u from the
acceleration deficit before weighting it: the estimate of the calibrated model error is removed in every mode.

What it cannot remove: Coulomb friction at rest. A joint that does not move holds any friction torque within
[-c_i, c_i], which no velocity tells; tanh(0) = 0 leaves it in the estimate (pressing still, the force error is up
to Λ J D^-1 c). Sliding, the joints move and the friction's sign is known.

Pairing, as the estimator's: the command tau_k-1 is held over [t_k-1, t_k], so the residual of that period is
tau_k-1 - D(q_k-1) (q'_k - q'_k-1) / T - n(q_k-1, q'_k-1), paired with q' = (q'_k-1 + q'_k) / 2 and that q''.
"""

import math
from pathlib import Path

import numpy as np
import yaml

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.reference import PoseSample

#: Smoothing speeds (rad/s) of the Coulomb term tried by the fit; the one with the smallest residual is kept.
SMOOTHING_SPEEDS = (0.002, 0.005, 0.01, 0.02, 0.05)
#: A joint moving slower than this (RMS rad/s) over the calibration cannot reveal its damping or friction.
MIN_VELOCITY_RMS = 1e-3
#: Nor its armature below this RMS acceleration (rad/s^2).
MIN_ACCELERATION_RMS = 1e-2
#: Ridge weight of the fit, relative to each normalised feature's energy (keeps nearly collinear features finite).
RIDGE = 1e-6
FILE_HEADER = '# The sensorless estimate\'s calibration (fc_impedance): joint torques the model does not know.\n'


class JointResidual:
    """tau_u = c0 + b q' + c tanh(q' / v_s) + a q'' per joint (module docstring), in ``joint_names`` order."""

    def __init__(self, joint_names, offset, viscous, coulomb, armature, smoothing_speed: float, report=None):
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        arrays = []
        for name, values in (('offset', offset), ('viscous', viscous), ('coulomb', coulomb),
                             ('armature', armature)):
            array = np.asarray(values, dtype=float).reshape(-1)
            if array.shape != (n,) or not np.all(np.isfinite(array)):
                raise ConfigurationError(f'calibration {name} needs {n} finite values (joints '
                                         f'{", ".join(self.joint_names)}), got {np.asarray(values).tolist()}')
            arrays.append(array)
        self.offset, self.viscous, self.coulomb, self.armature = arrays
        if not (isinstance(smoothing_speed, (int, float)) and math.isfinite(smoothing_speed) and smoothing_speed > 0):
            raise ConfigurationError(f'calibration smoothing speed must be a number > 0 (rad/s), got '
                                     f'{smoothing_speed!r}')
        self.smoothing_speed = float(smoothing_speed)
        #: What the fit measured (samples, RMS residual per joint before and after), for the reports.
        self.report = dict(report or {})

    def torque(self, dq, ddq) -> np.ndarray:
        """tau_u (N m) at joint velocities ``dq`` and accelerations ``ddq``."""
        dq = np.asarray(dq, dtype=float)
        return (self.offset + self.viscous * dq + self.coulomb * np.tanh(dq / self.smoothing_speed)
                + self.armature * np.asarray(ddq, dtype=float))

    def as_dict(self) -> dict:
        return {'joint_names': list(self.joint_names), 'smoothing_speed_rad_s': self.smoothing_speed,
                'offset_nm': self.offset.tolist(), 'viscous_nm_s_per_rad': self.viscous.tolist(),
                'coulomb_nm': self.coulomb.tolist(), 'armature_kg_m2': self.armature.tolist(),
                'fit': self.report}

    @classmethod
    def from_dict(cls, values: dict, joint_names=None) -> 'JointResidual':
        try:
            residual = cls(values['joint_names'], values['offset_nm'], values['viscous_nm_s_per_rad'],
                           values['coulomb_nm'], values['armature_kg_m2'], values['smoothing_speed_rad_s'],
                           values.get('fit'))
        except (KeyError, TypeError) as error:
            raise ConfigurationError(f'a calibration needs joint_names, smoothing_speed_rad_s, offset_nm, '
                                     f'viscous_nm_s_per_rad, coulomb_nm and armature_kg_m2 (missing {error})') from None
        if joint_names is not None and tuple(joint_names) != residual.joint_names:
            raise ConfigurationError(f'the calibration is for joints {list(residual.joint_names)}, this controller '
                                     f'commands {list(joint_names)}: calibrate again')
        return residual

    def save(self, path) -> Path:
        """Write the calibration as YAML (OSError when the file cannot be written)."""
        path = Path(path)
        path.write_text(FILE_HEADER + yaml.safe_dump(self.as_dict(), sort_keys=False))
        return path

    @classmethod
    def load(cls, path, joint_names=None) -> 'JointResidual':
        path = Path(path)
        try:
            values = yaml.safe_load(path.read_text())
        except OSError as error:
            raise ConfigurationError(f'cannot read calibration file {path}: {error.strerror}') from None
        except yaml.YAMLError as error:
            raise ConfigurationError(f'calibration file {path} is not valid YAML: {error}') from None
        if not isinstance(values, dict):
            raise ConfigurationError(f'calibration file {path} must hold a mapping, got {type(values).__name__}')
        try:
            return cls.from_dict(values, joint_names)
        except ConfigurationError as error:
            raise ConfigurationError(f'calibration file {path}: {error}') from None


def fit_joint_residual(joint_names, velocities, accelerations, residuals,
                       smoothing_speeds=SMOOTHING_SPEEDS) -> JointResidual:
    """The JointResidual that best explains ``residuals`` (samples × joints, N m) from the joint ``velocities`` and
    ``accelerations`` (same shape), per joint by ridge-regularised least squares; the Coulomb term's smoothing speed
    is the one of ``smoothing_speeds`` with the smallest total squared residual. A joint that did not move enough
    gets no damping, friction or armature (its report says so) rather than coefficients fitted to noise."""
    v, a, r = (np.asarray(values, dtype=float) for values in (velocities, accelerations, residuals))
    if v.ndim != 2 or v.shape != a.shape or v.shape != r.shape or v.shape[1] != len(joint_names):
        raise ConfigurationError(f'the fit needs samples × {len(joint_names)} velocities, accelerations and '
                                 f'residuals of one shape, got {v.shape}, {a.shape}, {r.shape}')
    if v.shape[0] < 10 or not (np.all(np.isfinite(v)) and np.all(np.isfinite(a)) and np.all(np.isfinite(r))):
        raise ConfigurationError(f'the fit needs at least 10 finite samples, got {v.shape[0]}')
    best = None
    for speed in smoothing_speeds:
        coefficients, after = _fit(v, a, r, speed)
        total = float(np.sum(after ** 2))
        if best is None or total < best[0]:
            best = (total, speed, coefficients, after)
    _, speed, coefficients, after = best
    moving = np.sqrt(np.mean(v ** 2, axis=0)) >= MIN_VELOCITY_RMS
    report = {'samples': int(v.shape[0]), 'rms_before_nm': np.sqrt(np.mean(r ** 2, axis=0)).round(6).tolist(),
              'rms_after_nm': np.sqrt(np.mean(after ** 2, axis=0)).round(6).tolist(),
              'not_excited': [name for name, moved in zip(joint_names, moving, strict=True) if not moved]}
    return JointResidual(joint_names, *coefficients.T, speed, report)


def _fit(v, a, r, speed):
    """Per joint: coefficients (offset, viscous, coulomb, armature) and the residual left, for one smoothing speed."""
    samples, joints = v.shape
    coefficients = np.zeros((joints, 4))
    after = np.empty_like(r)
    for j in range(joints):
        features = np.column_stack([np.ones(samples), v[:, j], np.tanh(v[:, j] / speed), a[:, j]])
        used = np.array([True, np.sqrt(np.mean(v[:, j] ** 2)) >= MIN_VELOCITY_RMS,
                         np.sqrt(np.mean(v[:, j] ** 2)) >= MIN_VELOCITY_RMS,
                         np.sqrt(np.mean(a[:, j] ** 2)) >= MIN_ACCELERATION_RMS])
        x = features[:, used]
        scale = np.sqrt(np.mean(x ** 2, axis=0))
        normalised = x / scale
        gram = normalised.T @ normalised
        solution = np.linalg.solve(gram + RIDGE * np.trace(gram) * np.eye(len(scale)), normalised.T @ r[:, j])
        coefficients[j, used] = solution / scale
        after[:, j] = r[:, j] - features @ coefficients[j]
    return coefficients, after


class ResidualRecorder:
    """Collects the joint-space residual of every control period (module docstring) from the states and commands
    of a run: ``record(q, dq, tau)`` once per step with the state and the command answering it."""

    def __init__(self, model, period: float):
        self.model, self.period = model, period
        self._previous = None  # (dq, tau, D, n) of the step before
        self.velocities, self.accelerations, self.residuals = [], [], []

    def record(self, q, dq, tau) -> None:
        q, dq, tau = (np.asarray(values, dtype=float) for values in (q, dq, tau))
        _, _, _, _, mass_inverse, nonlinear = self.model.control_terms(q, dq)
        previous = self._previous
        self._previous = (dq, tau, np.linalg.inv(mass_inverse), nonlinear)
        if previous is None:
            return
        dq0, tau0, mass0, nonlinear0 = previous
        acceleration = (dq - dq0) / self.period
        self.velocities.append(0.5 * (dq0 + dq))
        self.accelerations.append(acceleration)
        self.residuals.append(tau0 - mass0 @ acceleration - nonlinear0)

    @property
    def samples(self) -> int:
        return len(self.residuals)

    def fit(self, joint_names) -> JointResidual:
        return fit_joint_residual(joint_names, self.velocities, self.accelerations, self.residuals)


class Excitation:
    """The free-space motion of a calibration, added to the reference: each translation axis of the task moves by
    A w(s) sin(h_i w0 s), h = (1, 1.5, 2), w0 = 2 pi / period, under the window w(s) = sin^2(pi s / duration), so
    that it starts and ends at rest (position, velocity and acceleration continuous): the joints move both ways at
    several speeds, as they will while sliding."""

    HARMONICS = (1.0, 1.5, 2.0)

    def __init__(self, amplitude: float, duration: float, period: float, axes: int):
        for name, value in (('amplitude_m', amplitude), ('duration_s', duration), ('period_s', period)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f'calibration.{name} must be a finite number > 0, got {value!r}')
        self.amplitude, self.duration, self.period, self.axes = float(amplitude), float(duration), float(period), axes

    def offset(self, s: float):
        """(position, velocity, acceleration) of the motion at time s since its start (3 values each)."""
        if not 0.0 < s < self.duration:
            return (0.0,) * 3, (0.0,) * 3, (0.0,) * 3
        c = math.pi / self.duration
        window = math.sin(c * s) ** 2
        window_rate = c * math.sin(2.0 * c * s)
        window_acceleration = 2.0 * c * c * math.cos(2.0 * c * s)
        position, velocity, acceleration = [0.0] * 3, [0.0] * 3, [0.0] * 3
        for i in range(self.axes):
            w = 2.0 * math.pi * self.HARMONICS[i] / self.period
            sine, cosine = math.sin(w * s), math.cos(w * s)
            position[i] = self.amplitude * window * sine
            velocity[i] = self.amplitude * (window_rate * sine + window * w * cosine)
            acceleration[i] = self.amplitude * (window_acceleration * sine + 2.0 * window_rate * w * cosine
                                                - window * w * w * sine)
        return tuple(position), tuple(velocity), tuple(acceleration)

    def shape(self, reference: PoseSample, s: float) -> PoseSample:
        (p0, p1, p2), (v0, v1, v2), (a0, a1, a2) = self.offset(s)
        position, velocity, acceleration = reference.vectors
        return PoseSample((position[0] + p0, position[1] + p1, position[2] + p2),
                          (velocity[0] + v0, velocity[1] + v1, velocity[2] + v2),
                          (acceleration[0] + a0, acceleration[1] + a1, acceleration[2] + a2), reference.rotation)
