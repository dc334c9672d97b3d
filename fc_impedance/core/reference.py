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



# ---- 3-D references for any arm (task spaces of fc_impedance.core.task_space) -----------------------------------
#: The orientation most references hold (the paper's arm's tool turns freely in its plane: planar_xy ignores it).
IDENTITY_ROTATION = np.eye(3)
IDENTITY_ROTATION.setflags(write=False)


class PoseSample:
    """Desired tool position (3), velocity (3), acceleration (3) in the base frame, and the orientation (3×3) held.

    Built from the floats a message or a path gives (``vectors``), the arrays made only when a law asks for them:
    the paper's closed-form laws read the floats, and three small arrays per step would cost them a few per cent."""

    __slots__ = ('vectors', 'rotation', '_arrays')

    def __init__(self, position, velocity, acceleration, rotation=None):
        self.vectors = (position, velocity, acceleration)
        self.rotation = IDENTITY_ROTATION if rotation is None else rotation
        self._arrays = None

    def _array(self, index: int) -> np.ndarray:
        if self._arrays is None:
            self._arrays = tuple(np.asarray(vector, dtype=float) for vector in self.vectors)
        return self._arrays[index]

    @property
    def position(self) -> np.ndarray:
        return self._array(0)

    @property
    def velocity(self) -> np.ndarray:
        return self._array(1)

    @property
    def acceleration(self) -> np.ndarray:
        return self._array(2)


def _pose_sample(position, velocity, acceleration, rotation):
    return PoseSample(position, velocity, acceleration, rotation)


class PoseReference:
    """A tool position path in 3-D with an orientation held: ``sample_pose(t)`` gives a PoseSample."""

    def __init__(self, path, rotation=None):
        self.path = path
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        self._quaternion = None  # the rotation's, once asked for

    def sample_pose(self, t: float):
        position, velocity, acceleration = self.path(float(t))
        return _pose_sample(position, velocity, acceleration, self.rotation)

    def sample_pose_tuples(self, t: float):
        """(position, velocity, acceleration) at time t as tuples of floats, equal to ``sample_pose``'s arrays bit for
        bit: the trajectory node's per-tick path, without an array or a PoseSample per sample."""
        return self.path.tuples(float(t))

    @property
    def quaternion(self) -> tuple:
        """The held orientation as a unit quaternion (x, y, z, w), as a reference message carries it."""
        if self._quaternion is None:
            if np.array_equal(self.rotation, IDENTITY_ROTATION):
                self._quaternion = (0.0, 0.0, 0.0, 1.0)
            else:
                import pinocchio as pin
                self._quaternion = tuple(pin.Quaternion(self.rotation).coeffs().tolist())
        return self._quaternion

    def sample_message(self, t: float):
        """(position, quaternion, velocity, acceleration) at time t as tuples of floats: what the trajectory node
        publishes and the offline runner hands the controller, so that both take the same path."""
        position, velocity, acceleration = self.path.tuples(float(t))
        quaternion = self._quaternion
        return position, self.quaternion if quaternion is None else quaternion, velocity, acceleration


class CirclePath3D:
    """p = c + r (sin th u - cos th w), th = w t + phase: the paper's circle (c, r, phase) in the plane normal to n.

    u is the base frame's x axis projected onto the plane (its y axis if x is normal to it), w = n × u. For the
    paper's plane (n = z) u = x and w = y, so this is CircleReference with z = 0."""

    def __init__(self, center, normal, radius, period, start_phase=0.0):
        self.center = as_vector(center, 3, 'reference center')
        normal = as_vector(normal, 3, 'reference normal')
        if np.linalg.norm(normal) < 1e-9:
            raise ConfigurationError(f'reference normal must not be zero, got {normal.tolist()}')
        normal = normal / np.linalg.norm(normal)
        axis = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
        if np.linalg.norm(axis) < 1e-6:
            axis = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
        self.u = axis / np.linalg.norm(axis)
        self.w = np.cross(normal, self.u)
        self.normal = normal
        planar = CircleReference((0.0, 0.0), radius, period, start_phase)
        self.radius, self.period, self.start_phase, self.omega = (planar.radius, planar.period, planar.start_phase,
                                                                  planar.omega)
        self._planar = planar
        self._scalars = None  # (centre, u, w) as float tuples, for tuples()

    def __call__(self, t):
        a, b, va, vb, aa, ab = self._planar.sample_scalars(t)
        u, w = self.u, self.w
        return self.center + a * u + b * w, va * u + vb * w, aa * u + ab * w

    def tuples(self, t):
        """``self(t)`` as tuples: the same float operations in the same order, so the same bits."""
        a, b, va, vb, aa, ab = self._planar.sample_scalars(t)
        if self._scalars is None:
            self._scalars = (tuple(self.center.tolist()), tuple(self.u.tolist()), tuple(self.w.tolist()))
            self._in_xy_plane = self._scalars[1:] == ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        if self._in_xy_plane:  # the paper's plane: the products by 1 and 0 change no value
            c0, c1, c2 = self._scalars[0]
            return (c0 + a, c1 + b, c2), (va, vb, 0.0), (aa, ab, 0.0)
        (c0, c1, c2), (u0, u1, u2), (w0, w1, w2) = self._scalars
        return ((c0 + a * u0 + b * w0, c1 + a * u1 + b * w1, c2 + a * u2 + b * w2),
                (va * u0 + vb * w0, va * u1 + vb * w1, va * u2 + vb * w2),
                (aa * u0 + ab * w0, aa * u1 + ab * w1, aa * u2 + ab * w2))


class FixedPath3D:
    def __init__(self, position):
        self.position = as_vector(position, 3, 'reference position')

    def __call__(self, t):
        return self.position, np.zeros(3), np.zeros(3)

    def tuples(self, t):
        return tuple(self.position.tolist()), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


class SlidePath3D:
    """p = start + u s(t): rest until ``start_time``, then ``distance`` along the unit direction u and back, each way
    a trapezoidal speed profile (``speed``, ``acceleration``; a triangle when the distance is too short to reach
    the speed), with ``hold`` seconds at the far end. The sliding of a tool pressed on a surface."""

    def __init__(self, start, direction, distance, speed, acceleration, start_time=0.0, hold=0.0):
        self.start = as_vector(start, 3, 'slide start (center)')
        direction = as_vector(direction, 3, 'slide direction')
        if np.linalg.norm(direction) < 1e-9:
            raise ConfigurationError(f'slide direction must not be zero, got {direction.tolist()}')
        self.direction = direction / np.linalg.norm(direction)
        self.distance = positive_float(distance, 'slide distance_m')
        self.acceleration = positive_float(acceleration, 'slide acceleration_mps2')
        self.peak_speed = min(positive_float(speed, 'slide speed_mps'), math.sqrt(self.distance * self.acceleration))
        for name, value in (('start_s', start_time), ('hold_s', hold)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ConfigurationError(f'slide {name} must be a finite number >= 0, got {value!r}')
        self.start_time, self.hold = float(start_time), float(hold)
        self._ramp = self.peak_speed / self.acceleration                      # time to reach the speed
        self.move_time = 2.0 * self._ramp + (self.distance - self.peak_speed * self._ramp) / self.peak_speed
        self.end_time = self.start_time + 2.0 * self.move_time + self.hold
        self._scalars = (tuple(self.start.tolist()), tuple(self.direction.tolist()))

    def _move(self, tau: float):
        """(s, s', s'') of one move of ``distance`` at time tau since it began (0 <= tau <= move_time)."""
        a, v, ramp, total = self.acceleration, self.peak_speed, self._ramp, self.move_time
        if tau < ramp:
            return 0.5 * a * tau * tau, a * tau, a
        if tau < total - ramp:
            return 0.5 * v * ramp + v * (tau - ramp), v, 0.0
        left = total - tau
        return self.distance - 0.5 * a * left * left, a * left, -a

    def scalars(self, t: float):
        """(s, s', s'') along the direction at time t."""
        tau = t - self.start_time
        if tau <= 0.0:
            return 0.0, 0.0, 0.0
        if tau < self.move_time:
            return self._move(tau)
        tau -= self.move_time
        if tau < self.hold:
            return self.distance, 0.0, 0.0
        tau -= self.hold
        if tau < self.move_time:
            s, v, a = self._move(tau)
            return self.distance - s, -v, -a
        return 0.0, 0.0, 0.0

    def sliding(self, t: float) -> bool:
        """True while the path moves (between the rests)."""
        return self.scalars(t)[1] != 0.0

    def tuples(self, t):
        s, v, a = self.scalars(float(t))
        (c0, c1, c2), (u0, u1, u2) = self._scalars
        return (c0 + s * u0, c1 + s * u1, c2 + s * u2), (v * u0, v * u1, v * u2), (a * u0, a * u1, a * u2)

    def __call__(self, t):
        return tuple(np.array(values) for values in self.tuples(t))


class PlanarPath(Reference):
    """The x-y part of a 3-D path, as the paper's planar references (for the analyses of its plane)."""

    def __init__(self, path):
        self.path = path

    def sample_scalars(self, t):
        (x, y, _), (vx, vy, _), (ax, ay, _) = self.path.tuples(t)
        return x, y, vx, vy, ax, ay
