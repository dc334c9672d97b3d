"""Output safety of the controller: effort saturation and an optional rate limit, applied to every command.

libfranka's bar: never command a non-finite torque, bound the torque and its rate. ``EffortLimiter.limit`` raises
NonFiniteError on NaN/inf (the caller goes to its safe state instead of publishing), clips each joint to its limit
and, when ``max_rate`` > 0, limits the change per period to max_rate · dt.
"""

import math

import numpy as np

from fc_impedance.core.errors import NonFiniteError
from fc_impedance.core.validation import as_vector, non_negative_float


class EffortLimiter:
    """Per-joint |tau_i| <= limits[i] (N m) and |tau_i - previous_i| <= max_rate · dt (N m/s; 0 disables)."""

    def __init__(self, limits=(1000.0, 1000.0), max_rate: float = 0.0):
        limits = as_vector(limits, 2, 'effort limits')
        if (limits <= 0.0).any():
            raise NonFiniteError(f'effort limits must be > 0 N m, got {limits.tolist()}')
        self.limit1, self.limit2 = (float(v) for v in limits)
        self.max_rate = non_negative_float(max_rate, 'max effort rate')
        self.previous = None
        self.saturated = False  # last command was clipped by the limits or the rate
        self.saturation_count = 0

    def reset(self) -> None:
        """Forget the previous command (after a stop: the rate limit restarts from the first new command)."""
        self.previous = None

    def limit(self, tau1: float, tau2: float, dt: float):
        """The command to send for the law's (tau1, tau2); raises NonFiniteError if the law produced NaN/inf."""
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            raise NonFiniteError(f'the control law produced a non-finite torque [{tau1}, {tau2}]; not sent')
        out1 = min(max(tau1, -self.limit1), self.limit1)
        out2 = min(max(tau2, -self.limit2), self.limit2)
        if self.max_rate > 0.0 and self.previous is not None:
            step = self.max_rate * dt
            p1, p2 = self.previous
            out1 = min(max(out1, p1 - step), p1 + step)
            out2 = min(max(out2, p2 - step), p2 + step)
        self.saturated = out1 != tau1 or out2 != tau2
        self.saturation_count += self.saturated
        self.previous = (out1, out2)
        return out1, out2


class JointEffortLimiter:
    """EffortLimiter for any number of joints, over arrays: |tau_i| <= limits[i], optional rate limit."""

    def __init__(self, limits, max_rate: float = 0.0):
        limits = np.asarray(limits, dtype=float)
        if limits.ndim != 1 or limits.size == 0 or not np.all(np.isfinite(limits)) or (limits <= 0.0).any():
            raise NonFiniteError(f'effort limits must be finite and > 0 N m, one per joint, got {limits.tolist()}')
        self.limits = limits
        self._negative_limits = -limits
        self.max_rate = non_negative_float(max_rate, 'max effort rate')
        self.previous = None
        self.saturated = False
        self.saturation_count = 0

    def reset(self) -> None:
        self.previous = None

    def limit_array(self, tau, dt: float) -> np.ndarray:
        """The command to send for the law's tau; raises NonFiniteError if the law produced NaN/inf.

        Runs every period: np.minimum/np.maximum into one array, not np.clip (whose Python wrapper costs more than
        the whole limit for seven joints)."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != self.limits.shape:
            raise NonFiniteError(f'the law produced {tau.size} torques for {self.limits.size} joints')
        if not np.isfinite(tau).all():
            raise NonFiniteError(f'the control law produced a non-finite torque {tau.tolist()}; not sent')
        out = np.minimum(tau, self.limits)
        np.maximum(out, self._negative_limits, out=out)
        if self.max_rate > 0.0 and self.previous is not None:
            step = self.max_rate * dt
            np.minimum(out, self.previous + step, out=out)
            np.maximum(out, self.previous - step, out=out)
        self.saturated = bool((out != tau).any())
        self.saturation_count += self.saturated
        self.previous = out
        return out
