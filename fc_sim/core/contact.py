"""The environment of section 5: a smooth vertical wall x = position_x, a spring (and optional damper) in x only."""

from dataclasses import dataclass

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

    def force_scalars(self, x: float, vx: float) -> float:
        """Normal force Fx (N) for end-effector x (m) and x' (m/s); Fy is always 0."""
        penetration = x - self.position_x
        if penetration <= 0.0:
            return 0.0
        force = self.stiffness * penetration + self.damping * vx
        return force if force > 0.0 else 0.0
