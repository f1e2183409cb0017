"""Linear MPC on the control model P0, solved by OSQP (paper Section 2, Fig. 1)."""

from .controller import MPC
from .errors import MPCError, MPCSettingsError, SignalError, SolverError
from .settings import MPCSettings

__all__ = ["MPC", "MPCSettings", "MPCError", "MPCSettingsError", "SignalError", "SolverError"]
