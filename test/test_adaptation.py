"""The contact gate of the adaptive laws (fc_impedance.core.adaptation) as mathematics: when it freezes, holds, rolls
back and leaks, derived by hand from its definition; that it is the paper's law where it should be; that the
2-link and the task-space laws gate alike; the gravity feedforward against the potential energy; bad input."""

import math

import numpy as np
import pinocchio as pin
import pytest

from fc_impedance.core.adaptation import SNAPSHOTS_PER_LOOKBACK, GateSettings
from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import AdaptiveLaw, FourierBasis
from fc_impedance.core.parameters import PAPER_LYAPUNOV_Q
from fc_impedance.core.robot import RobotModel, read_description
from fc_impedance.core.task_laws import TaskAdaptiveLaw
from fc_impedance.core.task_space import PoseSample, TaskSpace

DT = 1e-3
ARM = TwoLinkArm()
Q = (0.3, 1.4)  # a regular pose of the paper's arm (x about 0.87 m, y about 1.07 m)
STIFFNESS, DAMPING = 3000.0, 100.0  # TargetImpedance.paper(): K e + B e' in N for e in m, e' in m/s


def paper_weights():
    weights = np.zeros((21, 2))
    weights[0] = [-30.0, 50.0]
    return weights


def make_law(gate=GateSettings(), gamma=1e-3, feedforward='none'):
    """The paper's Case 2 law with a faster adaptation, so that every step visibly changes the weights."""
    return AdaptiveLaw(ARM, TargetImpedance.paper(), FourierBasis(), gamma, np.reshape(PAPER_LYAPUNOV_Q, (4, 4)),
                       paper_weights(), gate=gate, feedforward=feedforward)


def reference_for(error, error_rate=(0.0, 0.0)):
    """The reference that gives the arm at rest in Q the tracking error ``error`` (m) and rate ``error_rate``
    (m/s): x_d = x - e, x_d' = -e' (the arm's own velocity is zero)."""
    x, y = ARM.forward_kinematics(Q)
    return (x - error[0], y - error[1], -error_rate[0], -error_rate[1], 0.0, 0.0)


def step(law, k, reference):
    """One control period at t = k DT: the weights the command used, then the update."""
    used = law.weights
    law.torque_scalars(k * DT, Q[0], Q[1], 0.0, 0.0, reference, 0.0, 0.0)
    law.advance(DT)
    return used


FREE = reference_for((0.002, -0.001))  # |K e| = 6.7 N: below a 15 N threshold, adapting
CONTACT = reference_for((0.03, 0.0))   # |K e| = 90 N: contact


def test_settings_without_threshold_and_leak_are_the_papers_law():
    assert GateSettings().is_paper_law and GateSettings(0.0, 0.3, 0.2, 0.0).is_paper_law
    assert make_law(GateSettings(0.0, 0.3, 0.2, 0.0)).gate is None
    assert not GateSettings(15.0).is_paper_law and not GateSettings(leak_rate=0.01).is_paper_law


def test_a_gate_that_never_closes_and_no_leak_is_the_papers_law_exactly():
    paper, gated = make_law(), make_law(GateSettings(15.0, 0.2, 0.1, 0.0))
    rng = np.random.default_rng(4)
    for k in range(300):
        reference = reference_for(rng.uniform(-0.002, 0.002, 2), rng.uniform(-0.02, 0.02, 2))  # |r| < 11.4 N
        step(paper, k, reference), step(gated, k, reference)
        np.testing.assert_array_equal(gated.weights, paper.weights)
    assert gated.gate.contacts == 0


@pytest.mark.parametrize('error, rate, frozen', [
    ((0.005001, 0.0), (0.0, 0.0), True),     # K e = 15.003 N
    ((0.004999, 0.0), (0.0, 0.0), False),    # K e = 14.997 N
    ((0.0, 0.0), (0.0, 0.1501), True),       # B e' = 15.01 N: the rate counts, not only the deflection
    ((0.0, 0.0), (0.1499, 0.0), False),
    ((0.004, 0.0), (0.05, 0.0), True),       # K e + B e' = 12 + 5 = 17 N (K e - B e' would be 7 N)
    ((0.003, 0.00399), (0.0, 0.0), False),   # |K e| = 3000 * 4.99 mm = 14.98 N
    ((0.003, 0.00401), (0.0, 0.0), True),    # |K e| = 15.02 N: the norm over both axes, not one of them
])
def test_the_gate_closes_exactly_above_the_threshold_of_k_e_plus_b_e_rate(error, rate, frozen):
    law = make_law(GateSettings(15.0))
    before = law.weights
    step(law, 0, reference_for(error, rate))
    assert np.array_equal(law.weights, before) == frozen


def test_frozen_in_contact_and_for_the_hold_time_after_it():
    hold = 0.0505  # the last contact sample is t = 0.149: frozen while t - 0.149 <= 0.0505, i.e. up to t = 0.199
    law = make_law(GateSettings(15.0, hold, 0.0, 0.0))
    after = []
    for k in range(260):
        step(law, k, CONTACT if 100 <= k < 150 else FREE)
        after.append(law.weights)
    assert not np.array_equal(after[98], after[99])  # adapting before the contact
    for k in range(100, 200):
        np.testing.assert_array_equal(after[k], after[99])
    assert not np.array_equal(after[200], after[199])  # adapting again from t = 0.200
    assert law.gate.contacts == 1


def test_entering_contact_returns_to_the_weights_of_the_lookback_before():
    lookback = 0.1
    law = make_law(GateSettings(15.0, 0.0, lookback, 0.0))
    used = [step(law, k, FREE) for k in range(355)]
    step(law, 355, CONTACT)  # detected at t = 0.355
    restored = law.weights
    window = range(round((0.355 - lookback - lookback / SNAPSHOTS_PER_LOOKBACK) / DT),
                   round((0.355 - lookback) / DT) + 1)
    assert any(np.array_equal(restored, used[j]) for j in window), 'not the weights of 0.1 s before the detection'
    assert not np.array_equal(restored, used[354])
    for k in range(356, 400):  # and frozen there while the contact lasts
        step(law, k, CONTACT)
        np.testing.assert_array_equal(law.weights, restored)


def test_the_leak_relaxes_to_the_initial_weights_and_stops_in_contact():
    sigma = 2.0
    law = make_law(GateSettings(15.0, 0.0, 0.0, sigma))
    for k in range(200):  # move the weights away from w(0)
        step(law, k, FREE)
    start = law.weights
    exact = reference_for((0.0, 0.0))  # e = e' = 0: the update law adds nothing, only the leak acts
    for k in range(200, 250):
        step(law, k, exact)
    initial = paper_weights()
    np.testing.assert_allclose(law.weights, initial + (start - initial) * (1.0 - sigma * DT) ** 50,
                               rtol=1e-12, atol=1e-12)
    held = law.weights
    for k in range(250, 300):
        step(law, k, CONTACT)
    np.testing.assert_array_equal(law.weights, held)


def test_reset_clears_the_gate():
    law = make_law(GateSettings(15.0, 0.5, 0.1, 0.0))
    for k in range(20):
        step(law, k, CONTACT)
    law.reset()
    assert law.gate.contacts == 0 and law.gate.last_contact_t is None
    before = law.weights
    step(law, 0, FREE)
    assert not np.array_equal(law.weights, before)  # no hold left over from before the reset


@pytest.fixture(scope='module')
def paper_robot():
    text, _ = read_description('', 'urdf/two_link_arm.urdf')
    return RobotModel(text, ['joint1', 'joint2'], 'base_link', 'tool0')


def test_the_task_space_law_gates_as_the_two_link_law(paper_robot):
    """Same gate, same weights, whether |K e + B e'| comes from the 2-link scalars or the task-space arrays."""
    gate = GateSettings(15.0, 0.05, 0.03, 0.5)
    closed_form = make_law(gate)
    generic = TaskAdaptiveLaw(paper_robot, TaskSpace('planar_xy'), TargetImpedance.paper(), FourierBasis(), 1e-3,
                              np.reshape(PAPER_LYAPUNOV_Q, (4, 4)), paper_weights(), gate=gate)
    rng = np.random.default_rng(9)
    for k in range(600):
        q, dq = np.array(Q) + rng.normal(scale=0.01, size=2), rng.normal(scale=0.01, size=2)
        deflection = 0.03 if 200 <= k < 260 or 400 <= k < 420 else 0.002
        p, v = ARM.forward_kinematics(q) - deflection, rng.normal(scale=0.005, size=2)
        closed_form.torque_scalars(k * DT, *q, *dq, (*p, *v, 0.0, 0.0), 0.0, 0.0)
        generic.torque(k * DT, q, dq, PoseSample(np.r_[p, 0.0], np.r_[v, 0.0], np.zeros(3)))
        closed_form.advance(DT), generic.advance(DT)
        np.testing.assert_allclose(generic.weights, closed_form.weights, rtol=1e-12, atol=1e-10)
    assert generic.gate.contacts == closed_form.gate.contacts == 2


def test_gravity_feedforward_of_the_two_link_law_is_the_papers_g():
    m1 = m2 = 0.5
    l1, lc1, lc2, g = 0.75, 0.375, 0.375, 9.81
    q1, q2 = Q
    expected = ((m1 * lc1 + m2 * l1) * g * math.cos(q1) + m2 * lc2 * g * math.cos(q1 + q2),
                m2 * lc2 * g * math.cos(q1 + q2))  # section 5 of the paper
    plain, fed = make_law(), make_law(feedforward='gravity')
    reference = reference_for((0.01, -0.02), (0.1, 0.0))
    difference = np.subtract(fed.torque_scalars(0.0, *Q, 0.3, -0.2, reference, 0.0, 0.0),
                             plain.torque_scalars(0.0, *Q, 0.3, -0.2, reference, 0.0, 0.0))
    np.testing.assert_allclose(difference, expected, rtol=1e-12)


def test_gravity_feedforward_of_the_task_law_is_the_gradient_of_the_potential_energy():
    text, _ = read_description('', 'package://example-robot-data/robots/panda_description/urdf/panda.urdf')
    panda = RobotModel(text, [f'panda_joint{i}' for i in range(1, 8)], 'panda_link0', 'panda_hand_tcp')
    q = np.array([0.1, -0.3, 0.2, -2.0, 0.1, 1.8, 0.6])
    task = TaskSpace('position')
    position, _ = panda.tool_pose(q)
    reference = PoseSample(position + 0.01, np.zeros(3), np.zeros(3))
    laws = [TaskAdaptiveLaw(panda, task, TargetImpedance(np.full(3, 0.5), np.full(3, 70.0), np.full(3, 1000.0)),
                            FourierBasis(), 0.1, np.diag([2e4, 2e4, 2e4, 600.0, 600.0, 600.0]), np.zeros((21, 3)),
                            feedforward=feedforward) for feedforward in ('none', 'gravity')]
    difference = laws[1].torque(0.0, q, np.zeros(7), reference) - laws[0].torque(0.0, q, np.zeros(7), reference)
    data = panda.model.createData()
    energy = lambda qq: pin.computePotentialEnergy(panda.model, data, qq)  # noqa: E731 (q in the model's order)
    assert panda.model.nq == 7  # the fingers are locked: the model's q is the seven arm joints
    h = 1e-6
    gradient = [(energy(q + h * e) - energy(q - h * e)) / (2 * h) for e in np.eye(7)]
    np.testing.assert_allclose(difference, gradient, rtol=1e-6, atol=1e-6)


def test_the_gate_of_a_pose_task_reads_forces_not_moments():
    """|K e + B e'| over the translation rows only: a 2 N m orientation error (40 N m/rad x 0.05 rad) is not a contact
    of 2 N; a 20 N translation error is."""
    text, _ = read_description('', 'package://example-robot-data/robots/panda_description/urdf/panda.urdf')
    panda = RobotModel(text, [f'panda_joint{i}' for i in range(1, 8)], 'panda_link0', 'panda_hand_tcp')
    q = np.array([0.1, -0.3, 0.2, -2.0, 0.1, 1.8, 0.6])
    position, rotation = panda.tool_pose(q)
    impedance = TargetImpedance(np.r_[np.full(3, 0.5), np.full(3, 0.05)], np.r_[np.full(3, 70.0), np.full(3, 3.0)],
                                np.r_[np.full(3, 1000.0), np.full(3, 40.0)])
    tilted = rotation @ pin.exp3(np.array([0.05, 0.0, 0.0])).T  # R R_d^T = exp(0.05 x): 2 N m about x
    for offset, held, frozen in ((np.zeros(3), tilted, False), (np.array([0.0, 0.02, 0.0]), rotation, True)):
        law = TaskAdaptiveLaw(panda, TaskSpace('pose'), impedance, FourierBasis(), 0.1, np.eye(12), np.zeros((21, 6)),
                              gate=GateSettings(1.5))
        law.torque(0.0, q, np.zeros(7), PoseSample(position - offset, np.zeros(3), np.zeros(3), held))
        law.advance(DT)
        assert np.array_equal(law.weights, np.zeros((21, 6))) == frozen


@pytest.mark.parametrize('kwargs, match', [
    ({'force_threshold_n': -1.0}, 'adaptive.contact_force_n'),
    ({'hold_s': math.nan}, 'adaptive.contact_hold_s'),
    ({'lookback_s': -0.1}, 'adaptive.contact_lookback_s'),
    ({'leak_rate': 'fast'}, 'adaptive.leak_rate'),
])
def test_bad_gate_settings_are_refused(kwargs, match):
    with pytest.raises(ConfigurationError, match=match):
        GateSettings(**kwargs)


def test_settings_the_sampled_law_cannot_honour_are_refused():
    GateSettings(15.0, 0.2, 0.1, 100.0).check_against(1e-3, 10.0)  # leak x period = 0.1: the limit
    with pytest.raises(ConfigurationError, match='leak_rate 200 1/s is too fast'):
        GateSettings(15.0, 0.2, 0.1, 200.0).check_against(1e-3, 10.0)
    with pytest.raises(ConfigurationError, match='half of the basis period'):
        GateSettings(15.0, 3.0, 2.0, 0.0).check_against(1e-3, 10.0)
    GateSettings(0.0, 3.0, 2.0, 0.0).check_against(1e-3, 10.0)  # no gate: its times do not matter
