# The 7-joint Franka Panda (example-robot-data's URDF) against a vertical wall, the force-cancel law (eq. 12 in
# the operational-space form, docs/task_space.md): no force sensor. The task is the tool's position alone (task:
# position, 3 coordinates), so the task's null space is 4-D: the null-space posture impedance holds the orientation
# and the elbow, and the dynamically consistent projector keeps it out of the task. The tool (panda_hand_tcp,
# pointing down at the start) tracks the vertical circle of panda_wall_force_cancel.yaml in the base x-z plane, 2 cm
# into the wall x = 0.58 m; the finger joints are locked closed. M = 0.5 kg is below the arm's apparent mass along x
# at the start (0.97 kg, 1 / (J D^-1 J^T)_xx as for the pose task), so the force-cancel contact force exceeds
# Hogan's, and more than with the pose task: the hand turns under the force (its orientation is not in the task),
# the configuration moves and the apparent mass with it.
/**:
  ros__parameters:
    use_sim_time: true
    control_rate_hz: 1000.0
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    robot_description_file: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    base_frame: panda_link0
    tool_frame: panda_hand_tcp
    locked_joints: ['*:0.0']

simulator:
  ros__parameters:
    duration_s: 5.0             # the contact is over by 3.6 s
    physics_substeps: 1         # one RK4 step per period: the wall's mode has omega h = 0.23 (RK4's limit here: 1);
                                # 16 substeps move the peak by 1.5e-8 (hogan, force-cancel) / 3.1e-6 (adaptive)
    # IK of the circle's start (0.5, 0, 0.4) m with the tool pointing down (rpy = [pi, 0, 0]).
    initial_positions: [0.0, -0.1872, 0.0, -2.0933, 0.0, 1.9061, 0.7854]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    max_joint_speed: 10.0
    wall:
      point: [0.58, 0.0, 0.0]
      normal: [1.0, 0.0, 0.0]
      stiffness: 50000.0
      damping: 0.0

impedance_controller:
  ros__parameters:
    joint_states:                  # another publisher of our joints: counted and ignored here (lockstep
      second_source: ignore        # reproductions); real time / a real arm: fault (the node's default)
    mode: force_cancel
    task: position
    impedance:                     # x, y, z (kg, N s/m, N/m)
      inertia: [0.5, 0.5, 0.5]
      damping: [70.0, 70.0, 70.0]
      stiffness: [1000.0, 1000.0, 1000.0]
    nullspace:
      stiffness: 10.0
      damping: 2.0
    effort_limits: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # the URDF's
    stability:
      contact_stiffness: 50000.0

trajectory:
  ros__parameters:
    kind: circle
    center: [0.5, 0.0, 0.5]
    normal: [0.0, -1.0, 0.0]       # the base x-z plane; starts at the bottom, centre - [0, 0, radius]
    radius: 0.1
    period_s: 10.0
    start_phase: 0.0
