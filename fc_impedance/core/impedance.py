"""Target impedance M (e'' ) + B e' + K e = (force term), eq. (9) and its force-cancel variant eq. (13)."""

from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import ImpedanceError
from fc_impedance.core.validation import as_matrix


def _spd(value, name: str) -> np.ndarray:
    try:
        matrix = as_matrix(value, 2, 2, name)
    except ValueError as error:
        raise ImpedanceError(str(error)) from None
    if not np.allclose(matrix, matrix.T, rtol=1e-12, atol=1e-12):
        raise ImpedanceError(f'{name} must be symmetric, got {matrix.tolist()}')
    eigenvalues = np.linalg.eigvalsh(matrix)
    if eigenvalues.min() <= 0.0:
        raise ImpedanceError(
            f'{name} must be positive definite, got {matrix.tolist()} (smallest eigenvalue {eigenvalues.min():.3g})')
    return matrix


def _as_matrix_or_diagonal(value) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    return np.diag(array) if array.ndim == 1 else array


@dataclass(frozen=True, eq=False)
class TargetImpedance:
    """Desired apparent inertia M, damping B and stiffness K (2×2, symmetric positive definite).

    Accepts a matrix or, as the paper uses, the diagonal as a length-2 sequence.
    """

    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray

    def __post_init__(self):
        for name, label in (('inertia', 'M (inertia)'), ('damping', 'B (damping)'), ('stiffness', 'K (stiffness)')):
            matrix = _spd(_as_matrix_or_diagonal(getattr(self, name)), f'target impedance {label}')
            matrix.setflags(write=False)
            object.__setattr__(self, name, matrix)
        inertia_inv = np.linalg.inv(self.inertia)
        object.__setattr__(self, 'inertia_inv', inertia_inv)
        object.__setattr__(self, 'inertia_inv_damping', inertia_inv @ self.damping)
        object.__setattr__(self, 'inertia_inv_stiffness', inertia_inv @ self.stiffness)

    @classmethod
    def paper(cls) -> 'TargetImpedance':
        """M = 0.15 I, B = 100 I, K = 3000 I (section 5, both cases)."""
        return cls(np.full(2, 0.15), np.full(2, 100.0), np.full(2, 3000.0))

    def error_dynamics_matrix(self) -> np.ndarray:
        """A_e of eq. (17): x_e' = A_e x_e for x_e = [e; e'] in free space."""
        return np.block([[np.zeros((2, 2)), np.eye(2)], [-self.inertia_inv_stiffness, -self.inertia_inv_damping]])

    def natural_frequencies(self) -> np.ndarray:
        """Per-axis natural frequency sqrt(K/M) in rad/s (diagonal entries; exact for diagonal impedances)."""
        return np.sqrt(np.diag(self.stiffness) / np.diag(self.inertia))

    def damping_ratios(self) -> np.ndarray:
        """Per-axis damping ratio B / (2 sqrt(K M)) (diagonal entries)."""
        return np.diag(self.damping) / (2.0 * np.sqrt(np.diag(self.stiffness) * np.diag(self.inertia)))

    def poles(self) -> np.ndarray:
        """Eigenvalues of A_e (rad/s), fastest last."""
        return np.sort_complex(np.linalg.eigvals(self.error_dynamics_matrix()))[::-1]
