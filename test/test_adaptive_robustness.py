"""Robustness options of the adaptive law: the paper's law drifts under noise; sigma/projection don't."""

import math

import numpy as np
import pytest

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import AdaptiveLaw, AdaptiveRobustness, FourierBasis
from fc_impedance.core.parameters import PAPER_LYAPUNOV_Q
from fc_impedance.core.sampling import tolerated_delay_steps


def make_law(robustness=None, gamma=1e-3):
    """The paper's law with a faster adaptation (gamma 1e-3 instead of 0.1), so drift shows within 20 s."""
    weights = np.zeros((21, 2))
    weights[0] = [-30.0, 50.0]
    return AdaptiveLaw(TwoLinkArm(), TargetImpedance.paper(), FourierBasis(), gamma,
                       np.reshape(PAPER_LYAPUNOV_Q, (4, 4)), weights, robustness or AdaptiveRobustness())


def drive_with_constant_error(law, steps, error=0.02):
    """A persistent tracking error (as from an unmodelled force): the plain update law integrates it forever."""
    q = TwoLinkArm().inverse_kinematics([0.9, 1.0])
    reference = (0.9 - error, 1.0 - error, 0.0, 0.0, 0.0, 0.0)
    for k in range(steps):
        law.torque_scalars(k * 1e-3, q[0], q[1], 0.0, 0.0, reference, 0.0, 0.0)
        law.advance(1e-3)
    return np.linalg.norm(law.weights, axis=0)


def test_plain_law_drifts_under_a_persistent_error():
    """The constant basis term integrates the error; the plain law leaves the 3 x bound the robust laws keep."""
    norms = drive_with_constant_error(make_law(), 20000)
    assert norms.max() > 3.0 * 200.0


@pytest.mark.parametrize('kind', ['sigma', 'projection'])
def test_robust_laws_keep_weights_bounded(kind):
    bound = 200.0
    norms = drive_with_constant_error(make_law(AdaptiveRobustness(kind, bound=bound, sigma=5.0)), 20000)
    limit = bound if kind == 'projection' else 3.0 * bound  # sigma: bounded, settles beyond the switching bound
    assert np.all(norms <= limit + 1e-9)


def test_sigma_modification_is_the_paper_law_inside_the_bound():
    plain, sigma = make_law(), make_law(AdaptiveRobustness('sigma', bound=500.0))
    np.testing.assert_array_equal(drive_with_constant_error(plain, 200), drive_with_constant_error(sigma, 200))


def test_bad_robustness_options_are_refused():
    for kwargs in ({'kind': 'leaky'}, {'kind': 'sigma', 'bound': -1.0}, {'kind': 'sigma', 'sigma': math.nan}):
        with pytest.raises(ConfigurationError):
            AdaptiveRobustness(**kwargs)


def test_tolerated_delay_matches_the_measured_divergence():
    """The sampled loop's delay limit (test_sampling.py): at 1 kHz one period of delay still matches the paper, two
    periods diverge."""
    arm = TwoLinkArm()
    mass = arm.apparent_mass(arm.inverse_kinematics([0.95, 1.0]))
    impedance = TargetImpedance.paper()
    assert tolerated_delay_steps(impedance, 1e-3, wall_stiffness=5e4, apparent_mass=mass) == 1
    assert tolerated_delay_steps(impedance, 1e-3 / 4, wall_stiffness=5e4, apparent_mass=mass) >= 4
    assert tolerated_delay_steps(impedance, 4e-3) == -1
