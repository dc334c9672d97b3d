# The Panda on MuJoCo with joint armature and viscous joint damping that the controller's URDF model does not know,
# for the three laws (bench/model_mismatch.py's question as a map). 4 s: the contact is over by 3.6 s. The
# prediction (hogan, force-cancel) knows nothing of the plant, so it is the same across a panel.
name: model_mismatch
description: Panda on MuJoCo, joint armature x joint damping unknown to the controller, the three laws.
scenarios: [panda_wall_hogan, panda_wall_force_cancel, panda_wall_adaptive]
set:
  simulator.engine: mujoco
  simulator.duration_s: 4.0
vary:
  simulator.joint_armature:
    values: [0.0, 0.05, 0.1, 0.2, 0.4]
  simulator.joint_damping:
    values: [0.0, 0.5, 1.0, 2.0, 4.0]
