"""Linear MPC on the control model (OSQP).  Filled in by the `mpc` issue."""

__all__: list[str] = []
