# The Franka Panda presses 10 N on a table it does not know and slides along it, Hogan's law (eq. 10) closing
# the force loop on the measured /wall/wrench. The tool (panda_hand_tcp) points down; the reference starts 3 cm above
# the table (the plane z = 0.37 m, which only the simulator knows), rests 2.5 s, then slides 15 cm along x and back at
# 5 cm/s. Force control (docs/force_control.md) presses along the tool axis from the first step: it seeks the table
# at 2 cm/s, then shifts the equilibrium until the force is the set-point; the other axes follow /reference.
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
    duration_s: 9.5             # contact near 1.6 s, the slide from 2.5 s to 8.7 s
    physics_substeps: 1
    # IK of (0.5, 0, 0.4) m with the tool pointing down (rpy = [pi, 0, 0]), as panda_wall_*.
    initial_positions: [0.0, -0.1872, 0.0, -2.0933, 0.0, 1.9061, 0.7854]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    max_joint_speed: 10.0
    wall:                       # the table: the half-space below z = 0.37 m
      point: [0.5, 0.0, 0.37]
      normal: [0.0, 0.0, -1.0]
      stiffness: 50000.0
      damping: 0.0

impedance_controller:
  ros__parameters:
    joint_states:
      second_source: ignore
    mode: hogan
    task: pose
    impedance:                     # x, y, z (kg, N s/m, N/m), then rx, ry, rz (kg m^2, N m s/rad, N m/rad)
      inertia: [0.5, 0.5, 0.5, 0.05, 0.05, 0.05]
      damping: [70.0, 70.0, 70.0, 3.0, 3.0, 3.0]
      stiffness: [1000.0, 1000.0, 1000.0, 50.0, 50.0, 50.0]
    nullspace:
      stiffness: 10.0
      damping: 2.0
    effort_limits: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    stability:
      contact_stiffness: 50000.0
    force_control:
      autostart: true
      frame: tool                  # the tool's z axis points down, into the table
      selection: [false, false, true]
      target: [0.0, 0.0, 10.0]
      approach_speed_mps: 0.02
      max_speed_mps: 0.1
      max_deviation_m: 0.05
      max_force_n: 50.0
      bandwidth_hz: 4.0
      contact_force_n: 1.0

trajectory:
  ros__parameters:
    kind: slide
    center: [0.5, 0.0, 0.4]
    orientation_rpy: [3.141592653589793, 0.0, 0.0]
    slide:
      direction: [1.0, 0.0, 0.0]
      distance_m: 0.15
      speed_mps: 0.05
      acceleration_mps2: 0.5
      start_s: 2.5
