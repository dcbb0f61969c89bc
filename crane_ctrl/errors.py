"""The project's exception hierarchy (all subclass ValueError or LinAlgError)."""

from numpy.linalg import LinAlgError


class CraneError(ValueError):
    """Base class for the project's user-facing errors."""


class InputError(CraneError):
    """An argument has the wrong type, shape or value (see crane_ctrl/checks.py)."""


class GeneratedModelError(CraneError):
    """The generated model files are missing or cannot be loaded."""


class RiccatiError(LinAlgError, CraneError):
    """The H-infinity Riccati equation has no valid stabilising solution.

    Attributes: ``rho`` (the attenuation level tried), ``condition`` (the
    check that failed) and ``min_rho`` (the smallest feasible rho, if known).
    """

    def __init__(self, message, *, rho=None, condition=None, min_rho=None):
        super().__init__(message)
        self.rho = rho
        self.condition = condition
        self.min_rho = min_rho


class FilterError(LinAlgError, CraneError):
    """The H-infinity Kalman filter's positivity condition failed."""

    def __init__(self, message, *, theta_bar=None, step=None):
        super().__init__(message)
        self.theta_bar = theta_bar
        self.step = step


class WorkspaceError(CraneError):
    """A setpoint or trajectory leaves the cable-feasible workspace."""


class ConfigError(CraneError):
    """A configuration file or option is invalid."""


class CBackendError(CraneError):
    """The C library could not be built or loaded."""


class DivergenceError(CraneError):
    """The plant state or the filter's estimate became non-finite (the closed loop diverged)."""


class MissingDependencyError(CraneError):
    """An optional dependency (an extra such as ``[sweep]``) is not installed."""


class OutputError(CraneError):
    """An output folder or file cannot be used or written (the earlier output is kept)."""


class PlannerError(CraneError):
    """No transfer satisfies the planner's limits (``crane_ctrl.planner``); the message
    names the constraint.

    Attributes: ``constraint`` (short name of the binding constraint, or None).
    """

    def __init__(self, message, *, constraint=None):
        super().__init__(message)
        self.constraint = constraint
