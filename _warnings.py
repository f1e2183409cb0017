"""The package's warning classes: filter them by class, not by message text.

Warnings also stay in the results (``Recording.warnings``, ``MarkovEstimate.warnings``), so a saved
result still says why it may be doubtful; ``warnings.warn`` with these classes is what reaches a
notebook or a logging set-up.
"""

from __future__ import annotations

__all__ = ["EstimateWarning", "FloorCacheWarning", "MPMWarning", "RecordWarning"]


class MPMWarning(UserWarning):
    """Base of every warning mpm-testbed emits."""


class RecordWarning(MPMWarning):
    """Recorded data was used only in part: gaps split it, rows were dropped, resampled or not checked."""


class EstimateWarning(MPMWarning):
    """An estimate to distrust in part (e.g. the controller sat on its input bounds)."""


class FloorCacheWarning(MPMWarning):
    """A cached noise floor could not be read, trusted or written; it was measured again instead."""
