"""Is the sampled loop stable? The paper's closed loop is continuous; a digital controller with zero-order hold is not.

Model (per Cartesian axis, after the computed-torque law has made the arm a double integrator):
    continuous plant   e'' = u(t) - (k_w / m) e          (the wall spring acts continuously; k_w = 0 in free space)
    sampled law        u(t) = -(B e'_j + K e_j) / M + c_F k_w e_j,   j = k - delay, held for one period T
where m is the arm's apparent mass along the wall normal and c_F the force-feedback gain of the law:
    Hogan (eq. 10): the measured force enters the command as (1/m - 1/M) F_j;  force-cancel / adaptive: c_F = 0.
The loop is stable when the spectral radius rho of the one-period map (``delay`` past states stacked) is < 1;
the margin asks -ln(rho)/T >= DEFAULT_MIN_DECAY_RATE.
With the paper's gains (M 0.15, B 100, K 3000, fast pole at -635 rad/s) it is stable at 500 Hz and 1 kHz and
diverges at 250 Hz; at 1 kHz one period of delay is stable and two are not (test/test_sampling.py).
"""

import math
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import UnstableSamplingError

#: Required margin, as a decay rate (1/s): the slowest sampled mode must shrink at least like exp(-rate t).
#: A rate, not a bound on the spectral radius, so that the margin means the same at every control rate and a soft
#: impedance (slow but well-damped) is not mistaken for an unstable one.
DEFAULT_MIN_DECAY_RATE = 1.0


@dataclass(frozen=True)
class SampledStability:
    spectral_radius: float
    worst_case: str
    period: float

    @property
    def decay_rate(self) -> float:
        """-ln(rho) / T (1/s): positive when stable."""
        return -math.log(self.spectral_radius) / self.period if self.spectral_radius > 0.0 else math.inf

    def is_stable(self, min_decay_rate: float = DEFAULT_MIN_DECAY_RATE) -> bool:
        return self.decay_rate >= min_decay_rate


def zero_order_hold(spring: float, period: float):
    """(Φ, Γ) of e'' = u - spring e over one period with u held: the exact discretisation, in closed form (the
    oscillator's; a double integrator at spring 0). Equal to the augmented exponential expm([[A, b], [0, 0]] T)
    (test_sampling.py), without the cost of scipy's expm for a 3 × 3 matrix."""
    if spring > 0.0:
        w = math.sqrt(spring)
        c, s = math.cos(w * period), math.sin(w * period)
        phi = np.array([[c, s / w], [-w * s, c]])
        half = math.sin(0.5 * w * period)
        gamma = np.array([[2.0 * half * half / spring], [s / w]])  # 1 - cos without its cancellation
    else:
        phi = np.array([[1.0, period], [0.0, 1.0]])
        gamma = np.array([[0.5 * period * period], [period]])
    return phi, gamma


def _axis_radius(inertia, damping, stiffness, period, wall_stiffness, apparent_mass, force_gain, delay):
    phi, gamma = zero_order_hold(wall_stiffness / apparent_mass, period)
    gain = np.array([[-stiffness / inertia + force_gain * wall_stiffness, -damping / inertia]])
    size = 2 * (delay + 1)
    closed = np.zeros((size, size))
    closed[:2, :2] = phi
    closed[:2, 2 * delay:2 * delay + 2] += gamma @ gain
    for j in range(delay):  # shift register of past states
        closed[2 * (j + 1):2 * (j + 2), 2 * j:2 * j + 2] = np.eye(2)
    return float(np.max(np.abs(np.linalg.eigvals(closed))))


def sampled_stability(impedance, period: float, delay_steps: int = 0, wall_stiffness: float = 0.0,
                      apparent_mass: float = 1.0, force_feedback: bool = False,
                      law_inertia=None) -> SampledStability:
    """Worst spectral radius over both axes, in free space and (if ``wall_stiffness`` > 0) in contact.

    ``period`` is the control period (s), ``delay_steps`` whole periods between state and command,
    ``apparent_mass`` the mass the wall spring sees along its normal, 1 / (D_x^-1)_xx
    (``TwoLinkArm.apparent_mass``), and ``force_feedback`` whether the law feeds the measured force back (Hogan).
    Uses the diagonal of M, B, K (the paper's impedances are diagonal). ``law_inertia`` (per axis) replaces M in the
    law's gains where the law does not divide by M: the adaptive law (14) commands the force -B e' - K e, which the
    arm's own apparent mass turns into an acceleration, so pass the arm's apparent masses for it.
    """
    inertia, damping, stiffness = (np.diag(m) for m in (impedance.inertia, impedance.damping, impedance.stiffness))
    if law_inertia is not None:
        inertia = np.asarray(law_inertia, dtype=float)
    worst = (0.0, '')
    cases = [('free space', 0.0)] + ([('contact', float(wall_stiffness))] if wall_stiffness > 0.0 else [])
    for axis in range(len(inertia)):
        for label, k_w in cases:
            if axis >= 1 and k_w > 0.0:
                continue  # the wall acts along x only (the first task axis)
            force_gain = (1.0 / apparent_mass - 1.0 / inertia[axis]) if force_feedback else 0.0
            radius = _axis_radius(inertia[axis], damping[axis], stiffness[axis], period, k_w, apparent_mass,
                                  force_gain, delay_steps)
            if radius > worst[0]:
                worst = (radius, f"{('x', 'y', 'z', 'rx', 'ry', 'rz')[axis]} axis, {label}")
    return SampledStability(*worst, period=float(period))


def require_sampled_stability(impedance, period: float, min_decay_rate: float = DEFAULT_MIN_DECAY_RATE,
                              **kwargs) -> SampledStability:
    """``sampled_stability`` that raises UnstableSamplingError, with the reason, when the margin is not met."""
    result = sampled_stability(impedance, period, **kwargs)
    if not result.is_stable(min_decay_rate):
        delay = kwargs.get('delay_steps', 0)
        raise UnstableSamplingError(
            f'control at {1.0 / period:.6g} Hz{f" with {delay} period(s) of delay" if delay else ""} is too slow '
            f'for the target impedance (fastest pole {abs(impedance.poles()[-1].real):.0f} rad/s): the sampled '
            f'loop has spectral radius {result.spectral_radius:.4f} ({result.worst_case}), decay rate '
            f'{result.decay_rate:.3g}/s, needs >= {min_decay_rate:g}/s.'
            ' Raise the control rate, or soften K/B relative to M')
    return result


def tolerated_delay_steps(impedance, period: float, max_steps: int = 10,
                          min_decay_rate: float = DEFAULT_MIN_DECAY_RATE, **kwargs) -> int:
    """Largest whole number of control periods of state-to-command delay that keeps the margin (-1: not even 0).

    With the paper's gains at 1 kHz this is 1 for force-cancel (2 ms diverges, test/test_sampling.py): the controller
    compares the age of the state it acts on against it.
    """
    tolerated = -1
    for delay in range(max_steps + 1):
        if not sampled_stability(impedance, period, delay_steps=delay, **kwargs).is_stable(min_decay_rate):
            break
        tolerated = delay
    return tolerated
