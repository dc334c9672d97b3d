# The Franka Panda presses 10 N on a slope it does not know (a table tilted by 10 deg about y) and slides down it
# and back, without a force sensor: the force-cancel law (eq. 12), the force loop closed on the sensorless estimate
# (eq. 13). The tool (panda_hand_tcp) points along the slope's normal; the reference starts 3 cm off the slope, rests
# 2.5 s, then slides 15 cm along the slope and back at 5 cm/s. Force control (docs/force_control.md) presses along
# the tool axis, the slope's normal: it seeks the slope at 2 cm/s, then shifts the equilibrium until the estimated
# force is the set-point.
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
    # IK of the reference's start, 3 cm off the slope along its normal, with the tool along that normal
    # (rpy = [pi, 10 deg, 0]).
    initial_positions: [0.0, -0.0595, 0.0, -1.9217, 0.0, 1.6877, 0.7854]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    max_joint_speed: 10.0
    wall:                       # the slope: the table through (0.5, 0, 0.37) m tilted by 10 deg about y
      point: [0.5, 0.0, 0.37]
      normal: [-0.17364817766693033, 0.0, -0.984807753012208]
      stiffness: 50000.0
      damping: 0.0

impedance_controller:
  ros__parameters:
    joint_states:
      second_source: ignore
    mode: force_cancel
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
      frame: tool                  # the tool's z axis is the slope's normal, into it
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
    center: [0.5052094453300079, 0.0, 0.3995442325903662]     # 3 cm off the slope along its normal
    orientation_rpy: [3.141592653589793, 0.17453292519943295, 0.0]
    slide:
      direction: [0.984807753012208, 0.0, -0.17364817766693033]  # down the slope, along it
      distance_m: 0.15
      speed_mps: 0.05
      acceleration_mps2: 0.5
      start_s: 2.5
