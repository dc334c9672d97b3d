"""How the target inertia M sets the force-cancel contact force: a quasi-static prediction and the measured peak.

The paper (section 3) says M tunes the contact force of the force-cancel law; this module says by how much.

Derivation. Under the force-cancel law (12) the arm obeys eq. (13),
    M (x'' - x_d'') + B (x' - x_d') + K (x - x_d) = -M D_x^-1 F,
and the wall x = x_w (stiffness k_w, smooth) pushes back with F = [f, 0], f = k_w d, d = x - x_w > 0. In
quasi-static contact the arm rests against the wall (x' = x'' = 0 along the normal). Diagonal M, B, K; write
A = D_x^-1 = J D^-1 J^T (the arm's Cartesian mobility at the contact configuration) and delta = x_d - x_w for the
reference's penetration depth. F acts along x only, so (M D_x^-1 F)_x = M_x A_xx f and (M D_x^-1 F)_y = M_y A_yx f.
  x row:  K_x (x - x_d) + M_x A_xx f = 0,  x - x_d = f / k_w - delta
          =>  f = K_x delta / (K_x / k_w + M_x A_xx) = K_x k_w delta / (K_x + M_x A_xx k_w)          (closed form)
  y row:  K_y (y - y_d) + M_y A_yx f = 0  =>  e_y = -M_y A_yx f / K_y:
          the off-diagonal mobility makes the arm slide along the wall off the reference (about +1 cm in Case 1),
          which moves the contact configuration and so A.
Hogan's law (10) gives eq. (9), K e + F = 0 in the same state:  f = K_x k_w delta / (K_x + k_w), and e_y = 0.
So the force-cancel force exceeds Hogan's exactly when M_x A_xx < 1, i.e. when M_x is below the arm's apparent mass
m_x = 1 / A_xx along the wall normal; it decreases monotonically with M_x, from k_w delta (M_x -> 0: the arm
reaches the reference inside the wall) to 0 (M_x -> infinity). Paper: A_xx = 5.95 /kg at (0.95, 1.0), m_x = 0.168
kg, so M = 0.15 gives 157.4 N, Hogan 141.5 N.

Refinement (``force_n``). The closed form is taken at the deepest point of the reference (delta = 5 cm at y = 1.0
for the paper's circle) with A beside it on the wall. ``predict_contact_force`` instead solves the x and y rows
together at each reference time (the contact configuration (x_w + f / k_w, y_d + e_y) found by fixed-point
iteration, A evaluated there) and keeps the largest f along the path. It also keeps the reference's own motion,
with the arm at rest along the normal and sliding with the reference along y: the x row gains B_x x_d'_x +
M_x x_d''_x, so f = (K_x delta + B_x x_d'_x + M_x x_d''_x) / (K_x / k_w + M_x A_xx). The B term advances the peak by
about B_x / K_x (33 ms: the measured peak is at 2.47 s, not 2.50 s) and barely changes its size. Measured over
M = 0.08 .. 1.0 in Case 1: the closed form is within 0.35 % of the simulated peak, the refined value within
0.01 % (Hogan's: 0.1 % and 0.03 %); test_inertia_tuning.py holds them to 0.5 % and 0.05 %.

Which D_x: the controller's model's. In quasi-static contact the law's command balances the wall and gravity
(J^-T tau = D^_x a + g^_x = F + g_x), so the plant's inertia drops out; a model error enters through D^_x and the
gravity mismatch. Case 1's model is exact.

Sampling: smaller M makes the closed loop's fast pole faster (about B / M): at 1 kHz the sampled-stability check
refuses M = 0.05 and the loop diverges; ``measured_peak_force`` marks such values as skipped.
"""

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError, DivergenceError, UnstableSamplingError
from fc_impedance.core.validation import positive_float
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

#: Fixed-point iterations of the coupled contact configuration stop when f changes less than this (N).
FORCE_TOLERANCE_N = 1e-9
MAX_ITERATIONS = 100


def force_cancel_quasi_static_force(inertia_x, stiffness_x, wall_stiffness, depth, mobility_xx):
    """Closed form: f = K_x k_w delta / (K_x + M_x A_xx k_w) (N); numpy broadcasts over the arguments."""
    return stiffness_x * wall_stiffness * depth / (stiffness_x + inertia_x * mobility_xx * wall_stiffness)


def hogan_quasi_static_force(stiffness_x, wall_stiffness, depth):
    """Hogan's eq. (9) in quasi-static contact: f = K_x k_w delta / (K_x + k_w) (N)."""
    return stiffness_x * wall_stiffness * depth / (stiffness_x + wall_stiffness)


def contact_mobility(arm: TwoLinkArm, point, elbow_up: bool = True) -> np.ndarray:
    """A = D_x^-1 = J D^-1 J^T (1/kg) with the end effector at ``point`` (m)."""
    q = arm.inverse_kinematics(point, elbow_up=elbow_up)
    jacobian = arm.jacobian(q)
    return jacobian @ np.linalg.solve(arm.mass_matrix(q), jacobian.T)


def _diagonal(value, name):
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(2, float(array))
    elif array.ndim == 2:
        array = np.diag(array)
    if array.shape != (2,) or not np.all(np.isfinite(array)) or np.any(array <= 0.0):
        raise ConfigurationError(f'{name} must be a positive number or 2 positive diagonal entries, got {value!r}')
    return array


@dataclass(frozen=True)
class ContactForcePrediction:
    """Quasi-static peak contact force (N) of the force-cancel law for one target inertia, and Hogan's."""

    inertia: tuple            # (M_x, M_y) kg
    force_n: float            # refined: path maximum, coupled x/y rows, reference motion kept
    closed_form_n: float      # K k_w delta / (K + M A_xx k_w) at the deepest point
    hogan_n: float            # Hogan's refined peak (same refinement)
    hogan_closed_form_n: float
    time_s: float             # reference time of the refined force-cancel peak
    contact_point: tuple      # (x, y) m of the refined peak
    depth_m: float            # deepest penetration of the reference
    apparent_mass_kg: float   # m_x = 1 / A_xx beside the deepest point: force-cancel > Hogan iff M_x < m_x


class _Contact:
    """The quasi-static rows of eq. (13) or (9) along one reference, for one arm, wall and impedance."""

    def __init__(self, arm, reference, wall, stiffness, damping, elbow_up):
        self.arm, self.reference, self.wall = arm, reference, wall
        self.stiffness, self.damping = stiffness, damping
        self.elbow_up = elbow_up

    def depth(self, t):
        return self.reference.sample_scalars(t)[0] - self.wall.position_x

    def mobility(self, point):
        try:
            return contact_mobility(self.arm, point, self.elbow_up)
        except ConfigurationError as error:
            raise ConfigurationError(f'the contact point {list(point)} is not reachable: {error}') from None

    def force(self, t, inertia, hogan=False):
        """(f, x, y) at reference time t for target inertia ``inertia``: the force-cancel law, or Hogan's."""
        xd, yd, vxd, _, axd, _ = self.reference.sample_scalars(t)
        x_w, k_w = self.wall.position_x, self.wall.stiffness
        k_x, k_y = self.stiffness
        m_x = inertia[0]
        numerator = k_x * (xd - x_w) + self.damping[0] * vxd + m_x * axd
        if numerator <= 0.0 or k_w == 0.0:
            return 0.0, min(xd, x_w), yd
        if hogan:  # eq. (9): f (K_x / k_w + 1) = numerator, and no sliding along y
            f = numerator / (k_x / k_w + 1.0)
            return f, x_w + f / k_w, yd
        x, y, f = x_w, yd, 0.0
        for _ in range(MAX_ITERATIONS):
            mobility = self.mobility((x, y))
            f_new = numerator / (k_x / k_w + m_x * mobility[0, 0])
            x, y = x_w + f_new / k_w, yd - inertia[1] * mobility[1, 0] * f_new / k_y
            if abs(f_new - f) < FORCE_TOLERANCE_N:
                return f_new, x, y
            f = f_new
        raise ConfigurationError(f'the quasi-static contact at t = {t:.4g} s did not converge (M = {inertia}); '
                                 'the coupling M_y A_yx / K_y is too strong for this prediction')

    def peak(self, value_of, times):
        """(t, value) maximizing value_of over ``times``, refined between the neighbours of the best sample."""
        values = np.array([value_of(t) for t in times])
        best = int(np.argmax(values))
        if values[best] <= 0.0:
            return float(times[best]), 0.0
        low, high = times[max(best - 1, 0)], times[min(best + 1, len(times) - 1)]
        if high > low:
            result = minimize_scalar(lambda t: -value_of(t), bounds=(low, high), method='bounded',
                                     options={'xatol': 1e-7})
            if -result.fun > values[best]:
                return float(result.x), float(-result.fun)
        return float(times[best]), float(values[best])


def predict_contact_force(inertia, stiffness, arm: TwoLinkArm, reference, wall, period: float, damping=None,
                          elbow_up: bool = True, samples: int = 400) -> ContactForcePrediction:
    """Quasi-static peak contact force for target inertia ``inertia`` (scalar or diagonal (M_x, M_y)), both laws.

    ``stiffness`` and ``damping`` are K and B (scalar or diagonal; B only enters the reference-motion term, None
    drops it), ``arm`` the controller's model, ``reference`` a Reference sampled over one ``period`` (s) on a grid
    of ``samples`` (then refined), ``wall`` a Wall. Hogan's value is for a run with the same M (M only weights its
    small M x_d'' term).
    """
    inertia = _diagonal(inertia, 'target inertia M')
    stiffness = _diagonal(stiffness, 'target stiffness K')
    damping = np.zeros(2) if damping is None else _diagonal(damping, 'target damping B')
    period = positive_float(period, 'reference period')
    contact = _Contact(arm, reference, wall, stiffness, damping, elbow_up)
    times = np.linspace(0.0, period, samples, endpoint=False)
    t_deep, depth = contact.peak(contact.depth, times)
    if depth <= 0.0:
        raise ConfigurationError(f'the reference never enters the wall x = {wall.position_x:g} m: no contact force '
                                 'to predict')
    yd_deep = reference.sample_scalars(t_deep)[1]
    mobility_xx = float(contact.mobility((wall.position_x, yd_deep))[0, 0])
    t_peak, force = contact.peak(lambda t: contact.force(t, inertia)[0], times)
    _, x_peak, y_peak = contact.force(t_peak, inertia)
    _, hogan = contact.peak(lambda t: contact.force(t, inertia, hogan=True)[0], times)
    return ContactForcePrediction(
        inertia=tuple(float(v) for v in inertia), force_n=force,
        closed_form_n=float(force_cancel_quasi_static_force(inertia[0], stiffness[0], wall.stiffness, depth,
                                                            mobility_xx)),
        hogan_n=hogan, hogan_closed_form_n=float(hogan_quasi_static_force(stiffness[0], wall.stiffness, depth)),
        time_s=t_peak, contact_point=(float(x_peak), float(y_peak)), depth_m=float(depth),
        apparent_mass_kg=1.0 / mobility_xx)


def predict_for_scenario(scenario, inertia=None) -> ContactForcePrediction:
    """``predict_contact_force`` with a Scenario's controller model, impedance, reference and wall; ``inertia``
    overrides the scenario's M (scalar or (M_x, M_y)), for both laws. A URDF scenario (any arm) takes the
    integrated closed loop of fc_impedance.analysis.contact_prediction instead, and the closed form with Λ at the
    initial posture."""
    if scenario.uses_urdf:
        return _predict_for_urdf_scenario(scenario if inertia is None else with_inertia(scenario, float(
            np.atleast_1d(inertia)[0])))
    controller = scenario.controller
    q0, _ = scenario.initial_state()
    return predict_contact_force(
        controller['impedance.inertia'] if inertia is None else inertia, controller['impedance.stiffness'],
        scenario.controller_model(), scenario.reference(), scenario.wall(), scenario.trajectory['period_s'],
        damping=controller['impedance.damping'], elbow_up=bool(q0[1] >= 0.0))


@dataclass(frozen=True)
class MeasuredPeak:
    """Peak |F| of an offline run; ``skipped`` says why there is none (force_n and time_s are then NaN)."""

    inertia: float
    mode: str
    force_n: float
    time_s: float
    skipped: str | None = None


def _predict_for_urdf_scenario(scenario) -> ContactForcePrediction:
    from fc_impedance.analysis.contact_prediction import predict_peak_contact_force
    robot = scenario.controller_model()
    wall = scenario.plane_wall()
    q0, _ = scenario.initial_state()
    state = robot.state(q0, np.zeros_like(q0))
    normal = np.asarray(wall.normal)
    mobility = float(normal @ state.jacobian[:3] @ np.linalg.solve(state.mass_matrix, state.jacobian[:3].T) @ normal)
    path = scenario.pose_reference()
    times = np.linspace(0.0, scenario.trajectory['period_s'], 400, endpoint=False)
    depths = [float((path.sample_pose(t).position - np.asarray(wall.point)) @ normal) for t in times]
    deepest = int(np.argmax(depths))
    depth = max(depths[deepest], 0.0)
    inertia_x = scenario.controller['impedance.inertia'][0]
    stiffness_x = scenario.controller['impedance.stiffness'][0]
    k_w = wall.stiffness
    return ContactForcePrediction(
        inertia=tuple(scenario.controller['impedance.inertia']),
        force_n=predict_peak_contact_force(scenario, 'force_cancel'),
        closed_form_n=float(force_cancel_quasi_static_force(inertia_x, stiffness_x, k_w, depth, mobility)),
        hogan_n=predict_peak_contact_force(scenario, 'hogan'),
        hogan_closed_form_n=float(hogan_quasi_static_force(stiffness_x, k_w, depth)),
        time_s=float(times[deepest]), contact_point=tuple(path.sample_pose(times[deepest]).position.tolist()),
        depth_m=depth, apparent_mass_kg=1.0 / mobility)


def with_inertia(scenario, m_value: float, mode: str | None = None):
    """A copy of ``scenario`` with the translational target inertia m (impedance.inertia = [m, m], or m on the
    position rows of a URDF task, the rotational rows kept) and the controller mode ``mode``, if given."""
    m_value = positive_float(m_value, 'target inertia M')
    inertia = list(scenario.controller['impedance.inertia'])
    translations = 2 if len(inertia) == 2 else 3
    inertia[:translations] = [m_value] * translations
    controller = {**scenario.controller, 'impedance.inertia': inertia}
    if mode is not None:
        controller['mode'] = mode
    return replace(scenario, controller=controller)


def measured_peak_force(m_value: float, scenario, mode: str | None = None) -> MeasuredPeak:
    """Run ``scenario`` (a Scenario, or the path of a scenario file) offline with M = m_value I (and ``mode``).

    A value the sampled-stability check refuses at the scenario's control rate, or whose run diverges, is returned
    with ``skipped`` set instead of raising: the table marks it.
    """
    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario, check_stability=False)
    scenario = with_inertia(scenario, m_value, mode)
    mode = scenario.controller['mode']
    scenario.law()  # validates the impedance (not a skip)
    try:
        scenario.check_sampled_stability()
        series = run_scenario(scenario)
    except UnstableSamplingError:
        return MeasuredPeak(m_value, mode, math.nan, math.nan,
                            f'unstable at {scenario.simulator["control_rate_hz"]:g} Hz (sampled-stability check)')
    except DivergenceError:
        return MeasuredPeak(m_value, mode, math.nan, math.nan, 'the run diverged')
    magnitude = series.normal_force
    peak = int(np.argmax(magnitude))
    return MeasuredPeak(m_value, mode, float(magnitude[peak]), float(series.t[peak]))
