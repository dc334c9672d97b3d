# Control rate x wall stiffness, for Hogan's law and the force-cancel law on the paper's arm: the sampled-stability
# check's verdict (fc_impedance.core.sampling) against what the simulated loop does. Every case runs, the ones the
# check refuses too (run_unstable), for 4 s: the contact (1.35 to 3.6 s) is whole. The check assumes the wall it is
# told (stability.contact_stiffness), so that follows the wall's stiffness.
name: stability_map
description: Sampled-stability verdict against the simulated outcome, control rate x wall stiffness.
scenarios: [case1_hogan, case1_force_cancel]
set:
  simulator.duration_s: 4.0
run_unstable: true
predict: false
vary:
  /**.control_rate_hz:
    grid: {start: 100.0, stop: 3000.0, num: 16, scale: log}
  simulator.wall.stiffness:
    grid: {start: 1.0e3, stop: 1.0e6, num: 16, scale: log}
    also: [impedance_controller.stability.contact_stiffness]
