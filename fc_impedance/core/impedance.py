"""Target impedance M (e'' ) + B e' + K e = (force term), eq. (9) and its force-cancel variant eq. (13)."""

from dataclasses import dataclass

import numpy as np

from fc_impedance.core.errors import ImpedanceError
from fc_impedance.core.validation import as_matrix


def _spd(value, name: str, size: int) -> np.ndarray:
    try:
        matrix = as_matrix(value, size, size, name)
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
        size = _as_matrix_or_diagonal(self.inertia).shape[0] if np.ndim(self.inertia) else 0
        if size < 1:
            raise ImpedanceError(f'target impedance M (inertia) must hold at least one value, got {self.inertia!r}')
        for name, label in (('inertia', 'M (inertia)'), ('damping', 'B (damping)'), ('stiffness', 'K (stiffness)')):
            matrix = _spd(_as_matrix_or_diagonal(getattr(self, name)), f'target impedance {label}', size)
            matrix.setflags(write=False)
            object.__setattr__(self, name, matrix)
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            inertia_inv = np.linalg.inv(self.inertia)
            ratios = (inertia_inv, inertia_inv @ self.damping, inertia_inv @ self.stiffness)
        if not all(np.all(np.isfinite(ratio)) for ratio in ratios):
            raise ImpedanceError(
                f'target impedance overflows the float range: M^-1, M^-1 B or M^-1 K is not finite for M = '
                f'{np.diag(self.inertia).tolist()}, B = {np.diag(self.damping).tolist()}, K = '
                f'{np.diag(self.stiffness).tolist()}; give gains whose ratios stay far below 1e308')
        object.__setattr__(self, 'inertia_inv', ratios[0])
        object.__setattr__(self, 'inertia_inv_damping', ratios[1])
        object.__setattr__(self, 'inertia_inv_stiffness', ratios[2])

    @property
    def dimension(self) -> int:
        """Number of task coordinates."""
        return self.inertia.shape[0]

    @classmethod
    def paper(cls) -> 'TargetImpedance':
        """M = 0.15 I, B = 100 I, K = 3000 I (section 5, both cases)."""
        return cls(np.full(2, 0.15), np.full(2, 100.0), np.full(2, 3000.0))

    def error_dynamics_matrix(self) -> np.ndarray:
        """A_e of eq. (17): x_e' = A_e x_e for x_e = [e; e'] in free space."""
        size = self.dimension
        return np.block([[np.zeros((size, size)), np.eye(size)],
                         [-self.inertia_inv_stiffness, -self.inertia_inv_damping]])

    def natural_frequencies(self) -> np.ndarray:
        """Per-axis natural frequency sqrt(K/M) in rad/s (diagonal entries; exact for diagonal impedances)."""
        return np.sqrt(np.diag(self.stiffness) / np.diag(self.inertia))

    def damping_ratios(self) -> np.ndarray:
        """Per-axis damping ratio B / (2 sqrt(K M)) (diagonal entries)."""
        return np.diag(self.damping) / (2.0 * np.sqrt(np.diag(self.stiffness) * np.diag(self.inertia)))

    def poles(self) -> np.ndarray:
        """Eigenvalues of A_e (rad/s), fastest last."""
        return np.sort_complex(np.linalg.eigvals(self.error_dynamics_matrix()))[::-1]
