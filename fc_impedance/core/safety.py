"""Output safety of the controller: effort saturation and an optional rate limit, applied to every command.

libfranka's bar: never command a non-finite torque, bound the torque and its rate. ``EffortLimiter.limit`` raises
NonFiniteError on NaN/inf (the caller goes to its safe state instead of publishing), clips each joint to its limit
and, when ``max_rate`` > 0, limits the change per period to max_rate · dt.

It works on plain floats: for the two to seven joints of the arms here a Python loop over floats costs less than
numpy's call overhead (np.clip alone costs more than the whole limit for seven joints), and its output is what a
command message and a plant step take.
"""

import math
from operator import le

import numpy as np

from fc_impedance.core.errors import NonFiniteError
from fc_impedance.core.validation import non_negative_float


class EffortLimiter:
    """Per-joint |tau_i| <= limits[i] (N m) and |tau_i - previous_i| <= max_rate · dt (N m/s; 0 disables)."""

    def __init__(self, limits=(1000.0, 1000.0), max_rate: float = 0.0):
        try:
            values = tuple(float(limit) for limit in limits)
        except (TypeError, ValueError):
            raise NonFiniteError(f'effort limits must be numbers, one per joint, got {limits!r}') from None
        if not values or not all(math.isfinite(limit) and limit > 0.0 for limit in values):
            raise NonFiniteError(f'effort limits must be > 0 N m and finite, one per joint, got {list(values)}')
        self.limits = values
        self.max_rate = non_negative_float(max_rate, 'max effort rate')
        self.previous = None
        self.saturated = False  # last command was clipped by the limits or the rate
        self.saturation_count = 0

    @property
    def joints(self) -> int:
        return len(self.limits)

    def reset(self) -> None:
        """Forget the previous command (after a stop: the rate limit restarts from the first new command)."""
        self.previous = None

    def limit(self, tau, dt: float) -> tuple:
        """The command to send (a tuple of floats) for the law's ``tau`` (a tuple, an array or any sequence of one
        value per joint); raises NonFiniteError if the law produced NaN/inf or the wrong number of values."""
        values = tau.tolist() if isinstance(tau, np.ndarray) else tau
        limits = self.limits
        if len(values) != len(limits):
            raise NonFiniteError(f'the law produced {len(values)} torques for {len(limits)} joints')
        # |tau_i| <= limit_i for every joint (False for NaN): as is, else clipped or refused (rare). Builtins only,
        # where a Python loop over the joints costs more than the check is worth.
        if all(map(le, map(abs, values), limits)):
            out, saturated = tuple(values), False
        else:
            out, saturated = self._clipped(values)
        previous = self.previous
        if self.max_rate > 0.0 and previous is not None:
            step = self.max_rate * dt
            rated = tuple(min(max(value, before - step), before + step)
                          for value, before in zip(out, previous, strict=True))
            saturated = saturated or rated != out
            out = rated
        self.saturated = saturated
        self.saturation_count += saturated
        self.previous = out
        return out

    def _clipped(self, values) -> tuple:
        """(each value clipped to its joint's limit, True); NonFiniteError for NaN/inf."""
        out = []
        for value, limit in zip(values, self.limits, strict=True):
            if not -limit <= value <= limit:
                if not math.isfinite(value):
                    raise NonFiniteError(f'the control law produced a non-finite torque {list(values)}; not sent')
                value = limit if value > 0.0 else -limit
            out.append(value)
        return tuple(out), True
