"""Contact-gated adaptation: the update law (19) that a user can leave running, shared by both adaptive laws.

Why. With a basis on time, ĥ(t) = Ŵ^T z(t) learns every error that repeats with the reference, the error in contact
included: against the wall the arm stays behind x_d, and the update law keeps integrating that deviation, so every
period it pushes a little harder into the wall (the paper's Case 2: +6 N per period, 139.6 N in period 1 and 695 N
in period 60; the Panda diverges in its second contact). Bounding Ŵ (sigma, projection) does not stop it: what
must not be learned is the contact. docs/adaptive.md gives the measurements.

The gate. The law has no force sensor, but it has the force its own impedance exerts because of the error,
r = K e + B e' (translation rows, N). In free space, once learned, r is the model error the basis has not caught
yet (a few N); in contact it is about the contact force (eq. 15 with e'' small: K e + B e' = (ĥ - h_free) - F).
The sample is taken as in contact while |r| exceeds ``force_threshold_n``. Then:

- no update while in contact, nor for ``hold_s`` after it (the recovery after leaving the wall is caused by the
  contact, not by the model);
- on entering contact the weights go back to those of ``lookback_s`` earlier: |r| crosses the threshold some
  milliseconds after the touch, and what the law learned in between is contact;
- while adapting, the weights relax towards their initial values at ``leak_rate`` (sigma-modification towards the
  prior, Ioannou & Sun § 8.5): the directions of Ŵ that free space does not excite (they act only inside the
  contact window) otherwise wander slowly, and the leak gives the law a stationary state it reaches and keeps.

With the threshold 0 and no leak the update is the paper's law exactly (``GateSettings.is_paper_law``); the laws
then take their original code path.
"""

from dataclasses import dataclass

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.validation import non_negative_float

#: Snapshots of the weights per look-back window (the rollback lands within lookback_s / this of lookback_s).
SNAPSHOTS_PER_LOOKBACK = 10


@dataclass(frozen=True)
class GateSettings:
    """The gate's parameters (SI units); the defaults are the paper's law (no gate, no leak)."""

    force_threshold_n: float = 0.0
    hold_s: float = 0.0
    lookback_s: float = 0.0
    leak_rate: float = 0.0

    def __post_init__(self):
        names = {'force_threshold_n': 'adaptive.contact_force_n', 'hold_s': 'adaptive.contact_hold_s',
                 'lookback_s': 'adaptive.contact_lookback_s', 'leak_rate': 'adaptive.leak_rate'}
        for field_name, parameter in names.items():
            try:
                object.__setattr__(self, field_name, non_negative_float(getattr(self, field_name), parameter))
            except ValueError as error:
                raise ConfigurationError(str(error)) from None

    @property
    def is_paper_law(self) -> bool:
        """True when the gate never closes and nothing leaks: the update law (19) as printed."""
        return self.force_threshold_n == 0.0 and self.leak_rate == 0.0

    def check_against(self, control_period: float, basis_period: float) -> None:
        """Refuse settings the sampled law cannot honour (ConfigurationError with the reason)."""
        if self.leak_rate * control_period > 0.1:
            raise ConfigurationError(
                f'adaptive.leak_rate {self.leak_rate:g} 1/s is too fast for the control period {control_period:g} s '
                f'(forward Euler needs leak_rate x period <= 0.1): lower it below {0.1 / control_period:g}')
        if self.force_threshold_n > 0.0 and self.hold_s + self.lookback_s >= 0.5 * basis_period:
            raise ConfigurationError(
                f'adaptive.contact_hold_s + contact_lookback_s = {self.hold_s + self.lookback_s:g} s would freeze '
                f'the law for half of the basis period ({basis_period:g} s) at every contact: make them shorter')


class ContactGate:
    """The gate's state for one law: whether the last sample was in contact, when contact was last seen, and the
    snapshots of the weights for the look-back. Weights are opaque here: each law snapshots its own representation.

    Call ``decide`` once per control period (from the law's ``advance``), with the sample time, |r| of that sample
    and a function returning a copy of the weights the sample used."""

    def __init__(self, settings: GateSettings):
        self.settings = settings
        self._interval = settings.lookback_s / SNAPSHOTS_PER_LOOKBACK
        self.reset()

    def reset(self) -> None:
        self.in_contact = False
        self.last_contact_t = None
        self._snapshots = []  # (t, weights), oldest first
        #: How often the law has entered contact (and rolled back), for the controller's status and the tests.
        self.contacts = 0

    def decide(self, t: float, impedance_force: float, snapshot):
        """(adapt, restored): whether the update of this period is applied, and the weights to return to (None:
        keep the current ones). ``snapshot()`` returns a copy of the current weights."""
        settings = self.settings
        contact = settings.force_threshold_n > 0.0 and impedance_force > settings.force_threshold_n
        entering = contact and not self.in_contact
        restored = None
        if settings.lookback_s > 0.0 and settings.force_threshold_n > 0.0:
            if entering:
                restored = self._weights_before(t - settings.lookback_s)
            else:  # on entering, the weights of this sample are the ones being undone: not a snapshot
                self._remember(t, snapshot)
        if entering:
            self.contacts += 1
        self.in_contact = contact
        if contact:
            self.last_contact_t = t
            return False, restored
        if self.last_contact_t is not None and t - self.last_contact_t <= settings.hold_s:
            return False, restored
        return True, restored

    def keep_factor(self, dt: float) -> float:
        """1 - leak_rate dt: the weights' share kept over dt; the rest moves to the initial weights."""
        return 1.0 - self.settings.leak_rate * dt

    def _remember(self, t, snapshot) -> None:
        snapshots = self._snapshots
        # (1 - 1e-9): sample times k T computed in floats must not skip a snapshot by a rounding error.
        if not snapshots or t - snapshots[-1][0] >= self._interval * (1.0 - 1e-9):
            snapshots.append((t, snapshot()))
        # Keep the newest snapshot at least lookback_s old, and everything younger.
        horizon = t - self.settings.lookback_s
        while len(snapshots) > 1 and snapshots[1][0] <= horizon:
            snapshots.pop(0)

    def _weights_before(self, horizon):
        """The newest snapshot taken at or before ``horizon`` (the oldest kept if none is that old yet)."""
        chosen = None
        for stamp, weights in self._snapshots:
            if stamp <= horizon or chosen is None:
                chosen = weights
            if stamp > horizon:
                break
        return chosen
