"""The one result type every estimator returns."""

from __future__ import annotations

import csv
import io
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import IdentifyError

__all__ = ["MarkovEstimate"]


@dataclass(frozen=True, eq=False)
class MarkovEstimate:
    """Estimated Markov parameters of the plant, with what produced them.

    Attributes
    ----------
    h : (lags, outputs, inputs) ndarray
        ``h[k-1, i, j]`` is the coefficient of ``q^-k`` from input ``j`` to
        output ``i``.  Measured disturbances, when given, are the last columns.
    stderr : (lags, outputs, inputs) ndarray or None
        Per-coefficient standard error (linearised; see each method), or None
        when the method yields none.
    method : str
        ``"subspace"``, ``"varx"``, ``"kernel"`` or a user method's name.
    settings : dict
        The settings actually used (lags, horizons, orders, ...).
    n_samples : int
        Samples in the record.
    elapsed : float
        Wall-clock seconds of the estimate (checks included).
    saturation : float or None
        Share of samples with at least one input at a bound (None without ``u_limits``).
    warnings : tuple of str
        Reasons to distrust the estimate (e.g. frequent saturation).
    residual_std : (outputs,) ndarray or None
        One-step residual standard deviation per output, when the method has one.
    info : dict
        Method-specific extras (chosen order, hyperparameters, criterion values).
    input_names, output_names : tuple of str
    """

    h: np.ndarray
    stderr: np.ndarray | None
    method: str
    settings: dict[str, Any]
    n_samples: int
    elapsed: float
    saturation: float | None = None
    warnings: tuple[str, ...] = ()
    residual_std: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        h = np.array(self.h, dtype=float)
        if h.ndim != 3:
            raise IdentifyError(f"h: expected a (lags, outputs, inputs) array, got shape {h.shape}")
        h.setflags(write=False)
        object.__setattr__(self, "h", h)
        if self.stderr is not None:
            s = np.array(self.stderr, dtype=float)
            if s.shape != h.shape:
                raise IdentifyError(f"stderr: has shape {s.shape}, expected {h.shape} to match h")
            s.setflags(write=False)
            object.__setattr__(self, "stderr", s)
        if self.residual_std is not None:
            rs = np.array(self.residual_std, dtype=float).reshape(-1)
            rs.setflags(write=False)
            object.__setattr__(self, "residual_std", rs)
        object.__setattr__(self, "warnings", tuple(self.warnings))
        _, ny, nu = h.shape
        if not self.output_names:
            object.__setattr__(self, "output_names", tuple(f"y{i + 1}" for i in range(ny)))
        if not self.input_names:
            object.__setattr__(self, "input_names", tuple(f"u{j + 1}" for j in range(nu)))

    @property
    def lags(self) -> int:
        return self.h.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs, inputs)`` of the identified model."""
        return self.h.shape[1], self.h.shape[2]

    def step_response(self) -> np.ndarray:
        """Step response of the estimate, ``s[k-1] = Σ_{m<=k} h[m-1]``.

        Returns
        -------
        s : (lags, outputs, inputs) ndarray
        """
        return np.cumsum(self.h, axis=0)

    def fir(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The estimate as a finite-impulse-response state space ``(A, B, C)`` (D = 0).

        One shift register of ``lags`` past values per input, state
        ``x_k = [u_{k-1}, ..., u_{k-lags}]`` input by input, and
        ``y_k = Σ_m h_m u_{k-m}``: exactly the estimate's Markov parameters and
        zero after them.

        Returns
        -------
        A : (lags * inputs, lags * inputs) ndarray
        B : (lags * inputs, inputs) ndarray
        C : (outputs, lags * inputs) ndarray
        """
        n, ny, nu = self.h.shape
        shift = np.eye(n, k=-1)
        A = np.kron(np.eye(nu), shift)
        B = np.kron(np.eye(nu), np.eye(n, 1))
        C = np.transpose(self.h, (1, 2, 0)).reshape(ny, nu * n)
        return A, B, C

    def to_control(self, sample_time: float | None = None):
        """The estimate as a discrete ``control.StateSpace`` (the FIR of :meth:`fir`).

        Parameters
        ----------
        sample_time : float, optional
            The record's sample time; without it ``dt = True`` (discrete, unspecified).
        """
        import control

        A, B, C = self.fir()
        dt = _dt(sample_time)
        d = np.zeros(self.h.shape[1:])
        return control.ss(A, B, C, d, dt, inputs=list(self.input_names), outputs=list(self.output_names))

    def to_dlti(self, sample_time: float | None = None):
        """The estimate as a discrete ``scipy.signal.dlti`` state space (the FIR of :meth:`fir`).

        Parameters
        ----------
        sample_time : float, optional
            The record's sample time; without it ``dt = True`` (discrete, unspecified).
        """
        from scipy.signal import dlti

        A, B, C = self.fir()
        return dlti(A, B, C, np.zeros(self.h.shape[1:]), dt=_dt(sample_time))

    # ---------------------------------------------------------------- files
    def save(self, path: str | os.PathLike) -> Path:
        """Write ``h``, ``stderr`` and the signal names to ``path``: ``.npz``, ``.csv`` or ``.mat``.

        * ``.npz``: arrays ``h`` ``(lags, outputs, inputs)``, ``stderr`` (same shape; absent when the
          method gives none), ``inputs``, ``outputs`` (names) and ``method``;
        * ``.csv``: one row per lag ``k = 1..N``: columns ``lag``, ``pIJ`` (``h[k-1, I-1, J-1]``) for
          every channel in row-major order, then ``pIJ_stderr`` when there are standard errors
          (the layout of the step-response model files, with impulse instead of step coefficients);
        * ``.mat`` (MATLAB, ``scipy.io.savemat``): ``h``, ``stderr`` as above, ``inputs``, ``outputs``
          as cell arrays of names, ``method``.

        The file is written whole or not at all (a temporary file renamed into place).

        Raises
        ------
        IdentifyError
            Another suffix, or the file cannot be written.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        writers = {".npz": self._npz_bytes, ".csv": self._csv_bytes, ".mat": self._mat_bytes}
        if suffix not in writers:
            raise IdentifyError(f"{path}: unknown format {suffix or '(no suffix)'!r}; use .npz, .csv or .mat")
        data = writers[suffix]()
        try:
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        except OSError as exc:
            raise IdentifyError(f"{path}: cannot write ({exc.strerror})") from None
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        except OSError as exc:
            Path(tmp).unlink(missing_ok=True)
            raise IdentifyError(f"{path}: cannot write ({exc.strerror})") from None
        return path

    def _channel_names(self) -> list[str]:
        _, ny, nu = self.h.shape
        return [channel_name(i, j) for i in range(ny) for j in range(nu)]

    def _npz_bytes(self) -> bytes:
        arrays = {"h": self.h, "inputs": np.array(self.input_names), "outputs": np.array(self.output_names)}
        arrays["method"] = np.array(self.method)
        if self.stderr is not None:
            arrays["stderr"] = self.stderr
        buf = io.BytesIO()
        np.savez(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds like allow_pickle
        return buf.getvalue()

    def _csv_bytes(self) -> bytes:
        n = self.h.shape[0]
        names = self._channel_names()
        cols = [self.h.reshape(n, -1)]
        header = ["lag", *names]
        if self.stderr is not None:
            cols.append(self.stderr.reshape(n, -1))
            header += [f"{c}_stderr" for c in names]
        table = np.hstack(cols)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        for k in range(n):
            w.writerow([k + 1, *(repr(float(v)) for v in table[k])])
        return buf.getvalue().encode()

    def _mat_bytes(self) -> bytes:
        from scipy.io import savemat

        doc: dict[str, Any] = {
            "h": self.h,
            "inputs": np.array(self.input_names, dtype=object),
            "outputs": np.array(self.output_names, dtype=object),
            "method": self.method,
        }
        if self.stderr is not None:
            doc["stderr"] = self.stderr
        buf = io.BytesIO()
        savemat(buf, doc)
        return buf.getvalue()

    @classmethod
    def load(cls, path: str | os.PathLike) -> MarkovEstimate:
        """Read what :meth:`save` wrote (``.npz``, ``.csv`` or ``.mat``); settings are not stored.

        Raises
        ------
        IdentifyError
            Unknown suffix, unreadable file or missing arrays.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        try:
            if suffix == ".npz":
                with np.load(path, allow_pickle=False) as z:
                    d = {k: z[k] for k in z.files}
                h, se = d["h"], d.get("stderr")
                ins, outs, method = d["inputs"].tolist(), d["outputs"].tolist(), str(d["method"])
            elif suffix == ".mat":
                from scipy.io import loadmat

                d = loadmat(path, squeeze_me=False)
                h = np.asarray(d["h"], float).reshape(-1, *np.shape(d["h"])[1:])
                se = d.get("stderr")
                ins = [str(np.squeeze(x)) for x in np.ravel(d["inputs"])]
                outs = [str(np.squeeze(x)) for x in np.ravel(d["outputs"])]
                method = str(np.squeeze(d["method"]))
            elif suffix == ".csv":
                h, se = _read_csv(path)
                ins = outs = ()
                method = "file"
            else:
                raise IdentifyError(f"{path}: unknown format {suffix!r}; use .npz, .csv or .mat")
        except (OSError, KeyError, ValueError) as exc:
            raise IdentifyError(f"{path}: cannot read a saved estimate ({exc})") from None
        return cls(
            h=h,
            stderr=se,
            method=method,
            settings={"source": str(path)},
            n_samples=0,
            elapsed=0.0,
            input_names=tuple(ins),
            output_names=tuple(outs),
        )


_NAME = re.compile(r"p([1-9])([1-9])|p([1-9][0-9]*)_([1-9][0-9]*)")


def channel_name(i: int, j: int) -> str:
    """The channel name of 0-based output ``i`` and input ``j``: ``p12``, ``p10_3``, ``p3_12``.

    A copy of ``mpm_testbed.sim.channel_name`` (identify takes arrays and never imports the
    simulator); a test checks the two agree.
    """
    a, b = int(i) + 1, int(j) + 1
    return f"p{a}{b}" if a < 10 and b < 10 else f"p{a}_{b}"


def _channel_index(path: Path, name: str) -> tuple[int, int]:
    """0-based ``(output, input)`` of a column name written by :func:`channel_name`."""
    m = _NAME.fullmatch(name)
    if m is None:
        raise IdentifyError(f"{path}: column {name!r} is no channel name (p12, p10_3, ...)")
    a, b = (m[1], m[2]) if m[1] else (m[3], m[4])
    if channel_name(int(a) - 1, int(b) - 1) != name:  # p1_2 is spelled p12
        raise IdentifyError(f"{path}: column {name!r} is no channel name (p12, p10_3, ...)")
    return int(a) - 1, int(b) - 1


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    names = [c for c in header[1:] if not c.endswith("_stderr")]
    ij = [_channel_index(path, c) for c in names]
    ny, nu = max(i for i, _ in ij) + 1, max(j for _, j in ij) + 1
    n = body.shape[0]
    h = body[:, 1 : 1 + len(names)].reshape(n, ny, nu)
    se = body[:, 1 + len(names) :].reshape(n, ny, nu) if len(header) > 1 + len(names) else None
    return h, se


def _dt(sample_time) -> float | bool:
    if sample_time is None:
        return True
    if isinstance(sample_time, bool) or not isinstance(sample_time, int | float | np.integer | np.floating):
        raise IdentifyError(f"sample_time: expected a number > 0, got {sample_time!r}")
    if not np.isfinite(sample_time) or sample_time <= 0:
        raise IdentifyError(f"sample_time = {sample_time!r}; it must be a finite number > 0")
    return float(sample_time)
