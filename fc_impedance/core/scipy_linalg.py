"""The two pieces of scipy.linalg the laws use, imported on first use.

Importing scipy.linalg takes about a third of a node's start-up here (0.3 s of 0.8 s for the trajectory node), and
most processes (trajectory, simulator, recorder, description, the tools) never factor a matrix. A node's start-up is
the window in which a respawn is late and a Ctrl-C has to be caught, so the processes that need none of it skip it.
"""

import importlib


class _ModuleOnFirstUse:
    """Stands in for a module: the first lookup of a name imports the module and keeps the name on this object, so
    later lookups are plain attribute reads (no hook on the laws' per-step calls)."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attribute):  # reached only while ``attribute`` is not yet on the object
        if attribute.startswith('__'):
            raise AttributeError(attribute)
        value = getattr(importlib.import_module(self._name), attribute)
        setattr(self, attribute, value)
        return value


#: scipy.linalg.lapack: dpotrf / dpotrs (Cholesky factor and solve) of the small matrices of the task-space laws.
lapack = _ModuleOnFirstUse('scipy.linalg.lapack')


def solve_continuous_lyapunov(a, q):
    """scipy.linalg.solve_continuous_lyapunov: X with A X + X A^T = Q (the adaptive laws' Lyapunov matrix)."""
    from scipy.linalg import solve_continuous_lyapunov as solve
    return solve(a, q)
