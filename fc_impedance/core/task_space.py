"""Task spaces: which coordinates of the tool the impedance acts on, and their error against a reference.

- ``planar_xy``: x–y translation of the tool origin in the base frame (the paper: the arm's plane).
- ``position``:  3-D translation of the tool origin.
- ``pose``:      translation and orientation; the orientation error is the rotation vector log(R R_d^T) (base-frame
                 axes), whose rate is the angular velocity error for small errors: each of its three rows gets its
                 own M, B, K like a translation.

A reference sample (``PoseSample``) always carries a 3-D position, velocity and acceleration and an orientation
held still (R_d; zero angular velocity and acceleration); a task takes the rows it uses.
"""

import numpy as np

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.reference import PoseSample  # noqa: F401 (the task's reference sample, defined with the paths)
from fc_impedance.core.scipy_linalg import lapack

#: Rows of the 6-row Jacobian (linear, then angular) each task uses.
TASK_ROWS = {'planar_xy': (0, 1), 'position': (0, 1, 2), 'pose': (0, 1, 2, 3, 4, 5)}
TASKS = tuple(TASK_ROWS)
#: Names of the task coordinates (also the names of the adaptive weight columns).
AXIS_NAMES = ('x', 'y', 'z', 'rx', 'ry', 'rz')


class TaskSpace:
    """One of TASKS; ``errors`` gives (e, e') of the task coordinates, ``rows`` selects them from J."""

    def __init__(self, name: str):
        if name not in TASK_ROWS:
            raise ConfigurationError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
        self.name = name
        self.rows = np.array(TASK_ROWS[name])
        self.dimension = len(self.rows)
        self.axes = AXIS_NAMES[:self.dimension]
        self._linear = min(self.dimension, 3)
        self.has_orientation = self.dimension == 6
        if self.has_orientation:  # the orientation error's log map; the translation tasks need no Pinocchio
            import pinocchio
            self._log3 = pinocchio.log3

    def desired(self, reference: PoseSample):
        """(x_d', x_d'') in task coordinates (the orientation is held: zero rate and acceleration)."""
        k = self._linear
        if not self.has_orientation:
            return reference.velocity[:k], reference.acceleration[:k]
        zeros = np.zeros(3)
        return np.concatenate([reference.velocity, zeros]), np.concatenate([reference.acceleration, zeros])

    def errors(self, position, rotation, task_velocity, reference: PoseSample):
        """(e, e') for the tool at (position, rotation) moving with task velocity J_task q' (base frame)."""
        k = self._linear
        velocity_desired, _ = self.desired(reference)
        if not self.has_orientation:
            return position[:k] - reference.position[:k], task_velocity - velocity_desired
        orientation_error = self._log3(rotation @ reference.rotation.T)
        error = np.concatenate([position - reference.position, orientation_error])
        return error, task_velocity - velocity_desired

    def targets(self, position, rotation, task_velocity, reference: PoseSample):
        """(e, e', x_d'') in one pass: what a law needs of the reference at one sample (no copies beyond them)."""
        k = self._linear
        if not self.has_orientation:
            return (position[:k] - reference.position[:k], task_velocity - reference.velocity[:k],
                    reference.acceleration[:k])
        error = np.empty(6)
        error[:3] = position - reference.position
        error[3:] = self._log3(rotation @ reference.rotation.T)
        rate = task_velocity.copy()
        rate[:3] -= reference.velocity
        acceleration = np.zeros(6)
        acceleration[:3] = reference.acceleration
        return error, rate, acceleration

    def task_position(self, position, rotation, reference_rotation=None):
        """The task coordinates of a tool pose: the position rows and, for ``pose``, log(R R_d^T)."""
        if not self.has_orientation:
            return np.asarray(position)[:self._linear]
        held = np.eye(3) if reference_rotation is None else reference_rotation
        return np.concatenate([position, self._log3(rotation @ held.T)])

    def wrench_rows(self, wrench) -> np.ndarray:
        """The task components of a base-frame wrench [Fx, Fy, Fz, Tx, Ty, Tz] at the tool origin."""
        return np.asarray(wrench, dtype=float)[self.rows]


def rotation_from_rpy(rpy) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw (rad) as a rotation matrix: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    values = np.asarray(rpy, dtype=float)
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ConfigurationError(f'an orientation as roll, pitch, yaw needs 3 finite values, got {values.tolist()}')
    if not values.any():
        return np.eye(3)
    import pinocchio
    return pinocchio.rpy.rpyToMatrix(*values)


#: How the force-cancel law's feedback weights the task rows: 'full' (eq. 12 as written, Λ) or 'decoupled'
#: (the block-diagonal Λ_bd of the pose task's translation and rotation rows).
COUPLINGS = ('full', 'decoupled')
#: The translation and rotation rows of the pose task.
_BLOCKS = (slice(0, 3), slice(3, 6))


def block_diagonal_inertia_times(inverse_inertia, vector) -> np.ndarray:
    """Λ_bd v for the pose task: the translation and the rotation block of Λ^-1 (6 × 6) each inverted on its own
    (a block of a positive definite matrix is positive definite, so each has a Cholesky factor). ``vector``: (6,)
    or (6, m)."""
    result = np.empty(np.shape(vector))
    for rows in _BLOCKS:
        factor, _ = lapack.dpotrf(inverse_inertia[rows, rows])
        result[rows] = lapack.dpotrs(factor, vector[rows])[0]
    return result
