"""Sampled (zero-order-hold) stability of the impedance loop: rate and delay limits."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, UnstableSamplingError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.sampling import require_sampled_stability, sampled_stability
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
PAPER = TargetImpedance.paper()
WALL_STIFFNESS = 5.0e4


@pytest.fixture(scope='module')
def wall_mass():
    arm = TwoLinkArm()
    return arm.apparent_mass(arm.inverse_kinematics([0.95, 1.0]))


def hand_discretised_radius(inertia, damping, stiffness, period, wall_stiffness=0.0, mass=1.0, force_gain=0.0):
    """Spectral radius of the delay-free loop, with the ZOH discretisation of e'' = u - w^2 e written out by hand."""
    if wall_stiffness > 0.0:
        w = math.sqrt(wall_stiffness / mass)
        c, s = math.cos(w * period), math.sin(w * period)
        phi = np.array([[c, s / w], [-w * s, c]])
        gamma = np.array([[(1.0 - c) / w**2], [s / w]])
    else:
        phi = np.array([[1.0, period], [0.0, 1.0]])
        gamma = np.array([[period**2 / 2.0], [period]])
    gain = np.array([[-stiffness / inertia + force_gain * wall_stiffness, -damping / inertia]])
    return float(np.max(np.abs(np.linalg.eigvals(phi + gamma @ gain))))


@pytest.mark.parametrize('rate_hz', [1000.0, 500.0])
def test_paper_impedance_stable_at_1khz_and_500hz(rate_hz):
    result = sampled_stability(PAPER, 1.0 / rate_hz)
    assert result.spectral_radius < 1.0
    assert result.is_stable()
    assert result.decay_rate > 1.0
    assert require_sampled_stability(PAPER, 1.0 / rate_hz).spectral_radius == result.spectral_radius


def test_paper_impedance_unstable_at_250hz():
    result = sampled_stability(PAPER, 1.0 / 250.0)
    assert result.spectral_radius > 1.0
    assert not result.is_stable()
    with pytest.raises(UnstableSamplingError) as info:
        require_sampled_stability(PAPER, 1.0 / 250.0)
    message = str(info.value)
    assert '250 Hz' in message
    assert 'spectral radius' in message
    assert f'{result.spectral_radius:.4f}' in message
    assert isinstance(info.value, ConfigurationError)


def test_stability_boundary_lies_between_500_and_250_hz():
    """Bisect the rate at which the free-space loop loses stability: between the paper-matching 500 Hz and 250 Hz."""
    low, high = 250.0, 500.0
    for _ in range(30):
        middle = 0.5 * (low + high)
        if sampled_stability(PAPER, 1.0 / middle).spectral_radius < 1.0:
            high = middle
        else:
            low = middle
    assert 250.0 < high < 500.0
    assert sampled_stability(PAPER, 1.0 / (high * 1.01)).spectral_radius < 1.0
    assert sampled_stability(PAPER, 1.0 / (high * 0.99)).spectral_radius > 1.0


@pytest.mark.parametrize('rate_hz', [2000.0, 1000.0, 500.0, 300.0])
def test_free_space_radius_matches_hand_discretisation(rate_hz):
    expected = hand_discretised_radius(0.15, 100.0, 3000.0, 1.0 / rate_hz)
    np.testing.assert_allclose(sampled_stability(PAPER, 1.0 / rate_hz).spectral_radius, expected, rtol=1e-10)


@pytest.mark.parametrize('force_feedback', [False, True])
@pytest.mark.parametrize('wall_stiffness', [WALL_STIFFNESS, 2.0e6])
def test_contact_radius_matches_hand_discretisation(wall_mass, force_feedback, wall_stiffness):
    """Hogan under ZOH: x'' = a_j + (1/m - 1/M) F_j - F(t)/m, so the held command feeds back (1/m - 1/M) k_w e_j."""
    period = 1e-3
    force_gain = (1.0 / wall_mass - 1.0 / 0.15) if force_feedback else 0.0
    contact = hand_discretised_radius(0.15, 100.0, 3000.0, period, wall_stiffness, wall_mass, force_gain)
    expected = max(hand_discretised_radius(0.15, 100.0, 3000.0, period), contact)
    result = sampled_stability(PAPER, period, wall_stiffness=wall_stiffness, apparent_mass=wall_mass,
                               force_feedback=force_feedback)
    np.testing.assert_allclose(result.spectral_radius, expected, rtol=1e-10)
    if wall_stiffness > WALL_STIFFNESS:  # so stiff a wall that contact is the limiting mode
        assert result.worst_case == 'x axis, contact'


def test_one_period_of_delay_is_stable_at_1khz(wall_mass):
    result = sampled_stability(PAPER, 1e-3, delay_steps=1, wall_stiffness=WALL_STIFFNESS, apparent_mass=wall_mass,
                               force_feedback=False)
    assert result.spectral_radius < 1.0
    assert result.is_stable()
    assert 'contact' in result.worst_case  # the wall, not free space, is the limiting mode with delay


def test_two_periods_of_delay_are_unstable_at_1khz(wall_mass):
    kwargs = {'delay_steps': 2, 'wall_stiffness': WALL_STIFFNESS, 'apparent_mass': wall_mass,
              'force_feedback': False}
    result = sampled_stability(PAPER, 1e-3, **kwargs)
    assert result.spectral_radius > 1.0
    assert 'contact' in result.worst_case
    with pytest.raises(UnstableSamplingError, match=r'1000 Hz with 2 period\(s\) of delay'):
        require_sampled_stability(PAPER, 1e-3, **kwargs)


def test_delay_only_makes_things_worse(wall_mass):
    radii = [sampled_stability(PAPER, 1e-3, delay_steps=d, wall_stiffness=WALL_STIFFNESS,
                               apparent_mass=wall_mass).spectral_radius for d in range(4)]
    assert radii == sorted(radii)


def test_spectral_radius_tends_to_slowest_continuous_pole():
    """rho(T) -> exp(p_slow T) as T -> 0, i.e. the decay rate -ln(rho)/T -> |p_slow| = 31.49 1/s (free space)."""
    slowest = PAPER.poles()[0].real
    np.testing.assert_allclose(slowest, -(100.0 - math.sqrt(100.0**2 - 4 * 0.15 * 3000.0)) / (2 * 0.15), rtol=1e-9)
    errors = []
    for period in (1e-3, 1e-4, 1e-5, 1e-6):
        result = sampled_stability(PAPER, period)
        errors.append(abs(result.spectral_radius - math.exp(slowest * period)) / (1.0 - math.exp(slowest * period)))
        assert result.worst_case.endswith('free space')
    assert all(later < earlier for earlier, later in zip(errors, errors[1:], strict=False))
    assert errors[-1] < 1e-4
    np.testing.assert_allclose(sampled_stability(PAPER, 1e-6).decay_rate, -slowest, rtol=1e-4)


def test_min_decay_rate_margin():
    result = sampled_stability(PAPER, 1e-3)
    assert result.is_stable(min_decay_rate=result.decay_rate * 0.99)
    assert not result.is_stable(min_decay_rate=result.decay_rate * 1.01)
    with pytest.raises(UnstableSamplingError, match='needs >= 40/s'):
        require_sampled_stability(PAPER, 1e-3, min_decay_rate=40.0)


# ---- the check at scenario load --------------------------------------------------------------------------------

def write_hogan_copy(tmp_path, rate_hz):
    text = (CONFIG / 'case1_hogan.yaml').read_text()
    assert text.count('control_rate_hz: 1000.0') == 1
    path = tmp_path / f'hogan_{int(rate_hz)}hz.yaml'
    path.write_text(text.replace('control_rate_hz: 1000.0', f'control_rate_hz: {rate_hz!r}'))
    return path


def test_load_scenario_at_250hz_raises_configuration_error_naming_the_file(tmp_path):
    path = write_hogan_copy(tmp_path, 250.0)
    with pytest.raises(ConfigurationError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message
    assert '250 Hz' in message
    assert re.search(r'spectral radius \d+\.\d{4}', message)


def test_load_scenario_at_250hz_raises_unstable_sampling_error(tmp_path):
    with pytest.raises(UnstableSamplingError):
        load_scenario(write_hogan_copy(tmp_path, 250.0))


def test_load_scenario_at_500hz_is_accepted(tmp_path):
    scenario = load_scenario(write_hogan_copy(tmp_path, 500.0))
    assert scenario.control_period == pytest.approx(2e-3)
    assert scenario.check_sampled_stability().spectral_radius < 1.0


def test_load_scenario_without_stability_check(tmp_path):
    scenario = load_scenario(write_hogan_copy(tmp_path, 250.0), check_stability=False)
    with pytest.raises(UnstableSamplingError):
        scenario.check_sampled_stability()


def test_scenario_check_uses_the_force_feedback_of_hogan_mode(tmp_path):
    """With a 1e6 N/m environment at 1 kHz, Hogan's force feedback tips the contact mode over (rho 1.02); the
    sensorless law's does not (free space limits it at 0.969). The scenario check must tell the modes apart."""
    accepted = {}
    for name in ('case1_hogan', 'case1_force_cancel'):
        text = (CONFIG / f'{name}.yaml').read_text()
        assert text.count('contact_stiffness: 50000.0') == 1
        path = tmp_path / f'{name}.yaml'
        path.write_text(text.replace('contact_stiffness: 50000.0', 'contact_stiffness: 1000000.0'))
        try:
            load_scenario(path)
            accepted[name] = True
        except ConfigurationError as error:
            assert 'x axis, contact' in str(error)
            accepted[name] = False
    assert accepted == {'case1_hogan': False, 'case1_force_cancel': True}


def test_adaptive_check_uses_the_arm_inertia_not_m():
    """Eq. (14) commands a force, so a light arm makes the same gains faster: 0.05 kg diverges at 1 kHz."""
    impedance = TargetImpedance.paper()
    assert sampled_stability(impedance, 1e-3, law_inertia=[0.15, 0.15]).is_stable()
    assert not sampled_stability(impedance, 1e-3, law_inertia=[0.05, 0.6]).is_stable()
    paper = load_scenario(CONFIG / 'case2_adaptive.yaml').check_sampled_stability()
    assert paper.is_stable() and paper.spectral_radius < 0.97


@pytest.mark.parametrize('spring', [0.0, 1.0, 3.3e5, 2.0e6])
@pytest.mark.parametrize('period', [1e-4, 1e-3, 4e-3])
def test_the_closed_form_hold_is_the_augmented_matrix_exponential(spring, period):
    """(Φ, Γ) of e'' = u - k e with u held, against expm([[A, b], [0, 0]] T) (Van Loan): the check's discretisation."""
    from scipy.linalg import expm

    from fc_impedance.core.sampling import zero_order_hold
    augmented = np.zeros((3, 3))
    augmented[:2, :2] = [[0.0, 1.0], [-spring, 0.0]]
    augmented[1, 2] = 1.0
    exact = expm(augmented * period)
    phi, gamma = zero_order_hold(spring, period)
    np.testing.assert_allclose(phi, exact[:2, :2], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(gamma, exact[:2, 2:3], rtol=1e-9, atol=1e-18)
