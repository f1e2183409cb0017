"""Scenario files and the ``mpm`` command line."""

__all__: list[str] = []
