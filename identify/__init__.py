"""Markov parameters from closed-loop data.  Filled in by the `identify` issue."""

__all__: list[str] = []
