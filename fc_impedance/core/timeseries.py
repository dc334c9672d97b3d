"""One closed-loop run as arrays, whatever produced it: the offline runner, the ROS graph or a recorded bag."""

from dataclasses import dataclass, fields

import numpy as np


@dataclass
class TimeSeries:
    """One row per control sample. Shapes: (N,) or (N, 2); ``weights`` (N, beta, 2) for adaptive runs.

    t (s), q (rad), dq (rad/s), x and x_d end-effector and reference position (m), wrench the force of the arm on
    the wall [Fx, Fy] (N), torque the command applied over [t_k, t_k+1) (N m), h_hat the adaptive estimate (N),
    orientation_error (N, 3) the tool's log(R R_d^T) (rad, base-frame axes; runs of the pose task, else None): the
    task coordinates x and x_d leave out the orientation, which a force at the tool can still turn. x_d is the
    reference as published (force control shifts the equilibrium the law sees, not this).
    """

    name: str
    mode: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    wrench: np.ndarray
    torque: np.ndarray
    h_hat: np.ndarray | None = None
    weights: np.ndarray | None = None
    wall_position_x: float = float('nan')
    #: Unit normal of the wall in the coordinates of ``wrench`` (the paper's wall: +x).
    wall_normal: tuple = (1.0, 0.0)
    orientation_error: np.ndarray | None = None
    #: Force control: the set-point (N, 3, base frame; NaN while the loop is off) and the sensorless estimate (N, 3,
    #: base frame; NaN where none was computed) per sample, or None for runs without force control.
    force_target: np.ndarray | None = None
    force_estimate: np.ndarray | None = None

    @property
    def normal_force(self) -> np.ndarray:
        """Force along the wall normal (N) per sample."""
        normal = np.asarray(self.wall_normal, dtype=float)[:self.wrench.shape[1]]
        return self.wrench @ normal

    @property
    def tangential_force(self) -> np.ndarray:
        """|force across the wall normal| (N) per sample."""
        normal = np.asarray(self.wall_normal, dtype=float)[:self.wrench.shape[1]]
        return np.linalg.norm(self.wrench - np.outer(self.wrench @ normal, normal), axis=1)

    @property
    def tracking_error(self) -> np.ndarray:
        """|x - x_d| (m) per sample."""
        return np.linalg.norm(self.x - self.x_d, axis=1)

    def head(self, rows: int) -> 'TimeSeries':
        """The first ``rows`` samples (e.g. a recording's final state at t = duration, which no run logs offline)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in values.items():
            if isinstance(value, np.ndarray):
                values[name] = value[:rows]
        return TimeSeries(**values)

    def save_npz(self, path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}
        np.savez(path, name=self.name, mode=self.mode, wall_position_x=self.wall_position_x,
                 wall_normal=np.asarray(self.wall_normal), **arrays)

    @classmethod
    def load_npz(cls, path) -> 'TimeSeries':
        with np.load(path) as data:
            values = {key: data[key] for key in data.files}
        normal = values.pop('wall_normal', np.array([1.0, 0.0]))
        return cls(name=str(values.pop('name')), mode=str(values.pop('mode')),
                   wall_position_x=float(values.pop('wall_position_x')), wall_normal=tuple(normal.tolist()), **values)
