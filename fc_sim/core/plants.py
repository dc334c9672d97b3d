"""The simulator's engine from its parameters: what the simulator node and the offline runner both build.

- ``builtin``: the paper's closed-form arm (``fc_sim.core.plant.ArmPlant``, RK4 on plain floats) when no URDF is
  given, else any URDF through Pinocchio (``fc_sim.core.pinocchio_plant.PinocchioPlant``, RK4 of its ABA);
- ``mujoco``: the URDF (or the paper's arm from ``urdf/two_link_arm.urdf``) in MuJoCo, with the joint effects the
  controller's model does not know (armature, damping, friction).
All implement ``fc_sim.core.engine.Plant``.
"""

from pathlib import Path

import numpy as np

from fc_impedance.core.builders import arm_from_parameters, robot_from_parameters, uses_urdf
from fc_impedance.core.errors import ConfigurationError
from fc_sim.core.contact import PlaneWall, Wall
from fc_sim.core.engine import ENGINES

#: The paper's arm and wall as URDF (package share: urdf/two_link_arm.urdf).
PAPER_URDF = Path(__file__).resolve().parents[2] / 'urdf' / 'two_link_arm.urdf'


def plane_wall_from_parameters(sim: dict) -> PlaneWall:
    return PlaneWall(tuple(sim['wall.point']), tuple(sim['wall.normal']), sim['wall.stiffness'], sim['wall.damping'],
                     sim['wall.friction'])


def plant_from_parameters(sim: dict, relative_to=None, engine: str | None = None, substeps: int | None = None):
    """The simulator's engine (``engine`` overrides the parameter), at the initial state."""
    engine = sim['engine'] if engine is None else engine
    substeps = substeps or sim['physics_substeps']
    robot = robot_from_parameters(sim, relative_to, sim['arm.gravity']) if uses_urdf(sim) else None
    wall = plane_wall_from_parameters(sim)
    if engine == 'builtin':
        if robot is None:
            from fc_sim.core.plant import ArmPlant
            plant = ArmPlant(arm_from_parameters(sim, 'arm'), Wall.from_plane(wall), (0.0, 0.0), (0.0, 0.0),
                             sim['max_joint_speed'], substeps)
        else:
            from fc_sim.core.pinocchio_plant import PinocchioPlant
            plant = PinocchioPlant(robot, wall, substeps, sim['contact_offset'], sim['max_joint_speed'])
    elif engine == 'mujoco':
        plant = mujoco_plant_from_parameters(sim, robot, wall, substeps, relative_to)
    else:
        raise ConfigurationError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    joints = len(sim['joint_names'])
    for name in ('initial_positions', 'initial_velocities'):
        if len(sim[name]) != joints:
            raise ConfigurationError(f'simulator parameter {name} needs {joints} values (one per joint of '
                                     f'joint_names), got {sim[name]!r}')
    plant.reset(np.asarray(sim['initial_positions'], dtype=float), np.asarray(sim['initial_velocities'], dtype=float))
    return plant


def mujoco_plant_from_parameters(sim: dict, robot, wall, substeps: int, relative_to=None):
    """MujocoPlant from simulator parameters: the URDF of ``robot`` (a RobotModel; None: the paper's arm), the wall,
    the joint effects the controller's model does not know. Not reset: the caller puts it at its initial state."""
    from fc_sim.core.mujoco_plant import MujocoPlant
    options = dict(armature=sim['joint_armature'], joint_damping=sim['joint_damping'],
                   joint_friction=sim['joint_friction'], control_period=1.0 / sim['control_rate_hz'],
                   substeps=substeps, max_joint_speed=sim['max_joint_speed'])
    if robot is None:
        return MujocoPlant(PAPER_URDF.read_text(), tuple(sim['joint_names']), 'base_link', 'tool0', (0.0, 0.0, 0.0),
                           wall, gravity=sim['arm.gravity'], **options)
    from fc_impedance.core.robot import read_description
    urdf_text, _ = read_description(sim['robot_description'], sim['robot_description_file'], relative_to)
    return MujocoPlant(urdf_text, robot.joint_names, robot.base_frame, robot.tool_frame, tuple(sim['contact_offset']),
                       wall, robot.locked_positions, gravity=robot.gravity, **options)


def paper_mujoco_plant(scenario, urdf_text: str | None = None, substeps: int | None = None,
                       integrator: str = 'rk4', **options):
    """A MujocoPlant of the paper's arm (from its URDF) against a scenario's wall, at the scenario's state, with
    MuJoCo options of its own (integrator, armature, ...). The URDF carries the paper's masses."""
    from fc_sim.core.mujoco_plant import MujocoPlant
    urdf_text = urdf_text if urdf_text is not None else PAPER_URDF.read_text()
    simulator = scenario.simulator
    plant = MujocoPlant(urdf_text, ('joint1', 'joint2'), 'base_link', 'tool0', (0.0, 0.0, 0.0),
                        plane_wall_from_parameters(simulator), control_period=scenario.control_period,
                        substeps=substeps or simulator['physics_substeps'], integrator=integrator,
                        max_joint_speed=simulator['max_joint_speed'], **options)
    plant.reset(*scenario.initial_state())
    return plant
