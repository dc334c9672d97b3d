"""The builtin engine for any URDF: D q'' + C q' + g = tau - J_c^T F, Pinocchio's ABA, RK4 substeps, a plane wall.

The contact point is the tool frame's origin plus ``contact_offset`` (tool-frame axes); J_c is its linear
Jacobian and F the PlaneWall's force on the wall at that point (base frame); about the tool origin F has the moment
(R contact_offset) × F (``contact_wrench``). Between control samples the torque is
held and the interval is integrated in ``substeps`` RK4 steps, as the paper's closed-form plant does
(fc_sim/core/plant.py, which stays the fast path for the paper's arm; test/test_pinocchio_plant.py checks both agree).
"""

import math

import numpy as np
import pinocchio as pin

from fc_impedance.core.errors import ConfigurationError, DivergenceError
from fc_impedance.core.robot import RobotModel
from fc_sim.core.contact import PlaneWall


class PinocchioPlant:
    """Implements fc_sim.core.engine.Plant for a RobotModel (the plant's own instance) and a PlaneWall."""

    def __init__(self, robot: RobotModel, wall: PlaneWall, substeps: int = 4, contact_offset=(0.0, 0.0, 0.0),
                 max_joint_speed: float = math.inf):
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ConfigurationError(f'physics substeps must be an integer >= 1, got {substeps!r}')
        offset = np.asarray(contact_offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ConfigurationError(f'contact_offset needs 3 finite values (m, tool frame), got {offset.tolist()}')
        self.robot, self.substeps = robot, substeps
        self.max_joint_speed = max_joint_speed
        self.joint_names = robot.joint_names
        model = robot.model
        tool = model.frames[robot._tool_id]
        placement = tool.placement * pin.SE3(np.eye(3), offset)
        self._contact_id = model.addFrame(pin.Frame('fc_contact_point', tool.parentJoint, robot._tool_id, placement,
                                                    pin.FrameType.OP_FRAME))
        robot.data = model.createData()  # the model gained a frame
        self.data = robot.data
        self._world_to_base = robot.base_to_world()[0].T
        self.set_wall(wall)
        self.reset(np.zeros(robot.dof), np.zeros(robot.dof))

    def check_wall(self, wall: PlaneWall) -> None:
        """Raise ConfigurationError unless this plant can model ``wall`` (smooth)."""
        if wall.friction > 0.0:
            raise ConfigurationError('the builtin engine models a smooth wall only (wall.friction = 0); use engine '
                                     'mujoco for friction')

    def set_wall(self, wall: PlaneWall) -> None:
        """Another wall from the next step on (a live parameter change)."""
        self.check_wall(wall)
        rotation, origin = self.robot.base_to_world()
        # The wall in the URDF root's frame, where Pinocchio works: n_w = R n, p_w = R p + o.
        self.wall = wall
        self._normal = rotation @ np.asarray(wall.normal)
        self._point = rotation @ np.asarray(wall.point) + origin
        self._k, self._c = wall.stiffness, wall.damping

    def reset(self, positions, velocities) -> None:
        q = np.asarray(positions, dtype=float)
        dq = np.asarray(velocities, dtype=float)
        for name, value in (('initial positions', q), ('initial velocities', dq)):
            if value.shape != (self.robot.dof,) or not np.all(np.isfinite(value)):
                raise ConfigurationError(f'{name} need {self.robot.dof} finite values (joints '
                                         f'{list(self.joint_names)}), got {value.tolist()}')
        self._q, self._dq = self.robot._tree(q).copy(), self.robot._tree(dq).copy()
        self.time = 0.0

    @property
    def position(self) -> np.ndarray:
        return self.robot._ordered(self._q)

    @property
    def velocity(self) -> np.ndarray:
        return self.robot._ordered(self._dq)

    def joint_state(self):
        """(q, q') as tuples of floats."""
        return tuple(self.position.tolist()), tuple(self.velocity.tolist())

    def sample(self):
        """(q, q', W) as tuples of floats: what a loop reads each step (W: ``contact_wrench``, base frame)."""
        q, dq = self.joint_state()
        return q, dq, tuple(self.contact_wrench().tolist())

    def holding_torque(self) -> np.ndarray:
        """g(q) of the plant's own model: what holds the arm still against gravity."""
        return self.robot.gravity_torque(self.position)

    def _contact(self, q, dq):
        """(normal force magnitude, contact point world, contact velocity world) at (q, q') (tree order)."""
        model, data = self.robot.model, self.data
        pin.forwardKinematics(model, data, q, dq)
        point = pin.updateFramePlacement(model, data, self._contact_id).translation
        velocity = pin.getFrameVelocity(model, data, self._contact_id, pin.LOCAL_WORLD_ALIGNED).linear
        n, o = self._normal, self._point
        depth = (point[0] - o[0]) * n[0] + (point[1] - o[1]) * n[1] + (point[2] - o[2]) * n[2]
        if depth <= 0.0:
            return 0.0, point, velocity
        force = self._k * depth + self._c * (velocity[0] * n[0] + velocity[1] * n[1] + velocity[2] * n[2])
        return (force if force > 0.0 else 0.0), point, velocity

    def _acceleration(self, q, dq, tau):
        model, data = self.robot.model, self.data
        force, _, _ = self._contact(q, dq)
        if force > 0.0:
            jacobian = pin.computeFrameJacobian(model, data, q, self._contact_id, pin.LOCAL_WORLD_ALIGNED)[:3]
            tau = tau - jacobian.T @ (force * self._normal)
        return pin.aba(model, data, q, dq, tau)

    def contact_force(self) -> np.ndarray:
        force, _, _ = self._contact(self._q, self._dq)
        return self._world_to_base @ (force * self._normal)

    def contact_wrench(self) -> np.ndarray:
        force, point, _ = self._contact(self._q, self._dq)
        if force == 0.0:  # free space: no force, no moment (most steps: skip the tool's placement)
            return np.zeros(6)
        fx, fy, fz = (force * self._normal).tolist()
        origin = pin.updateFramePlacement(self.robot.model, self.data, self.robot._tool_id).translation
        lx, ly, lz = (point - origin).tolist()
        # lever x force by components (np.cross costs about 30 us a call)
        moment = np.array([ly * fz - lz * fy, lz * fx - lx * fz, lx * fy - ly * fx])
        return np.concatenate([self._world_to_base @ np.array([fx, fy, fz]), self._world_to_base @ moment])

    def contact_point(self) -> np.ndarray:
        _, point, _ = self._contact(self._q, self._dq)
        rotation, origin = self.robot.base_to_world()
        return rotation.T @ (point - origin)

    def step(self, torque, dt: float) -> None:
        tau = self.robot._tree(np.asarray(torque, dtype=float))
        h = dt / self.substeps
        q, dq = self._q, self._dq
        accel = self._acceleration
        for _ in range(self.substeps):  # q + v is Pinocchio's integrate for the 1-DoF joints RobotModel allows
            a1 = accel(q, dq, tau)
            v2 = dq + 0.5 * h * a1
            a2 = accel(q + 0.5 * h * dq, v2, tau)
            v3 = dq + 0.5 * h * a2
            a3 = accel(q + 0.5 * h * v2, v3, tau)
            v4 = dq + h * a3
            a4 = accel(q + h * v3, v4, tau)
            q = q + h / 6.0 * (dq + 2.0 * v2 + 2.0 * v3 + v4)
            dq = dq + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        speed = float(np.max(np.abs(dq))) if dq.size else 0.0
        if not (np.all(np.isfinite(q)) and math.isfinite(speed) and speed <= self.max_joint_speed):
            raise DivergenceError(
                f'the plant diverged at t = {self.time + dt:.4f} s (q = {np.round(self.robot._ordered(q), 4).tolist()}'
                f", max |q'| = {speed:.4g} rad/s, limit {self.max_joint_speed:g}); the loop is unstable: check the "
                'control rate, the delay and the gains')
        self._q, self._dq = q, dq
        self.time += dt
