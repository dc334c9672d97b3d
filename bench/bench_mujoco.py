"""MujocoPlant: median cost of one step (a 1 ms control period in its substeps), and the integrators' accuracy.

Prints figures only; no pass/fail. The target of >= 3 000 lockstep steps/s for the whole Panda loop leaves
the plant step well under 300 us. The accuracy table throws the paper's arm at its wall (0.5 m/s along the normal,
gravity compensated, no control) and compares the impact's peak force with a 256-substep RK4 run: what the choice
of integrator and substeps costs in contact. Run: .venv/bin/python bench/bench_mujoco.py
"""

import math
import os
import statistics
import time

import numpy as np

from fc_sim.core.contact import PlaneWall
from fc_sim.core.example_robots import example_robot_urdf
from fc_sim.core.mujoco_plant import MujocoPlant
from fc_sim.core.plants import PAPER_URDF

PANDA_JOINTS = tuple(f'panda_joint{i}' for i in range(1, 8))


def median_step_us(plant, torque, q0, repeats=5, steps=2000):
    """Median over ``repeats`` runs of the mean step cost (us), from q0 with a constant torque."""
    runs = []
    for _ in range(repeats):
        plant.reset(q0, np.zeros(len(q0)))
        start = time.perf_counter()
        for _ in range(steps):
            plant.step(torque, plant.control_period)
        runs.append((time.perf_counter() - start) / steps * 1e6)
    return statistics.median(runs)


def impact_peak(stiffness, substeps, integrator):
    """Peak wall force (N) and the contact's omega*h at that instant, for the paper's arm thrown at the wall."""
    plant = MujocoPlant(PAPER_URDF.read_text(), ('joint1', 'joint2'), 'base_link', 'tool0',
                        wall=PlaneWall((0.95, 0, 0), (1, 0, 0), stiffness), substeps=substeps, integrator=integrator)
    q = np.array([0.24724364, 1.02331983])  # the tool 1 mm before the wall at y = 0.9 m
    plant.reset(q, np.zeros(2))
    plant.reset(q, np.linalg.solve(plant.contact_jacobian()[:2], [0.5, 0.0]))
    peak, frequency_step = 0.0, 0.0
    for _ in range(40):
        plant.step(plant.bias_torque(), plant.control_period)
        force = plant.contact_force()[0]
        if force > peak:
            peak = force
            frequency_step = math.sqrt(stiffness * plant.normal_inverse_mass()) * plant.model.opt.timestep
    return peak, frequency_step


def accuracy_table():
    print(f"{'wall (N/m)':>10s} {'integrator':12s} {'substeps':>8s} {'omega*h':>8s} {'peak (N)':>9s} "
          f"{'vs 256-substep RK4':>19s}")
    for stiffness in (5e4, 2e5):
        reference, _ = impact_peak(stiffness, 256, 'rk4')
        for integrator in ('rk4', 'euler', 'implicitfast'):
            for substeps in (1, 2, 4):
                try:
                    peak, frequency_step = impact_peak(stiffness, substeps, integrator)
                except ValueError as refused:
                    print(f'{stiffness:10.0e} {integrator:12s} {substeps:8d} refused: {str(refused)[:60]}...')
                    continue
                print(f'{stiffness:10.0e} {integrator:12s} {substeps:8d} {frequency_step:8.2f} {peak:9.2f} '
                      f'{peak / reference - 1:+19.2e}')


def main():
    print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (timings are only as quiet as this)')
    cases = [
        ('paper arm (2 joints)', dict(urdf_text=PAPER_URDF.read_text(), joint_names=('joint1', 'joint2'),
                                      base_frame='base_link', tool_frame='tool0',
                                      wall=PlaneWall((0.95, 0, 0), (1, 0, 0), 5e4)),
         np.array([0.0022, 1.5019]), np.zeros(2)),
        ('Panda (7 joints, fingers locked)', dict(urdf_text=example_robot_urdf().read_text(), joint_names=PANDA_JOINTS,
                                                  base_frame='panda_link0', tool_frame='panda_hand_tcp',
                                                  wall=PlaneWall((0.6, 0, 0), (1, 0, 0), 2e4)),
         np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]), np.zeros(7)),
    ]
    print(f"{'model':34s} {'integrator':12s} {'substeps':>8s} {'median step (us)':>17s} {'steps/s':>9s}")
    for name, arguments, q0, torque in cases:
        for integrator, substeps in (('rk4', 4), ('rk4', 1), ('implicitfast', 4), ('euler', 4)):
            plant = MujocoPlant(**arguments, integrator=integrator, substeps=substeps)
            cost = median_step_us(plant, torque, q0)
            print(f'{name:34s} {integrator:12s} {substeps:8d} {cost:17.1f} {1e6 / cost:9.0f}')
    print()
    accuracy_table()


if __name__ == '__main__':
    main()
