"""Everything the controller builds from its parameters, validated together, so that a set is applied whole or not
at all (ros2_controllers' admittance_controller validates its parameters in one place the same way).

``Configuration(params, model, contact_mass)`` builds the law of every mode (one per mode: the adaptive weights
survive a switch away and back), the effort limiter, the sensorless wrench estimator, the sampled-stability check of
the mode asked for, and the latency bounds: the delay the gains tolerate (the sampled-stability check with delay,
``fc_impedance.core.sampling.tolerated_delay_steps``) plus half a period, judged over a window of state ages
(``fc_impedance.core.latency.LatencyJudge``). Any invalid value raises ConfigurationError with the core's reason.
"""

from dataclasses import dataclass

from fc_impedance.core.builders import effort_limiter_from_parameters, law_from_parameters
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.latency import LatencyJudge
from fc_impedance.core.laws import MODES
from fc_impedance.core.pressing import force_control_from_parameters
from fc_impedance.core.sampling import require_sampled_stability, tolerated_delay_steps
from fc_impedance.core.wrench_estimate import WrenchEstimator

#: Margin of the latency check beyond the tolerated delay (periods).
LATENCY_MARGIN_PERIODS = 0.5


def estimator_mode(mode: str) -> str:
    """The closed loop the wrench estimate assumes: eq. (13) unless Hogan's law runs on a sensor it does not need."""
    return 'force_cancel' if mode == 'hogan' else mode


@dataclass(frozen=True)
class LatencyBounds:
    """Per mode: whole periods of delay the gains tolerate, and the judge of the state ages against them."""

    tolerated: dict
    judges: dict


class Configuration:
    """The controller's objects for one parameter set (see the module docstring)."""

    def __init__(self, params: dict, model, contact_mass: float, check_stability: bool = True):
        try:
            self._build(params, model, contact_mass, check_stability)
        except ConfigurationError:
            raise
        except ValueError as error:  # the core's other domain errors (ImpedanceError, NonFiniteError, ...)
            raise ConfigurationError(str(error)) from None

    def _build(self, params, model, contact_mass, check_stability):
        self.params = params
        self.rate = params['control_rate_hz']
        self.period = 1.0 / self.rate
        self.laws = {mode: law_from_parameters(params, model, mode) for mode in MODES}
        self.limiter = effort_limiter_from_parameters(params, model.dof)
        impedance = self.laws['force_cancel'].impedance
        self.impedance = impedance
        self._contact_mass = contact_mass
        if check_stability:
            require_sampled_stability(impedance, self.period, **self.stability_arguments(params['mode']))
        self.estimator = WrenchEstimator(model, self.laws['force_cancel'].task, impedance, self.period,
                                         params['wrench_estimate.cutoff_hz'], mode=estimator_mode(params['mode']),
                                         coupling=params['force_cancel.coupling'])
        self.latency = self._latency_bounds(params)
        self.max_lead_ns = round(max(params['joint_states.max_lead_s'], 2.0 * self.period) * 1e9)
        self.force_control, self.calibration = force_control_from_parameters(params, self.laws['force_cancel'].task,
                                                                             model)

    def stability_arguments(self, mode: str) -> dict:
        """The sampled-stability check's contact case: the stiffest contact the arm can meet (the controller knows
        neither the wall nor the reference), with the force fed back for Hogan's law."""
        params = self.params
        return dict(min_decay_rate=params['stability.min_decay_rate'],
                    wall_stiffness=params['stability.contact_stiffness'], apparent_mass=self._contact_mass,
                    force_feedback=mode == 'hogan')

    def _latency_bounds(self, params) -> LatencyBounds:
        period = self.period
        # hogan feeds the force back; force_cancel and adaptive do not (the hogan fallback uses the latter's).
        without = tolerated_delay_steps(self.impedance, period, **self.stability_arguments('force_cancel'))
        with_force = tolerated_delay_steps(self.impedance, period, **self.stability_arguments('hogan'))
        tolerated = {'hogan': with_force, 'force_cancel': without, 'adaptive': without}
        margin = LATENCY_MARGIN_PERIODS * period
        max_age = params['latency.max_age_s']
        judges = {}
        for mode, steps in tolerated.items():
            bound = max(round((steps * period + margin) * 1e9), 0)  # -1: not even no delay (an unchecked study)
            judges[mode] = LatencyJudge(bound, params['latency.window_steps'],
                                        max(round(max_age * 1e9), bound + 1) if max_age > 0.0 else None)
        return LatencyBounds(tolerated, judges)
