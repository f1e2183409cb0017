"""Mismatch indices and verdicts.  Filled in by the `diagnose` issue."""

__all__: list[str] = []
