"""Small input checks shared by the core: shapes and finiteness, with messages that name the value."""

import numpy as np

from fc_impedance.core.errors import NonFiniteError, ShapeError


def as_vector(value, length: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of ``length`` entries, or raise naming ``name``."""
    array = np.asarray(value, dtype=float)
    if array.shape != (length,):
        raise ShapeError(f'{name} must have shape ({length},), got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(f'{name} must be finite, got {array.tolist()}')
    return array


def as_matrix(value, rows: int, cols: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite ``rows``×``cols`` float matrix, or raise naming ``name``."""
    array = np.asarray(value, dtype=float)
    if array.shape != (rows, cols):
        raise ShapeError(f'{name} must have shape ({rows}, {cols}), got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(f'{name} must be finite, got {array.tolist()}')
    return array


def positive_float(value, name: str) -> float:
    """Return ``value`` as a finite float > 0, or raise naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise NonFiniteError(f'{name} must be a number, got {value!r}') from None
    if not np.isfinite(number) or number <= 0.0:
        raise NonFiniteError(f'{name} must be a finite number > 0, got {value!r}')
    return number


def non_negative_float(value, name: str) -> float:
    """Return ``value`` as a finite float >= 0, or raise naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise NonFiniteError(f'{name} must be a number, got {value!r}') from None
    if not np.isfinite(number) or number < 0.0:
        raise NonFiniteError(f'{name} must be a finite number >= 0, got {value!r}')
    return number
