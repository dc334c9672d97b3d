"""Force control and the sensorless estimate's calibration inside the controller's step.

``Pressing`` is the part of ``fc_impedance.core.controller.ImpedanceController`` that shapes the reference before the
law sees it (a base class of it, as ``Supervisor``): the force loop (``fc_impedance.core.force_control``) shifts the
equilibrium along the force axes, a calibration (``fc_impedance.core.estimate_calibration``) adds its free-space
motion. While neither runs, and no target waits for its stamp, the step takes its usual path: ``_shaping`` is False
and the step tests nothing else.

The force fed back is the measured wrench while the mode asked for is hogan (none in its fallback: the sensor is
lost), else the sensorless estimate (computed every step while pressing). The adaptive mode is refused: its
estimate carries the approximation error h^ - h as a force (eq. 15 is eq. 13 only once h^ has converged), 45 %
median in the paper's Case 2, so there is no force to close a loop on. Without a force the equilibrium holds.

Requests (``start_force_control``, ``stop_force_control``, ``set_target_wrench``, ``start_calibration``) return a
sentence or raise ForceControlError with the reason and change nothing. A target wrench on the topic
(``on_target_wrench``) carries a stamp: on sim time it applies from the step with that stamp (as the runner applies
a scenario's schedule), a refused one is counted as a rejected input.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fc_impedance.core.errors import ConfigurationError, ForceControlError
from fc_impedance.core.estimate_calibration import Excitation, JointResidual, ResidualRecorder
from fc_impedance.core.force_control import AXES, ForceControlSettings, ForceLoop
from fc_impedance.core.scipy_linalg import lapack
from fc_impedance.core.stamps import stamp_time


@dataclass(frozen=True)
class CalibrationSettings:
    """``calibration.*``: the file, whether to calibrate at start, the motion; ``loaded`` the file's result."""

    file: str
    at_start: bool
    excitation: Excitation
    loaded: JointResidual | None


def force_control_from_parameters(params: dict, task, model):
    """(ForceControlSettings, CalibrationSettings) of a parameter set, checked against the task (ConfigurationError)."""
    settings = ForceControlSettings(
        frame=params['force_control.frame'], selection=tuple(params['force_control.selection']),
        target=tuple(params['force_control.target']), approach_speed=params['force_control.approach_speed_mps'],
        max_speed=params['force_control.max_speed_mps'], max_deviation=params['force_control.max_deviation_m'],
        max_force=params['force_control.max_force_n'], bandwidth_hz=params['force_control.bandwidth_hz'],
        contact_force=params['force_control.contact_force_n'])
    settings.check_task(task, params['control_rate_hz'])
    if params['force_control.autostart'] and params['mode'] == 'adaptive':
        raise ConfigurationError('force_control.autostart with mode adaptive: the adaptive law has no sound force '
                                 'estimate to close the loop on (its estimate carries h^ - h); use hogan or '
                                 'force_cancel')
    excitation = Excitation(params['calibration.amplitude_m'], params['calibration.duration_s'],
                            params['calibration.period_s'], min(task.dimension, 3))
    path = params['calibration.file'].strip()
    loaded = JointResidual.load(path, model.joint_names) if path and Path(path).is_file() else None
    return settings, CalibrationSettings(path, params['calibration.at_start'], excitation, loaded)


class _CalibrationRun:
    def __init__(self, excitation: Excitation, recorder: ResidualRecorder):
        self.excitation, self.recorder = excitation, recorder
        self.start_t = None


class Pressing:
    """Force control and calibration in the step (module docstring). Needs the controller's state."""

    def _init_pressing(self) -> None:
        config = self.config
        self.force_loop = ForceLoop(config.force_control, config.period)
        self._targets = {}            # stamp ns -> target along the selection frame's axes, waiting for its step
        self._calibration = None
        self.calibration_result = config.calibration.loaded
        config.estimator.residual = self.calibration_result
        self.calibrations = 0
        self.calibration_message = 'loaded from ' + config.calibration.file if self.calibration_result else ''
        self._estimate_failed = False
        self._reported = set()        # the loop's conditions already reported (reported again once they end)
        self._autostart_pending = False
        self._loop_law = ''           # the law the loop's contact stiffness was taken for
        self._start_episode()

    def _start_episode(self) -> None:
        """What a scenario asks for at its first step: a calibration, then force control."""
        self._autostart_pending = self.params['force_control.autostart']
        if self.config.calibration.at_start:
            self._begin_calibration()
        elif self._autostart_pending:
            self._autostart_pending = False
            self.force_loop.start()
        self._update_shaping()

    def _update_shaping(self) -> None:
        self._shaping = self.force_loop.engaged or self._calibration is not None or bool(self._targets)

    @property
    def estimating_every_step(self) -> bool:
        """True while the step feeds the estimator itself (force control on the estimate): nobody must reset it."""
        return self.force_loop.engaged and not self._law.needs_wrench

    # ---- requests -------------------------------------------------------------------------------------------------
    def _force_source_problem(self) -> str:
        if 'adaptive' in (self.mode, self.active_mode):
            return ("the adaptive law's estimate carries its approximation error h^ - h as a force: there is no "
                    'force to close the loop on (use hogan or force_cancel)')
        if self._law.needs_wrench and self.wrench_fallback:
            return f"hogan's force sensor is lost ({self.wrench_fallback_reason}); reset_fault once it is back"
        if not self._law.needs_wrench and (self._estimate_failed or not self._estimate_exists()):
            return 'the model gives no estimate at the last state (the task-space inertia is singular there)'
        return ''

    def _estimate_exists(self) -> bool:
        """Whether the estimator can weigh the last state answered: its test, the Cholesky factor of Λ^-1."""
        if self._answered_state is None:
            return True  # nothing seen yet: the first step tells (and the loop holds until it does)
        _, q, dq = self._answered_state
        q = np.asarray(q, dtype=float)
        _, _, jacobian, _, mass_inverse, _ = self.model.control_terms(q, np.asarray(dq, dtype=float))
        rows = jacobian[self.task.rows]
        return lapack.dpotrf(rows @ mass_inverse @ rows.T)[1] == 0

    def start_force_control(self) -> str:
        problem = self._force_source_problem()
        if problem:
            raise ForceControlError(f'cannot start force control: {problem}')
        if self._calibration is not None:
            raise ForceControlError('cannot start force control while the estimate is being calibrated')
        loop = self.force_loop
        resumed = loop.releasing
        loop.start()
        self._reported.clear()
        self._update_shaping()
        text = (f"force control on ({'resumed from a shift of ' + _mm(loop.shift) if resumed else 'from /reference'}"
                f'): {self._describe_target()}')
        self._log('info', text)
        return text

    def stop_force_control(self) -> str:
        self.force_loop.stop()
        text = (f'force control stopping: the equilibrium returns to /reference from {_mm(self.force_loop.shift)} at '
                f"{self.force_loop.settings.approach_speed:g} m/s")
        self._log('info', text)
        return text

    def set_target_wrench(self, frame: str, values) -> str:
        """The target of the force loop: ``values`` 3 forces or 6 (force and a zero moment) in ``frame``: '' (the
        selection frame), the base frame's or the tool frame's name."""
        self.force_loop.set_target(self._target_along_axes(frame, values))
        text = f'target: {self._describe_target()}'
        self._log('info', text)
        return text

    def on_target_wrench(self, ns: int, frame: str, values, wall: float):
        """A target wrench message (stamp ``ns``): checked now, applied from its step on sim time (at once if that
        step was answered already) or at once off sim time. Returns a command if one waited for it (never)."""
        try:
            along = self._target_along_axes(frame, values)
            self.force_loop.settings.checked_target(along)
        except ForceControlError as error:
            self.reject_input('target wrench', f'{error} (t = {ns / 1e9:.6f} s)', wall)
            return None
        if self.sim_time and (self._last_ns is None or ns > self._last_ns):
            self._targets[ns] = along
            self._update_shaping()
        else:
            self.force_loop.set_target(along)
            self._log('info', f'target from t = {ns / 1e9:.6f} s: {self._describe_target()}')
        return None

    def _target_along_axes(self, frame: str, values) -> tuple:
        """``values`` (force, or force and moment) in ``frame`` as forces along the selection frame's axes."""
        try:
            array = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ForceControlError(f'a target wrench needs 3 or 6 numbers, got {values!r}') from None
        if array.size not in (3, 6) or not np.all(np.isfinite(array)):
            raise ForceControlError(f'a target wrench needs 3 or 6 finite numbers, got {array.tolist()}')
        if array.size == 6 and np.any(array[3:]):
            raise ForceControlError(f'the target has a moment {array[3:].tolist()} N m: force control regulates '
                                    'forces only (the orientation follows /reference)')
        force = array[:3]
        selection_frame = self.force_loop.settings.frame
        names = {'': selection_frame, self.model.base_frame: 'base', self.model.tool_frame: 'tool'}
        if frame not in names:
            raise ForceControlError(f'a target in frame {frame!r}: use the base frame {self.model.base_frame!r}, the '
                                    f"tool frame {self.model.tool_frame!r} or '' (the {selection_frame} frame)")
        given = names[frame]
        if given != selection_frame:
            if not self.task.has_orientation or self._reference is None:
                raise ForceControlError(f'a target in the {given} frame needs the tool orientation the reference '
                                        'holds (task pose, a reference received): give it in the '
                                        f'{selection_frame} frame')
            rotation = np.asarray(self._reference.rotation)
            force = rotation @ force if given == 'tool' else rotation.T @ force
            force = np.where(np.abs(force) > 1e-9 * max(np.abs(force).max(), 1e-300), force, 0.0)
        linear = min(self.task.dimension, 3)
        missing = [AXES[i] for i in range(linear, 3) if force[i] != 0.0]
        if missing:
            raise ForceControlError(f'the target pushes along {", ".join(missing)}, which task {self.task.name!r} '
                                    f'does not have (its coordinates: {", ".join(self.task.axes)})')
        return tuple(force.tolist())

    def _describe_target(self) -> str:
        loop = self.force_loop
        axes = ', '.join(f'{AXES[i]} {loop.target[i]:g} N' for i in range(3) if loop.settings.selection[i])
        return f'{axes} along the {loop.settings.frame} frame'

    def start_calibration(self) -> str:
        """Begin a calibration of the estimate (the tool must be free of contact within calibration.amplitude_m)."""
        if self.force_loop.engaged:
            raise ForceControlError('cannot calibrate while force control is on: the calibration needs free space')
        if self._calibration is not None:
            raise ForceControlError('a calibration is already running')
        self._begin_calibration()
        excitation = self._calibration.excitation
        text = (f'calibrating the estimate: {excitation.duration:g} s of motion, {excitation.amplitude * 1e3:g} mm '
                'about /reference on each axis (keep it free of contact)')
        self._log('info', text)
        return text

    def _begin_calibration(self) -> None:
        self._calibration = _CalibrationRun(self.config.calibration.excitation,
                                            ResidualRecorder(self.model, self.config.period))
        self._update_shaping()

    @property
    def task(self):
        return self.laws['force_cancel'].task

    # ---- the step -------------------------------------------------------------------------------------------------
    def _shaped_step(self, state, law, reference, wrench, wall: float):
        """The step with the reference shaped (the force loop's shift, a calibration's motion), then the loop fed."""
        ns, q, dq = state
        if self._targets:
            self._apply_due_targets(ns)
        calibration, loop = self._calibration, self.force_loop
        if calibration is not None:
            now = stamp_time(ns, self.config.rate)
            if calibration.start_t is None:
                calibration.start_t = now
            reference = calibration.excitation.shape(reference, now - calibration.start_t)
        if loop.engaged:
            if loop.stiffness is None or law.mode != self._loop_law:
                self._loop_law_changed(law, q, reference)
            reference = loop.shape(reference)
        command = self._step(state, law, reference, wrench, wall)
        if command.kind != 'control':
            return command  # the law failed: the safe command, and the loop holds
        t = self._last_t
        estimate = command.estimate
        if loop.engaged:
            if self._law.needs_wrench:  # Hogan's sensor; in its fallback there is none
                force = None if wrench is None else wrench[:3]
            else:
                if estimate is None:
                    estimate = self._estimate(law.mode, t, q, dq, reference)
                self._estimate_failed = estimate is None
                force = None if estimate is None else estimate[:3]
            if force is None or self._law.needs_wrench or self.config.estimator.ready:
                loop.advance(t, force)
            else:
                loop.hold(t)  # the estimate's first sample after a restart: nothing to read yet
            self._report_loop(t)
        if calibration is not None:
            self._calibration_step(calibration, t, q, dq, command.efforts, wrench)
        if command.estimate is None and not law.needs_wrench:
            command.estimate = estimate  # computed for the loop: published too (a recorder sees every step)
        self._update_shaping()
        return command

    def _loop_law_changed(self, law, q, reference) -> None:
        """The loop's contact stiffness for the law of this step; when another law took over while pressing, the
        shift moves once so that it presses what the old one did (ForceLoop.rebase)."""
        loop, previous = self.force_loop, self._loop_law
        stiffness = self._contact_stiffness(law, q, loop.axes(reference.rotation))
        if loop.stiffness is None:
            loop.stiffness = stiffness
        else:
            move = loop.rebase(stiffness)
            if np.any(move):
                change = f'{law.mode} takes over from {previous}' if previous not in ('', law.mode) else \
                    'new parameters change the law\'s contact stiffness'
                self._log('warn', f'force control: {change} while pressing; the equilibrium moves by {_mm(move)} '
                                  'to press as before')
        self._loop_law = law.mode

    def _apply_due_targets(self, ns: int) -> None:
        for stamp in sorted(self._targets):
            if stamp > ns:
                break
            self.force_loop.set_target(self._targets.pop(stamp))
            self._log('info', f'target from t = {stamp / 1e9:.6f} s: {self._describe_target()}')
        self._update_shaping()

    def _contact_stiffness(self, law, q, axes) -> np.ndarray:
        """The law's static contact stiffness along each axis (N/m; force_control's module docstring): s^T K s for
        Hogan, 1 / (s^T K^-1 M (Λ^-1)_tt s) for the sensorless laws, Λ^-1 of the model at ``q``."""
        impedance = self.config.impedance
        linear = min(impedance.dimension, 3)
        compliance = np.linalg.inv(impedance.stiffness[:linear, :linear])
        if not law.needs_wrench:
            q = np.asarray(q, dtype=float)
            _, _, jacobian, _, mass_inverse, _ = self.model.control_terms(q, np.zeros_like(q))
            translation = jacobian[:linear]
            compliance = compliance @ impedance.inertia[:linear, :linear] @ (translation @ mass_inverse
                                                                             @ translation.T)
        stiffness = np.ones(3)
        for i in range(3):
            axis = np.asarray(axes, dtype=float)[:linear, i]
            along = float(axis @ compliance @ axis)
            if along > 0.0:
                stiffness[i] = 1.0 / along
        return stiffness

    def _report_loop(self, t: float) -> None:
        """Log each condition of the loop once when it begins (again after it ended)."""
        loop = self.force_loop
        conditions = {
            'at_limit': loop.at_limit and f'force control at its deviation limit at t = {t:.3f} s: no surface within '
                                          f'{loop.settings.max_deviation:g} m of /reference; the equilibrium holds',
            'no_force': loop.force_lost and f'force control has no force to close on at t = {t:.3f} s (the '
                                            f"{'sensor' if self._law.needs_wrench else 'estimate'} is lost): the "
                                            'equilibrium holds',
            'contact': bool(np.any(loop.contact)) and f'force control in contact at t = {t:.3f} s',
            'off': not loop.engaged and f'force control off at t = {t:.3f} s (back at /reference)'}
        for name, text in conditions.items():
            if text and name not in self._reported:
                self._reported.add(name)
                self._log('warn' if name in ('at_limit', 'no_force') else 'info', text)
                self.status_changed = self.status_changed or name in ('at_limit', 'no_force')
            elif not text:
                self._reported.discard(name)

    def _calibration_step(self, calibration, t: float, q, dq, efforts, wrench) -> None:
        if wrench is not None and math.sqrt(sum(v * v for v in wrench[:3])) > self.force_loop.settings.contact_force:
            self._calibration = None
            self.calibration_message = (f'calibration cancelled at t = {t:.3f} s: the sensor measures '
                                        f'{math.sqrt(sum(v * v for v in wrench[:3])):.3g} N (it needs free space)')
            self._log('error', self.calibration_message)
            return
        calibration.recorder.record(q, dq, efforts)
        if t - calibration.start_t + 0.5 * self.period >= calibration.excitation.duration:
            self._finish_calibration(calibration, t)

    def _finish_calibration(self, calibration, t: float) -> None:
        self._calibration = None
        try:
            result = calibration.recorder.fit(self.model.joint_names)
        except ConfigurationError as error:
            self.calibration_message = f'calibration failed at t = {t:.3f} s: {error}'
            self._log('error', self.calibration_message)
            return
        self.calibration_result = result
        self.config.estimator.residual = result
        self.calibrations += 1
        before, after = result.report['rms_before_nm'], result.report['rms_after_nm']
        self.calibration_message = (f'calibrated at t = {t:.3f} s from {result.report["samples"]} samples: joint '
                                    f'residual RMS {max(before):.3g} -> {max(after):.3g} N m (largest joint)')
        path = self.config.calibration.file
        if path:
            try:
                result.save(path)
                self.calibration_message += f'; kept in {path}'
            except OSError as error:
                self.calibration_message += f'; NOT saved to {path}: {error.strerror}'
        self._log('info', self.calibration_message)
        if self._autostart_pending:
            self._autostart_pending = False
            self.start_force_control()

    # ---- configuration, episodes, status ----------------------------------------------------------------------------
    def _check_pressing_change(self, fresh) -> None:
        """ConfigurationError if the running loop cannot take ``fresh`` (a Configuration)."""
        loop = self.force_loop
        if not loop.engaged:
            return
        settings = fresh.force_control
        if (settings.frame, settings.selection) != (loop.settings.frame, loop.settings.selection):
            raise ConfigurationError('force control is on: stop it before changing force_control.frame or selection')
        if fresh.params['mode'] == 'adaptive':
            raise ConfigurationError('force control is on: stop it before switching to mode adaptive (no sound '
                                     'force to close the loop on)')

    def _adopt_pressing(self, fresh, old_params: dict) -> None:
        self.force_loop.configure(fresh.force_control)
        self._loop_law = ''  # the contact stiffness is taken again at the next step (and the shift rebased)
        self.force_loop.period = fresh.period
        if fresh.params['calibration.file'] != old_params['calibration.file']:
            self.calibration_result = fresh.calibration.loaded
        fresh.estimator.residual = self.calibration_result

    def _reset_pressing(self) -> None:
        self.force_loop.reset()
        self._targets.clear()
        self._calibration = None
        self._reported.clear()
        self._start_episode()

    def pressing_status(self) -> dict:
        loop = self.force_loop
        values = {'force_control': loop.phase, 'force_control_frame': loop.settings.frame,
                  'force_target_n': loop.target.tolist(), 'force_feedback_n': loop.force.round(6).tolist(),
                  'force_shift_m': loop.shift.round(6).tolist(), 'force_limit_hits': loop.limit_hits,
                  'over_force_steps': loop.over_force_steps, 'calibrating': self._calibration is not None,
                  'calibrated': self.calibration_result is not None, 'calibrations': self.calibrations}
        if self.calibration_message:
            values['calibration'] = self.calibration_message
        return values

    def pressing_health(self):
        """(WARN message) of a loop that cannot press as asked, or None."""
        loop = self.force_loop
        if loop.phase == 'at_limit':
            return (f'force control at its deviation limit: no surface within {loop.settings.max_deviation:g} m of '
                    '/reference; holding')
        if loop.phase == 'no_force':
            return 'force control has no force to close on (sensor or estimate lost): the equilibrium holds'
        return None


def _mm(shift) -> str:
    return f'{np.round(np.asarray(shift) * 1e3, 2).tolist()} mm'
