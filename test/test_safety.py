"""Effort limiting: clip per joint, optional rate limit, never pass a non-finite torque."""

import math

import numpy as np
import pytest

from fc_impedance.core.builders import effort_limiter_from_parameters
from fc_impedance.core.errors import ConfigurationError, NonFiniteError
from fc_impedance.core.parameters import CONTROLLER_SPECS, resolve_parameters
from fc_impedance.core.safety import EffortLimiter


def test_clips_each_joint_to_its_limit_and_counts_it():
    limiter = EffortLimiter((10.0, 5.0))
    assert limiter.limit((3.0, -2.0), 1e-3) == (3.0, -2.0) and not limiter.saturated
    assert limiter.limit((30.0, -7.0), 1e-3) == (10.0, -5.0) and limiter.saturated
    assert limiter.saturation_count == 1


def test_takes_any_sequence_of_one_value_per_joint_and_returns_floats():
    limiter = EffortLimiter([87.0] * 4 + [12.0] * 3)
    out = limiter.limit(np.array([100.0, -100.0, 1.0, 2.0, 13.0, -13.0, 0.5]), 1e-3)
    assert out == (87.0, -87.0, 1.0, 2.0, 12.0, -12.0, 0.5) and all(type(v) is float for v in out)
    with pytest.raises(NonFiniteError, match='6 torques for 7 joints'):
        limiter.limit([0.0] * 6, 1e-3)


def test_any_torque_is_clipped_joint_by_joint_or_refused_as_a_plain_loop_would():
    """Against a clip written here (no rate limit): values inside the smallest limit, between the limits, beyond
    them, at them, signed zeros, NaN and infinities in every position."""
    rng = np.random.default_rng(7)
    limits = (87.0, 87.0, 12.0, 40.0)
    specials = [0.0, -0.0, 12.0, -12.0, 87.0, 87.000001, math.nan, math.inf, -math.inf, 1e308]
    for _ in range(3000):
        tau = [float(rng.choice(specials)) if rng.random() < 0.2 else float(rng.uniform(-120.0, 120.0))
               for _ in limits]
        limiter = EffortLimiter(limits)
        if not all(math.isfinite(value) for value in tau) and any(
                not -limit <= value <= limit for value, limit in zip(tau, limits, strict=True)):
            with pytest.raises(NonFiniteError):
                limiter.limit(tau, 0.001)
            continue
        expected = tuple(min(max(value, -limit), limit) for value, limit in zip(tau, limits, strict=True))
        out = limiter.limit(tau, 0.001)
        assert out == expected and all(type(value) is float for value in out), (tau, out)
        assert [math.copysign(1.0, v) for v in out] == [math.copysign(1.0, v) for v in expected]
        assert limiter.saturated == (expected != tuple(tau)), tau


def test_rate_limit_bounds_the_change_per_period_and_restarts_after_reset():
    limiter = EffortLimiter((100.0, 100.0), max_rate=1000.0)  # 1 N m per 1 ms period
    limiter.limit((0.0, 0.0), 1e-3)
    assert limiter.limit((50.0, -50.0), 1e-3) == pytest.approx((1.0, -1.0))
    limiter.reset()
    assert limiter.limit((50.0, -50.0), 1e-3) == (50.0, -50.0)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_torque_is_refused(bad):
    with pytest.raises(NonFiniteError, match='non-finite'):
        EffortLimiter().limit((bad, 0.0), 1e-3)


def test_bad_limit_parameters_are_refused_with_the_reason():
    params = resolve_parameters(CONTROLLER_SPECS, {'effort_limits': [10.0, 5.0, 3.0]}, 'impedance_controller')
    with pytest.raises(ConfigurationError, match='one limit per joint'):
        effort_limiter_from_parameters(params, 2)
    params = resolve_parameters(CONTROLLER_SPECS, {'effort_limits': [10.0, -1.0]}, 'impedance_controller')
    with pytest.raises(ConfigurationError, match='> 0'):
        effort_limiter_from_parameters(params, 2)
    params = resolve_parameters(CONTROLLER_SPECS, {'effort_limits': [10.0]}, 'impedance_controller')
    assert effort_limiter_from_parameters(params, 2).limits == (10.0, 10.0)  # one value: every joint
