# The adaptive law (the paper's Case 2) over ten periods of the reference: its adaptation gain gamma (Gamma = gamma I;
# larger adapts more slowly) against the two parts of the contact-gated law of docs/adaptive.md. The base scenarios
# differ only in the leak: case2_adaptive has none (the paper's law), case2_adaptive_long leaks towards w(0) at
# 0.01 1/s. The threshold adaptive.contact_force_n is the gate: 0 never closes it, 15 N freezes the update law while
# |K e + B e'| says contact. So the four corners are the paper's law, the gate alone, the leak alone and the shipped
# law (gate and leak). The per-period figures show whether the contact force and the weights drift from lap to lap.
name: adaptive_robustness
description: Adaptive law over ten periods, adaptation gain x contact gate, without and with the leak.
scenarios: [case2_adaptive, case2_adaptive_long]
periods: 10
vary:
  impedance_controller.adaptive.gamma:
    values: [0.02, 0.05, 0.1, 0.2, 0.5]
  impedance_controller.adaptive.contact_force_n:
    values: [0.0, 15.0]
