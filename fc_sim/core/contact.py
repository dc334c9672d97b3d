"""The environment of section 5: a smooth vertical wall x = position_x, a spring (and optional damper) in x only."""

from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.validation import non_negative_float


@dataclass(frozen=True)
class Wall:
    """Wall x = ``position_x`` (m), approached from x < position_x.

    ``force_scalars`` returns the force the arm exerts on the wall (F_ext of eq. 8): [k d + c x', 0] while the
    penetration d = x - position_x is positive, never pulling (clipped at 0 when the damper would pull). Smooth wall:
    no tangential force.
    """

    position_x: float = 0.95
    stiffness: float = 5.0e4
    damping: float = 0.0

    def __post_init__(self):
        try:
            object.__setattr__(self, 'position_x', float(self.position_x))
        except (TypeError, ValueError):
            raise ConfigurationError(f'wall position_x must be a number, got {self.position_x!r}') from None
        if self.position_x != self.position_x or abs(self.position_x) == float('inf'):
            raise ConfigurationError(f'wall position_x must be finite, got {self.position_x!r}')
        try:
            object.__setattr__(self, 'stiffness', non_negative_float(self.stiffness, 'wall stiffness'))
            object.__setattr__(self, 'damping', non_negative_float(self.damping, 'wall damping'))
        except ValueError as error:
            raise ConfigurationError(str(error)) from None

    @classmethod
    def from_plane(cls, plane: 'PlaneWall') -> 'Wall':
        """The paper's wall from a plane wall, whose normal must be +x and which must be smooth."""
        if not np.allclose(plane.normal, (1.0, 0.0, 0.0)):
            raise ConfigurationError(f"the paper's closed-form arm needs the wall normal [1, 0, 0] (a wall x = "
                                     f'const), got {list(plane.normal)}; give a robot_description_file for other walls')
        if plane.friction > 0.0:
            raise ConfigurationError('the builtin engine models a smooth wall only (wall.friction = 0); use engine '
                                     'mujoco for friction')
        return cls(plane.point[0], plane.stiffness, plane.damping)

    def force_scalars(self, x: float, vx: float) -> float:
        """Normal force Fx (N) for end-effector x (m) and x' (m/s); Fy is always 0."""
        penetration = x - self.position_x
        if penetration <= 0.0:
            return 0.0
        force = self.stiffness * penetration + self.damping * vx
        return force if force > 0.0 else 0.0


@dataclass(frozen=True)
class PlaneWall:
    """A wall as a plane in the robot's base frame: the half-space (p - point) . normal > 0 is inside the wall.

    ``normal`` (unit, normalised here) points from free space into the wall; the arm approaches from the side
    -normal. A contact point p on the tool that penetrates by d = (p - point) . normal > 0 meets the force
    F = n max(0, k d + c v_n) (+ friction, if an engine models it) that the arm exerts *on the wall*: F_ext of
    eq. (8), in the base frame. The paper's wall is PlaneWall(point=(0.95, 0, 0), normal=(1, 0, 0)) in base_link.
    ``friction`` is a Coulomb coefficient; the builtin plant's wall is smooth and refuses friction > 0.
    """

    point: tuple = (0.95, 0.0, 0.0)
    normal: tuple = (1.0, 0.0, 0.0)
    stiffness: float = 5.0e4
    damping: float = 0.0
    friction: float = 0.0

    def __post_init__(self):
        try:
            point = np.asarray(self.point, dtype=float)
            normal = np.asarray(self.normal, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f'wall point and normal must be 3 numbers each, got {self.point!r}, '
                                     f'{self.normal!r}') from None
        if point.shape != (3,) or normal.shape != (3,) or not (np.all(np.isfinite(point))
                                                               and np.all(np.isfinite(normal))):
            raise ConfigurationError(f'wall point and normal must be 3 finite numbers each, got '
                                     f'{np.asarray(self.point).tolist()}, {np.asarray(self.normal).tolist()}')
        length = float(np.linalg.norm(normal))
        if length < 1e-9:
            raise ConfigurationError(f'wall normal must not be zero, got {normal.tolist()}')
        object.__setattr__(self, 'point', tuple(float(v) for v in point))
        object.__setattr__(self, 'normal', tuple(float(v) for v in normal / length))
        try:
            for name in ('stiffness', 'damping', 'friction'):
                object.__setattr__(self, name, non_negative_float(getattr(self, name), f'wall {name}'))
        except ValueError as error:
            raise ConfigurationError(str(error)) from None

    def penetration(self, position) -> float:
        """Signed depth (m) of a base-frame point inside the wall (> 0 in contact)."""
        p = position
        n, o = self.normal, self.point
        return (p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]

    def normal_force(self, position, velocity) -> float:
        """Magnitude (N) of the smooth wall's force along ``normal`` for a point's position and velocity."""
        depth = self.penetration(position)
        if depth <= 0.0:
            return 0.0
        n = self.normal
        force = self.stiffness * depth + self.damping * (velocity[0] * n[0] + velocity[1] * n[1]
                                                         + velocity[2] * n[2])
        return force if force > 0.0 else 0.0

    def force(self, position, velocity) -> np.ndarray:
        """The smooth wall's force on the wall (N, base frame, 3-vector) for a contact point's position/velocity."""
        return self.normal_force(position, velocity) * np.asarray(self.normal)
