"""Output files written atomically (a temporary file and a rename): never half a file left behind.

Three rules every output of the ``mpm`` commands follows:

* Atomic: the bytes go to a temporary file in the target's directory, which is
  renamed over the target, so a crash or a full disk leaves the old file or none.
* Through symbolic links: when the path is a link, the file it points to is
  replaced (the link stays a link), as ``>`` in a shell would write through it.
* Permissions as a plain ``open()`` gives them: a new file gets ``0o666`` minus
  the umask (``0o644`` by default), a replaced file keeps its mode.  The
  temporary file of ``mkstemp`` is ``0o600``; left as is, every output would be
  private to its owner.

:func:`check_output_file` and :func:`check_output_dir` tell, before any
computing, whether a path can be written, so a bad ``--plot`` is found before
``--json`` is written and not after minutes of work.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
import threading
from pathlib import Path
from typing import Any

from ..errors import ScenarioError

__all__ = ["atomic_write", "check_output_dir", "check_output_file", "write_json"]

_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    with _UMASK_LOCK:  # os.umask can only be read by setting it
        old = os.umask(0o022)
        os.umask(old)
    return old


def _target(path: Path) -> Path:
    """The file ``path`` names, through any symbolic links (``path`` itself if none)."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_output_file(path: str | Path, what: str) -> None:
    """Raise a one-line ScenarioError unless ``path`` can be written as a file (nothing is created).

    ``what`` names the option in the message, e.g. ``"--json"``.
    """
    path = _target(Path(path))
    if path.is_dir():
        raise ScenarioError(f"{what} {path}: is a directory; give a file name")
    _check_parent(path.parent, what, path)


def check_output_dir(path: str | Path, what: str) -> None:
    """Raise a one-line ScenarioError unless ``path`` is, or can be created as, a writable directory."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ScenarioError(f"{what} {path}: exists and is not a directory")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise ScenarioError(f"{what} {path}: cannot write in this directory (permission denied)")
        return
    _check_parent(path.parent, what, path)


def _check_parent(parent: Path, what: str, path: Path) -> None:
    base = _nearest_existing(parent if str(parent) else Path("."))
    if not base.is_dir():
        raise ScenarioError(f"{what} {path}: {base} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ScenarioError(f"{what} {path}: cannot write in {base} (permission denied)")


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename: never half a file.

    A symbolic link is written through (its target is replaced); the new file has the
    permissions of a plain ``open()`` (see the module notes).

    Raises
    ------
    ScenarioError
        ``path`` is a directory, or its directory cannot be created or written.
    """
    path = _target(Path(path))
    raw = data.encode() if isinstance(data, str) else data
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory; give a file name")
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except OSError:
        mode = 0o666 & ~_umask()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot write ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)
            fh.write(raw)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise ScenarioError(f"{path}: cannot write ({exc.strerror})") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: str | Path, doc: dict[str, Any]) -> None:
    """Write ``doc`` as indented JSON (NaN refused) through :func:`atomic_write`."""
    atomic_write(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")
