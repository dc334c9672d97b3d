"""Force control on top of the impedance laws: an outer loop that presses with a set force along chosen axes.

The laws keep their target impedance (eqs. 9 and 13); this loop only moves the equilibrium they pull towards. Along
the force-controlled axes s_i (unit vectors in the base frame: the base frame's own axes, or the tool frame's as the
reference holds it, R_d), the law sees the reference position shifted by d_i s_i; the other coordinates, the
reference's velocity and acceleration and its orientation pass unchanged. The shift integrates the force error:

    d_i' = w_f (f_t,i - f_i) / k_i,      f_i = s_i . F,

F the force the arm exerts on its environment (Hogan: the measured /wall/wrench; force-cancel: the sensorless
estimate of eq. 13), w_f = 2 pi bandwidth_hz, and k_i the law's static contact stiffness along s_i against a rigid
surface: at rest Hogan's eq. (9) is K e = -F, so k = s^T K s; force-cancel's eq. (13) is K e = -M Λ^-1 F, so
k = 1 / (s^T K^-1 M (Λ^-1)_tt s) (the translation rows; Λ^-1 of the controller's model, taken when the loop starts).
In contact with a rigid surface f_i = k_i (d_i - d_contact) at rest, so the force obeys f' = w_f (f_t - f): a
first-order loop of the chosen bandwidth, without steady error on a still surface and without overshoot of its own.
A surface of stiffness k_s in series lowers the loop gain by k_s / (k_s + k_i): slower, never unstable.

Why the shift enters the position only: fed to the velocity as well, the law's damping would read d' as a velocity
error, f = k (d - d_c) + B d', and the loop's pole would move from -w_f to -w_f / (1 + B w_f / k): with B / k = 70 ms
(the Panda scenarios) no gain would make it faster than about 14 rad/s, and every step of d' would be a step of
force.

Limits, per axis:
- seeking: until the force along s_i reaches contact_force in the target's direction, the equilibrium moves
  towards the target at approach_speed (the tool seeks the surface at that speed, whatever the gain); in contact
  |d_i'| <= max_speed (on an axis asked for no force, |d_i'| <= approach_speed out of contact);
- deviation: |d_i| <= max_deviation. The shift is the integrator, so holding it at the limit is the anti-windup: it
  leaves the limit as soon as the error turns. A surface that ends (or is not there) stops the equilibrium at
  max_deviation from /reference, where it holds (``at_limit``): it never runs away;
- force: a target beyond max_force is refused; steps that measure more are counted (``over_force_steps``).
Without a force to close on (the sensor or the estimate lost) the shift holds still (``force_lost``). When another
law takes over while pressing (Hogan's fallback to force-cancel, a mode switch), whose contact stiffness differs
(for the Panda along z force-cancel's is 8.3 times Hogan's), the shift is first moved once so that the new law
presses at rest what the old one did (``rebase``): held as it was, Hogan's 10 N became 64 N under force-cancel.

Start and stop are bump-free: the shift starts at 0 (the equilibrium is /reference, which the law already followed),
and a stop returns it to 0 at approach_speed (``releasing``) before the loop is off.
"""

import math
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import ConfigurationError, ForceControlError
from fc_impedance.core.reference import PoseSample

#: Frames whose axes can be force-controlled: the base frame, or the tool frame as the reference holds it.
FRAMES = ('base', 'tool')
AXES = ('x', 'y', 'z')
#: The loop integrates at most this many control periods at once (a longer gap is not time it has seen).
MAX_STEP_PERIODS = 5.0
#: The bandwidth must stay this many times below the control rate (the sampled loop is then the continuous one).
RATE_MARGIN = 20.0


@dataclass(frozen=True)
class ForceControlSettings:
    """What the user chooses (parameters ``force_control.*``); checked on construction (ConfigurationError).

    ``frame`` 'base' or 'tool'; ``selection`` three booleans (x, y, z of that frame); ``target`` the force (N) the
    tool should exert on the surface along the frame's axes (zero on the axes not selected); speeds in m/s, the
    deviation in m, forces in N, the bandwidth in Hz."""

    frame: str = 'base'
    selection: tuple = (True, False, False)
    target: tuple = (0.0, 0.0, 0.0)
    approach_speed: float = 0.02
    max_speed: float = 0.1
    max_deviation: float = 0.05
    max_force: float = 50.0
    bandwidth_hz: float = 4.0
    contact_force: float = 1.0

    def __post_init__(self):
        if self.frame not in FRAMES:
            raise ConfigurationError(f"force_control.frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")
        selection = tuple(self.selection)
        if len(selection) != 3 or not all(isinstance(value, (bool, np.bool_)) for value in selection):
            raise ConfigurationError(f'force_control.selection needs 3 booleans (x, y, z), got {list(selection)}')
        if not any(selection):
            raise ConfigurationError('force_control.selection selects no axis: choose at least one of x, y, z')
        object.__setattr__(self, 'selection', tuple(bool(value) for value in selection))
        for name in ('approach_speed', 'max_speed', 'max_deviation', 'max_force', 'bandwidth_hz'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f'force_control.{name} must be a finite number > 0, got {value!r}')
        if self.max_speed < self.approach_speed:
            raise ConfigurationError(f'force_control.max_speed ({self.max_speed:g} m/s) must be at least the '
                                     f'approach_speed ({self.approach_speed:g} m/s)')
        if not (math.isfinite(self.contact_force) and 0.0 <= self.contact_force < self.max_force):
            raise ConfigurationError(f'force_control.contact_force must be >= 0 and below max_force '
                                     f'({self.max_force:g} N), got {self.contact_force!r}')
        object.__setattr__(self, 'target', self.checked_target(self.target, ConfigurationError))

    def checked_target(self, values, error=ForceControlError) -> tuple:
        """``values`` (3 forces along this frame's axes) as a tuple, or ``error`` with the reason."""
        try:
            target = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise error(f'a target force needs 3 numbers (N), got {values!r}') from None
        if target.shape != (3,):
            raise error(f'a target force needs 3 numbers (N; x, y, z of the {self.frame} frame), got {target.size}')
        if not np.all(np.isfinite(target)):
            raise error(f'the target force must be finite, got {target.tolist()}')
        stray = [AXES[i] for i in range(3) if not self.selection[i] and target[i] != 0.0]
        if stray:
            raise error(f'the target pushes along {", ".join(stray)} of the {self.frame} frame, which force control '
                        f'does not select (selection {self.selected_names()}): those axes follow /reference')
        largest = float(np.max(np.abs(target)))
        if largest > self.max_force:
            raise error(f'the target force {largest:g} N exceeds force_control.max_force_n {self.max_force:g} N')
        return tuple(target.tolist())

    def selected_names(self) -> str:
        return ', '.join(AXES[i] for i in range(3) if self.selection[i])

    def check_task(self, task, rate: float) -> None:
        """Refuse settings the task cannot carry: a z axis on ``planar_xy``, the tool frame without the pose task
        (only it holds the tool's orientation, which the tool frame's axes come from), a bandwidth near the rate."""
        linear = min(task.dimension, 3)
        if any(self.selection[linear:]):
            raise ConfigurationError(f'force_control.selection selects z, but task {task.name!r} has only the '
                                     f'coordinates {", ".join(task.axes)}')
        if self.frame == 'tool' and not task.has_orientation:
            raise ConfigurationError(f'force_control.frame tool needs task pose (it holds the tool\'s orientation, '
                                     f'whose axes the force follows); task {task.name!r}: use frame base')
        if self.bandwidth_hz * RATE_MARGIN > rate:
            raise ConfigurationError(f'force_control.bandwidth_hz {self.bandwidth_hz:g} Hz must stay below 1/'
                                     f'{RATE_MARGIN:g} of the control rate ({rate / RATE_MARGIN:g} Hz)')


class ForceLoop:
    """The outer loop's state (module docstring). ``period``: the control period (s), the step of its first
    integration after a start. The controller calls ``shape`` before the law and ``advance`` after it."""

    def __init__(self, settings: ForceControlSettings, period: float):
        self.period = period
        self.settings = settings
        self.target = np.array(settings.target)
        self.shift = np.zeros(3)        # d along the frame's axes (m)
        self.stiffness = None           # k per axis (N/m): set by the controller when the loop starts
        self.engaged = False            # shaping the reference (pressing, or releasing after a stop)
        self.releasing = False
        self.contact = np.zeros(3, dtype=bool)
        self.at_limit = False
        self.force_lost = False
        self.limit_hits = 0             # steps that ended at the deviation limit
        self.over_force_steps = 0
        self.force = np.zeros(3)        # the last force fed back, along the frame's axes
        self._mask = np.array(settings.selection)
        self._axes = np.eye(3)
        self._last_t = None

    # ---- requests -------------------------------------------------------------------------------------------------
    def configure(self, settings: ForceControlSettings) -> None:
        """New settings (the running loop keeps its shift; a new parameter target replaces the target in use).
        ForceControlError when the frame or the selection would change while the loop is engaged."""
        if self.engaged and (settings.frame, settings.selection) != (self.settings.frame, self.settings.selection):
            raise ForceControlError('force control is on: stop it before changing force_control.frame or selection')
        if settings.target != self.settings.target:
            self.target = np.array(settings.target)
        self.settings = settings
        self._mask = np.array(settings.selection)

    def start(self) -> None:
        if self.engaged and not self.releasing:
            raise ForceControlError('force control is already on')
        self.engaged, self.releasing = True, False
        self.stiffness = None
        self.force_lost = self.at_limit = False
        if not np.any(self.shift):
            self._last_t = None

    def stop(self) -> None:
        if not self.engaged:
            raise ForceControlError('force control is off')
        if self.releasing:
            raise ForceControlError('force control is already stopping (returning to /reference)')
        self.releasing = True

    def reset(self) -> None:
        """Off at once, no shift (a new episode: the plant was reset)."""
        self.engaged = self.releasing = self.at_limit = self.force_lost = False
        self.shift[:] = 0.0
        self.contact[:] = False
        self.stiffness, self._last_t = None, None
        self.target = np.array(self.settings.target)

    def set_target(self, values) -> tuple:
        """The target (3 forces along the frame's axes); ForceControlError and no change when it is refused."""
        self.target = np.array(self.settings.checked_target(values))
        return tuple(self.target.tolist())

    # ---- the step -------------------------------------------------------------------------------------------------
    @property
    def phase(self) -> str:
        """off, releasing, no_force, at_limit, pressing (every selected axis in contact) or seeking."""
        if not self.engaged:
            return 'off'
        if self.releasing:
            return 'releasing'
        if self.force_lost:
            return 'no_force'
        if self.at_limit:
            return 'at_limit'
        return 'pressing' if np.all(self.contact[self._mask]) else 'seeking'

    def axes(self, rotation) -> np.ndarray:
        """The frame's axes in the base frame, as columns (the tool frame: the reference's orientation)."""
        return np.eye(3) if self.settings.frame == 'base' else np.asarray(rotation, dtype=float)

    def shape(self, reference: PoseSample) -> PoseSample:
        """The reference the law sees: its position shifted by the equilibrium's offset along the axes."""
        self._axes = axes = self.axes(reference.rotation)
        offset = axes @ self.shift
        position, velocity, acceleration = reference.vectors
        moved = (position[0] + offset[0], position[1] + offset[1], position[2] + offset[2])
        return PoseSample(moved, velocity, acceleration, reference.rotation)

    def base_target(self) -> np.ndarray:
        """The target force in the base frame (the axes of the last shaped step)."""
        return self._axes @ self.target

    def rebase(self, stiffness) -> np.ndarray:
        """Another law takes over (Hogan's fallback, a mode switch): move the shift so that at rest the new law
        presses what the old one did, f = k_old (d - d_c) = k_new (d' - d_c), i.e. d' = d - f (1/k_old - 1/k_new)
        with the last force fed back (f = 0 away from contact: no move). Returns the move (m, per axis)."""
        stiffness = np.asarray(stiffness, dtype=float)
        move = np.zeros(3)
        if self.stiffness is not None:
            move[self._mask] = -(self.force * (1.0 / self.stiffness - 1.0 / stiffness))[self._mask]
            bound = self.settings.max_deviation
            self.shift[:] = np.clip(self.shift + move, -bound, bound)
        self.stiffness = stiffness
        return move

    def hold(self, t: float) -> None:
        """A step without integration that is not a loss (the estimate's first sample after a restart)."""
        self._last_t = t

    def advance(self, t: float, force) -> None:
        """Integrate the shift over the period since the last call, from ``force`` (3 values, base frame: the force
        of the arm on its environment) or None (no force: hold)."""
        last, self._last_t = self._last_t, t
        dt = self.period if last is None else min(max(t - last, 0.0), MAX_STEP_PERIODS * self.period)
        settings, mask, shift = self.settings, self._mask, self.shift
        if self.releasing:
            shift[:] = np.sign(shift) * np.maximum(np.abs(shift) - settings.approach_speed * dt, 0.0)
            if not np.any(shift):
                self.engaged = self.releasing = self.at_limit = False
                self.contact[:] = False
            return
        if force is None:
            self.force_lost = True
            return
        self.force_lost = False
        along = self._axes.T @ np.asarray(force, dtype=float)[:3]
        self.force = along
        target = self.target
        if np.any(np.abs(along[mask]) > settings.max_force):
            self.over_force_steps += 1
        pushing = np.where(target != 0.0, along * np.sign(target), np.abs(along))
        self.contact = contact = pushing >= settings.contact_force
        rate = (2.0 * math.pi * settings.bandwidth_hz) * (target - along) / self.stiffness
        # seeking an axis's surface: at the approach speed, whatever the gain (a small set-point or a stiff law
        # would creep); in contact, and on axes asked for no force, the loop's own rate within the limits
        seeking = ~contact & (np.abs(target) > settings.contact_force)
        rate = np.where(seeking, settings.approach_speed * np.sign(target - along), rate)
        limit = np.where(contact, settings.max_speed, settings.approach_speed)
        moved = shift + np.clip(rate, -limit, limit) * dt
        bound = settings.max_deviation
        beyond = np.abs(moved) > bound
        if np.any(beyond & mask):
            # at the limit the integration stops; a shift beyond a newly lowered limit returns to it at approach speed
            inward = np.maximum(np.abs(shift) - settings.approach_speed * dt, bound)
            moved = np.where(beyond, np.sign(moved) * inward, moved)
            self.at_limit = True
            self.limit_hits += 1
        else:
            self.at_limit = False
        shift[mask] = moved[mask]


def parse_target_schedule(entries) -> tuple:
    """The set-points of ``target_wrench.schedule``: ((time_s, (fx, fy, fz)), ...) in time order, from entries
    'time_s: fx fy fz'; [''] (or no entry) is none. ConfigurationError names a malformed entry."""
    schedule = []
    for entry in entries:
        text = str(entry).strip()
        if not text:
            continue
        time_text, separator, forces = text.partition(':')
        try:
            values = tuple(float(value) for value in forces.replace(',', ' ').split())
            when = float(time_text)
        except ValueError:
            values, when = (), math.nan
        if not separator or len(values) != 3 or not (math.isfinite(when) and when >= 0.0) \
                or not all(math.isfinite(value) for value in values):
            raise ConfigurationError(f"target_wrench.schedule entries are 'time_s: fx fy fz' with a time >= 0 and "
                                     f'3 finite forces (N), got {entry!r}')
        schedule.append((when, values))
    return tuple(sorted(schedule, key=lambda item: item[0]))


def scheduled_steps(entries, rate: float) -> tuple:
    """((step k, forces), ...) of ``target_wrench.schedule`` entries: each at the first step at or after its time."""
    return tuple((math.ceil(when * rate - 1e-9), values) for when, values in parse_target_schedule(entries))
