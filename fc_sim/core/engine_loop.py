"""MuJoCo plants for scenarios; the loop over any ``Plant`` is ``fc_sim.core.runner.run_with_plant``.

The same sample–command–hold sequence as ``fc_sim.core.runner.run_scenario``: at t_k the plant's state, contact
point and contact force are read, the reference is sampled, the law computes tau_k (Hogan reads the force), the
limiter clips it, the law advances by T, and the plant integrates [t_k, t_k + T] with tau_k held. The paper's plane
is the base frame's x-y plane (``urdf/two_link_arm.urdf``'s ``base_link``), so x = contact_point()[:2] and
F = contact_force()[:2].
"""

from pathlib import Path

from fc_sim.core.mujoco_plant import MujocoPlant
from fc_sim.core.runner import run_with_plant  # noqa: F401 (the loop, re-exported for the engine's users)
from fc_sim.core.scenario import Scenario

#: The paper's arm and wall as URDF (package share: urdf/two_link_arm.urdf).
PAPER_URDF = Path(__file__).resolve().parents[2] / 'urdf' / 'two_link_arm.urdf'


def paper_mujoco_plant(scenario: Scenario, urdf_text: str | None = None, substeps: int | None = None,
                       integrator: str = 'rk4', **options) -> MujocoPlant:
    """A MujocoPlant of the paper's arm (from its URDF) against the scenario's wall, at the scenario's state.

    The URDF carries the paper's masses; the scenario's ``arm.*`` plant parameters are not read here.
    """
    urdf_text = urdf_text if urdf_text is not None else PAPER_URDF.read_text()
    simulator = scenario.simulator
    wall = scenario.plane_wall()
    plant = MujocoPlant(urdf_text, ('joint1', 'joint2'), 'base_link', 'tool0', (0.0, 0.0, 0.0), wall,
                        control_period=scenario.control_period,
                        substeps=substeps or simulator['physics_substeps'], integrator=integrator,
                        max_joint_speed=simulator['max_joint_speed'], **options)
    plant.reset(*scenario.initial_state())
    return plant


def mujoco_plant_from_parameters(sim: dict, robot, wall, substeps: int, relative_to=None) -> MujocoPlant:
    """MujocoPlant from simulator parameters: the URDF of ``robot`` (a RobotModel; None: the paper's arm), the wall,
    the joint effects the controller's model does not know. Not reset: the caller puts it at its initial state."""
    options = dict(armature=sim['joint_armature'], joint_damping=sim['joint_damping'],
                   joint_friction=sim['joint_friction'], control_period=1.0 / sim['control_rate_hz'],
                   substeps=substeps, max_joint_speed=sim['max_joint_speed'])
    if robot is None:
        return MujocoPlant(PAPER_URDF.read_text(), ('joint1', 'joint2'), 'base_link', 'tool0', (0.0, 0.0, 0.0), wall,
                           gravity=sim['arm.gravity'], **options)
    from fc_impedance.core.robot import read_description
    urdf_text, _ = read_description(sim['robot_description'], sim['robot_description_file'], relative_to)
    return MujocoPlant(urdf_text, robot.joint_names, robot.base_frame, robot.tool_frame, tuple(sim['contact_offset']),
                       wall, robot.locked_positions, gravity=robot.gravity, **options)
