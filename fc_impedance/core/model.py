"""What the laws, the wrench estimator, the controller and the plants need of a robot model.

Two models implement it: ``fc_impedance.core.robot.RobotModel`` (any serial arm from its URDF, through Pinocchio) and
``fc_impedance.core.arm.TwoLinkArm`` (the paper's planar arm in closed form, whose tool moves in the x-y plane of its
base frame). Everything downstream takes a model, never the kind of model: the paper's arm is one configuration of
the general code, with its fast path inside its own laws (``fc_impedance.core.laws``).

Conventions: q, q' and torques are in ``joint_names`` order; positions, velocities, forces and Jacobian rows are in
``base_frame`` axes, at the origin of ``tool_frame``; Jacobians are 6 × n (linear rows, then angular).
"""

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True, eq=False)
class RobotState:
    """Everything the laws need at one sample; arrays are owned by the state (no aliasing with the model)."""

    #: Tool frame origin (m) and orientation (3×3) in the base frame.
    position: np.ndarray
    rotation: np.ndarray
    #: 6 × n: rows 0–2 linear velocity of the tool origin, rows 3–5 angular velocity, base-frame axes.
    jacobian: np.ndarray
    #: J'(q, q') q' (6): classical acceleration of the tool origin at q'' = 0 (linear), angular part.
    jacobian_dot_velocity: np.ndarray
    #: D(q) (n × n), C(q, q') q' + g(q) (n); None when only kinematics were asked for.
    mass_matrix: np.ndarray | None = None
    nonlinear_effects: np.ndarray | None = None


class ArmModel(Protocol):
    """The model interface (see the module docstring)."""

    joint_names: tuple
    dof: int
    base_frame: str
    tool_frame: str
    #: Movable joints of the description the model holds still, {name: position}.
    locked_positions: dict
    #: Per joint, from the description (inf where it gives none).
    effort_limits: np.ndarray

    def control_terms(self, q, dq):
        """(position, rotation, J (6 × n), J' q' (6), D^-1 (n × n), C q' + g (n)): the laws' hot path."""

    def state(self, q, dq, dynamics: bool = True) -> RobotState:
        """The same as a RobotState, with D itself (for analysis and checks, not the loop)."""

    def gravity_torque(self, q) -> np.ndarray:
        """g(q): what holds the arm still (the safe state)."""

    def tool_pose(self, q):
        """(position, rotation) of the tool frame in the base frame."""
