"""Measured noise floors kept on disk, keyed by a digest of exactly what they depend on.

The noise floor of a scenario (:func:`mpm_testbed.scenarios.floor.null_spread`) is the
spread of the verdict statistics over ``null_runs`` nominal records: the control model as
the plant, the scenario's controller, setpoints, disturbance, noise and excitation, its
samples and lags, the estimator and its options, the root seed.  It does not depend on
the mismatch, so every variant of one plant (and every rerun after an edit of the
``[mismatch]`` table or the diagnosis settings) can share it, and at size it is most of
the cost of an ``mpm run``.

A :class:`FloorCache` stores one JSON file per floor, named by the SHA-256 of
:func:`..digest.floor_parts` (which includes the tool's version, a digest of its source
code and the numpy and scipy versions).  A file is written atomically and read back only
when everything checks: the format, the key and every part, the floor's shape and number
of records, and a digest of the floor itself (a file damaged on disk or edited by hand is
recomputed with a :class:`mpm_testbed.FloorCacheWarning`, never trusted).

Nothing here is global: a caller passes a ``FloorCache`` (``mpm run`` builds one from
``--floor-cache`` or :func:`default_cache_dir`).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mpm_testbed import diagnose
from mpm_testbed._warnings import FloorCacheWarning

from .digest import digest, floor_parts
from .schema import Scenario

__all__ = ["CACHE_ENV", "FORMAT", "FloorCache", "FloorOrigin", "default_cache_dir", "floor_key"]

FORMAT = "mpm-floor/1"
# the environment variable naming the default cache directory (wins over XDG_CACHE_HOME)
CACHE_ENV = "MPM_FLOOR_CACHE"


def default_cache_dir() -> Path:
    """``$MPM_FLOOR_CACHE``, else ``$XDG_CACHE_HOME/mpm-testbed/floors``, else ``~/.cache/...`` alike."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "mpm-testbed" / "floors"


def floor_key(scenario: Scenario, root_seed: Any, method: str) -> tuple[str, dict[str, str]]:
    """``(key, parts)``: the SHA-256 naming the floor of ``scenario`` and the digest of each part.

    ``root_seed`` is the entropy of the run's root seed (an int, or what a ``SeedSequence`` holds)."""
    parts = floor_parts(scenario, root_seed, method)
    return digest(parts), {k: digest(v)[:16] for k, v in parts.items()}


@dataclass(frozen=True)
class FloorOrigin:
    """Where the noise floor of a run came from.

    Attributes
    ----------
    how : str
        ``"computed"`` (measured by this run), ``"loaded"`` (read from a cache file) or
        ``"given"`` (passed in, e.g. a Monte Carlo study's).
    path : str or None
        The cache file read, or written after computing (None: no cache, or it could not be written).
    notes : tuple of str
        Why a cache file was not used or not written (each also a :class:`FloorCacheWarning`).
    """

    how: str
    path: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        return {"how": self.how, "cache_file": self.path, "notes": list(self.notes)}

    def describe(self) -> str:
        """In words, for ``mpm run``'s output."""
        if self.how == "loaded":
            return f"loaded from the floor cache {self.path}"
        if self.how == "given":
            return "given by the caller"
        return "computed" + (f", stored in the floor cache {self.path}" if self.path else " (not cached)")


@dataclass(frozen=True)
class FloorCache:
    """A directory of measured noise floors, one JSON file per :func:`floor_key`.

    Parameters
    ----------
    directory : str or Path
        Created on the first store.
    """

    directory: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "directory", Path(self.directory).expanduser())

    @classmethod
    def default(cls) -> FloorCache:
        """The cache in :func:`default_cache_dir`."""
        return cls(default_cache_dir())

    def path(self, key: str) -> Path:
        """The file of the floor ``key``."""
        return self.directory / f"floor-{key}.json"

    def load(
        self, key: str, parts: dict[str, str], *, shape: tuple[int, int], draws: int
    ) -> tuple[diagnose.NullSpread | None, str | None]:
        """``(floor, None)`` from the file of ``key``, ``(None, None)`` without one, ``(None, why)``
        when the file is there but cannot be trusted (also warned as a :class:`FloorCacheWarning`)."""
        p = self.path(key)
        if not p.exists():
            return None, None
        try:
            null = _read(p, key, parts, shape, draws)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            why = f"{p}: not a usable cached floor ({exc}); measured again"
            warnings.warn(why, FloorCacheWarning, stacklevel=3)
            return None, why
        return null, None

    def store(
        self, key: str, parts: dict[str, str], null: diagnose.NullSpread, about: dict[str, Any]
    ) -> Path:
        """Write the floor ``key`` atomically (:func:`..report.files.atomic_write`); its path.

        Raises
        ------
        ScenarioError
            The directory cannot be created or written (from ``atomic_write``).
        """
        from .report.files import atomic_write

        doc_null = null.to_dict()
        doc = {
            "format": FORMAT,
            "key": key,
            "parts": parts,
            "about": about,
            "null_sha256": digest(doc_null),
            "null": doc_null,
        }
        p = self.path(key)
        atomic_write(p, json.dumps(doc, allow_nan=False, sort_keys=True) + "\n")
        return p


def _read(
    p: Path, key: str, parts: dict[str, str], shape: tuple[int, int], draws: int
) -> diagnose.NullSpread:
    """The floor in file ``p``, every check passed; else a ValueError (KeyError, TypeError) saying why."""
    doc = json.loads(p.read_text(encoding="utf-8"))
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"format is not {FORMAT!r}")
    if doc.get("key") != key or doc.get("parts") != parts:
        raise ValueError("its key or parts are not those of this floor")
    if doc.get("null_sha256") != digest(doc["null"]):
        raise ValueError("its floor does not match its digest")
    try:
        null = diagnose.NullSpread.from_dict(doc["null"])
    except diagnose.DiagnoseError as exc:
        raise ValueError(str(exc)) from None
    if null.draws != draws or null.shape != tuple(shape):
        raise ValueError(f"{null.draws} records of shape {null.shape}, expected {draws} of {tuple(shape)}")
    for k, s in null.spread.items():
        m = null.mean[k]
        bad = any(
            math.isnan(a) != math.isnan(b)
            or (not math.isnan(b) and not (math.isfinite(a) and 0 <= b < math.inf))
            for a, b in zip(m.ravel().tolist(), s.ravel().tolist(), strict=True)
        )
        if bad:
            raise ValueError(f"{k}: a mean or spread that no nominal records give")
    return null
