"""Domain errors. Each is a ValueError so callers that only know the standard library still catch them.

Messages name the offending value and say what to change (the python-control ``exception.py`` style).
"""


class FcImpedanceError(ValueError):
    """Base of every error this package raises on bad input."""


class ShapeError(FcImpedanceError):
    """An array has the wrong shape or length."""


class NonFiniteError(FcImpedanceError):
    """An input holds NaN or infinity."""


class SingularConfigurationError(FcImpedanceError):
    """The arm is at (or too near) a kinematic singularity, so the Cartesian model is undefined."""


class ConfigurationError(FcImpedanceError):
    """A scenario or parameter set is malformed or inconsistent."""


class ImpedanceError(ConfigurationError):
    """A target impedance matrix is not symmetric positive definite (or not finite)."""


class UnstableSamplingError(ConfigurationError):
    """The control rate (or the loop delay) is too slow for the target impedance: the sampled loop diverges."""


class UnknownModeError(ConfigurationError):
    """A control mode name that is not one of the known laws."""


class DivergenceError(FcImpedanceError):
    """A closed-loop run produced non-finite or runaway states."""


class ForceControlError(FcImpedanceError):
    """A force-control request (start, stop, a target wrench) that cannot be applied; nothing was changed."""
