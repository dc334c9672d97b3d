"""The plant interface every simulation engine implements, so the offline runner and the simulator node take any.

An engine owns the true arm (its own model: it may differ from the controller's) and the wall. Between two control
samples the torque is held (zero-order hold) and the engine integrates the interval its own way (RK4 substeps of
Pinocchio's ABA for ``builtin``, MuJoCo's integrator for ``mujoco``).

State and torque are numpy arrays over the *commanded* joints, in ``joint_names`` order; joints of the URDF that are
not commanded (a gripper's fingers) are held by the engine at their configured positions. Forces are the force the
arm exerts on the wall (F_ext of eq. 8), in the robot's base frame.
"""

from typing import Protocol

import numpy as np

#: The engines the simulator knows (``engine`` parameter).
ENGINES = ('builtin', 'mujoco')


class Plant(Protocol):
    """What the runner and the simulator node need of an engine."""

    #: Names of the commanded joints, the order of ``position``, ``velocity`` and ``step``'s torque.
    joint_names: tuple
    #: Simulated time (s) since the last reset.
    time: float

    def reset(self, positions, velocities) -> None:
        """Put the arm at (q, q') for the commanded joints, time 0. Raises ConfigurationError on a bad state."""

    @property
    def position(self) -> np.ndarray:
        """q (rad), a copy."""

    @property
    def velocity(self) -> np.ndarray:
        """q' (rad/s), a copy."""

    def joint_state(self):
        """(q, q') as tuples of floats: what a loop reads every step."""

    def sample(self):
        """(q, q', W) as tuples of floats: the loop's reading of each step, W = ``contact_wrench`` (6 values)."""

    def holding_torque(self) -> np.ndarray:
        """The torque that holds the arm still against its weight, from the plant's own model (a real arm's
        controller holds it so when its commands stop)."""

    def contact_force(self) -> np.ndarray:
        """Force (N, 3-vector, base frame) the arm exerts on the wall at the current state."""

    def contact_point(self) -> np.ndarray:
        """The tool's contact point (m, 3-vector, base frame) at the current state."""

    def contact_wrench(self) -> np.ndarray:
        """[F; (c - o) × F] (N, N m, base frame): the force on the wall and its moment about the tool frame's origin
        o (c the contact point, o + contact_offset in tool axes), the wrench a task law at the tool origin reads."""

    def step(self, torque, dt: float) -> None:
        """Advance by dt with ``torque`` (N m, one per commanded joint) held; raise DivergenceError on a
        non-finite or runaway state (the state is then left at its last finite value)."""
