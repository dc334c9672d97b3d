"""Reference trajectories x_d(t) with their first two derivatives (section 5 uses a circle)."""

import math
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.validation import as_vector, positive_float


@dataclass(frozen=True)
class ReferenceSample:
    """Desired position, velocity and acceleration at one instant (numpy interface)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class Reference:
    """Base of the references: ``sample_scalars(t)`` for the loop, ``sample(t)`` for everything else."""

    def sample_scalars(self, t: float):
        """(x_d, y_d, x_d', y_d', x_d'', y_d'') at time t as floats."""
        raise NotImplementedError

    def sample(self, t: float) -> ReferenceSample:
        xd, yd, vx, vy, ax, ay = self.sample_scalars(float(t))
        return ReferenceSample(np.array([xd, yd]), np.array([vx, vy]), np.array([ax, ay]))


class CircleReference(Reference):
    """x_d = c + r [sin(w t + phi), -cos(w t + phi)], w = 2 pi / period.

    With the paper's centre (0.8, 1.0), radius 0.2 and phase 0, it starts at (0.8, 0.8) at the bottom of the circle
    and runs counter-clockwise, reaching the wall side (x = 1.0) at t = period / 4.
    """

    def __init__(self, center=(0.8, 1.0), radius=0.2, period=10.0, start_phase=0.0):
        self.center = as_vector(center, 2, 'reference center')
        self.radius = positive_float(radius, 'reference radius')
        self.period = positive_float(period, 'reference period')
        try:
            self.start_phase = float(start_phase)
        except (TypeError, ValueError):
            raise ConfigurationError(f'reference start_phase must be a number, got {start_phase!r}') from None
        if not math.isfinite(self.start_phase):
            raise ConfigurationError(f'reference start_phase must be finite, got {start_phase!r}')
        self.omega = 2.0 * math.pi / self.period
        self._cx, self._cy = float(self.center[0]), float(self.center[1])

    def sample_scalars(self, t):
        w, r = self.omega, self.radius
        s, c = math.sin(w * t + self.start_phase), math.cos(w * t + self.start_phase)
        return (self._cx + r * s, self._cy - r * c, r * w * c, r * w * s, -r * w * w * s, r * w * w * c)


class FixedPointReference(Reference):
    """Hold a point: zero velocity and acceleration."""

    def __init__(self, position):
        self.position = as_vector(position, 2, 'reference position')
        self._x, self._y = float(self.position[0]), float(self.position[1])

    def sample_scalars(self, t):
        return (self._x, self._y, 0.0, 0.0, 0.0, 0.0)


def make_reference(kind: str, **parameters) -> Reference:
    """Build a reference by name: 'circle' (center, radius, period, start_phase) or 'fixed_point' (position)."""
    if kind == 'circle':
        return CircleReference(**{k: parameters[k] for k in ('center', 'radius', 'period', 'start_phase')
                                  if k in parameters})
    if kind == 'fixed_point':
        return FixedPointReference(parameters.get('position', parameters.get('center')))
    raise ConfigurationError(f"unknown reference kind {kind!r}; use 'circle' or 'fixed_point'")

