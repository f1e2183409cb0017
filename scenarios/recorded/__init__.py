"""Recorded plant data: model files, table reading, informative segments and the diagnosis.

Names are imported from their modules on first use, as the ``TYPE_CHECKING`` imports say
(see :mod:`mpm_testbed.scenarios._lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from .diagnosis import RecordedDiagnosis, diagnose_recording
    from .model_file import ColumnMap, ModelFile, load_model_file, model_file_from_dict
    from .recording import Recording, load_recording
    from .segments import informative_segments
    from .table import Table, read_table

__all__ = [
    "ColumnMap",
    "ModelFile",
    "RecordedDiagnosis",
    "Recording",
    "Table",
    "diagnose_recording",
    "informative_segments",
    "load_model_file",
    "load_recording",
    "model_file_from_dict",
    "read_table",
]

__getattr__, __dir__ = lazy_exports(__name__)
