"""Truth log: the full state (Eq. 29), the inputs and the derived motion at
the physics rate (or decimated to a lower rate, :meth:`TruthRecorder.set_rate`).

Rows ``[t, x (n_state), u (7), c (7), d (10)]`` -- time [s], state, inputs of
Eq. (43) applied by the actuators during the step that ENDS at t (the first
row, at t = 0, carries the initial inputs), the normalised command held, and
the derived columns of :data:`DERIVED` (body-axes velocities and tip values
of the state of that row) -- are buffered and appended as raw little-endian
float64 to ``truth.f64`` every ``chunk_rows`` rows, with ``flush``; the
column names are written first to ``truth.json``.  :meth:`TruthRecorder.close`
merges everything into ``truth.npz`` in bounded memory (chunk by chunk,
:func:`hale_sitl.chunked.rows_to_npz_chunked`: a few MiB whatever the
length of the run) and removes the raw file.  If the
process dies before ``close`` (SIGKILL) at most one chunk is lost and
:func:`read_truth` still reads the raw file, with the same arrays.  SIGTERM
and Ctrl-C go through ``close`` (see :mod:`hale_sitl.runtime.loop`).

Size: ``8 * n_cols`` bytes per row, ``n_cols = 1 + n_state + 14 + 10`` (53
with 2 bending and 2 torsion modes per half-wing: 424 B per row); at the
physics rate of the default plant (500 Hz) 763 MB per simulated hour, at
``--truth-rate 10`` 15.3 MB (see docs/runtime.md).  Decimation keeps the
first row of every ``1 / rate`` interval of simulation time (rows at
``t = k / rate`` when the physics step divides it): samples, not averages.

Arrays of a truth log (``read_truth``), one row per physics step:

=====================  ========  ===============================================
``t``                  (N,)      simulation time [s]
``x``                  (N, ns)   state of Eq. (29), names in ``state_names``
``u``                  (N, 7)    inputs of Eq. (43), names in ``input_names``
``command``            (N, 7)    normalised command held by the actuators
``v_body_m_s``         (N, 3)    u, v, w: inertial velocity of the body origin
                                 in body axes [m/s] (V = M(q)^-1 p, Eq. 10)
``omega_body_rad_s``   (N, 3)    p, q, r: body angular velocity [rad/s]
``tip_deflection_m``   (N, 2)    right, left wing tip, + down [m]
``tip_twist_rad``      (N, 2)    right, left wing tip, + nose up [rad]
=====================  ========  ===============================================
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from hale_sitl.chunked import ChunkedRows, read_rows, row_count, rows_to_npz_chunked

RAW_NAME = "truth.f64"
META_NAME = "truth.json"
NPZ_NAME = "truth.npz"
SMALL_ARRAY_BYTES = 1 << 16
"""``read_truth(mmap=True)`` reads arrays smaller than this whole (the names)."""

DERIVED: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("v_body_m_s", ("u", "v", "w")),
    ("omega_body_rad_s", ("p", "q", "r")),
    ("tip_deflection_m", ("tip_deflection_r", "tip_deflection_l")),
    ("tip_twist_rad", ("tip_twist_r", "tip_twist_l")),
)
"""Derived arrays of the truth log, in column order, with their column names."""
N_DERIVED = sum(len(cols) for _name, cols in DERIVED)


class TruthRecorder:
    """Chunked writer of the truth log in directory ``log_dir``.

    Parameters
    ----------
    log_dir : str or Path
        Created if missing.
    state_names, input_names : sequence of str
    chunk_rows : int
        Rows buffered between appends (500 = 1 s at 500 Hz).
    """

    def __init__(self, log_dir, state_names, input_names, chunk_rows: int = 500) -> None:
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.state_names, self.input_names = tuple(state_names), tuple(input_names)
        ns, ni = len(self.state_names), len(self.input_names)
        self._cols = (1 + ns, 1 + ns + ni, 1 + ns + 2 * ni)  # ends of x, u, command
        self.n_cols = self._cols[2] + N_DERIVED
        self.closed = False
        meta = {"columns": ["t"] + list(self.state_names) + list(self.input_names)
                + [f"cmd_{n}" for n in self.input_names] + [c for _name, cols in DERIVED for c in cols],
                "state_names": list(self.state_names), "input_names": list(self.input_names),
                "derived": [[name, len(cols)] for name, cols in DERIVED],
                "dtype": "<f8", "n_cols": self.n_cols}
        (self.dir / META_NAME).write_text(json.dumps(meta, indent=1))
        self._chunks = ChunkedRows(self.dir / RAW_NAME, self.n_cols, chunk_rows)
        npz = self.dir / NPZ_NAME
        if npz.exists():
            npz.unlink()
        self.rate_hz: float | None = None
        """Rows per simulated second (None: every row appended is kept)."""
        self._last_bin: int | None = None
        self._last_t: float | None = None
        self.skipped = 0
        """Rows not kept by the decimation."""

    def set_rate(self, rate_hz: float | None) -> None:
        """Keep the first row of every ``1 / rate_hz`` [s] of simulation time
        (None: all rows).  Rows already kept stay."""
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"truth-log rate must be a finite rate > 0 Hz (got {rate_hz})")
        self.rate_hz = None if rate_hz is None else float(rate_hz)
        self._last_bin = None if rate_hz is None or self._last_t is None else self._bin(self._last_t)

    def _bin(self, t: float) -> int:
        return math.floor(t * self.rate_hz + 1e-6)  # the 1/rate interval of t (round-off tolerant)

    @property
    def path(self) -> Path:
        """The final log (``truth.npz``; exists after :meth:`close`)."""
        return self.dir / NPZ_NAME

    def append(self, t: float, x, u, command, derived=None) -> None:
        """Buffer one row.

        Parameters
        ----------
        t : float
            Simulation time [s].
        x, u, command : array_like
            State, inputs, normalised command.
        derived : array_like, optional
            The :data:`N_DERIVED` values of :data:`DERIVED` in order
            (v_body, omega_body, tip deflection r/l, tip twist r/l); NaN if
            omitted.
        """
        if self.rate_hz is not None:
            k = self._bin(t)
            if self._last_bin is not None and k <= self._last_bin:
                self.skipped += 1
                return
            self._last_bin = k
        self._last_t = t
        row = self._chunks.slot()
        a, b, c = self._cols
        row[0] = t
        row[1:a] = x
        row[a:b] = u
        row[b:c] = command
        row[c:] = np.nan if derived is None else derived
        self._chunks.commit()

    def append_rows(self, t, x, u, command, derived) -> None:
        """:meth:`append` of many rows at once: ``t`` (n,), ``x`` (n, n_state), ``u`` (n, 7),
        ``command`` (7,) or (n, 7), ``derived`` (n, N_DERIVED); the same rows, the same decimation."""
        n = len(t)
        if n == 0:
            return
        a, b, c = self._cols
        block = np.empty((n, self.n_cols))
        block[:, 0] = t
        block[:, 1:a] = x
        block[:, a:b] = u
        block[:, b:c] = command
        block[:, c:] = derived
        ts = block[:, 0].tolist()
        chunks = self._chunks
        if self.rate_hz is None:
            for row in block:
                chunks.append(row)
            self._last_t = ts[-1]
            return
        for i, ti in enumerate(ts):
            k = self._bin(ti)
            if self._last_bin is not None and k <= self._last_bin:
                self.skipped += 1
                continue
            self._last_bin = k
            self._last_t = ti
            chunks.append(block[i])

    @property
    def rows(self) -> int:
        """Rows appended so far."""
        return self._chunks.rows

    def flush(self) -> None:
        """Append the buffered rows to the raw file and flush it to the OS."""
        self._chunks.flush()

    def close(self) -> Path:
        """Flush, merge into ``truth.npz`` chunk by chunk (bounded memory) and
        remove the raw file (idempotent)."""
        if self.closed:
            return self.path
        self._chunks.close()
        ns, ni = len(self.state_names), len(self.input_names)
        columns = {"t": 0, "x": (1, 1 + ns), "u": (1 + ns, 1 + ns + ni), "command": (1 + ns + ni, 1 + ns + 2 * ni)}
        c = self._cols[2]
        for name, cols in DERIVED:
            columns[name] = (c, c + len(cols))
            c += len(cols)
        rows_to_npz_chunked(self.path, self.dir / RAW_NAME, self.n_cols, columns,
                            extra={"state_names": np.array(self.state_names),
                                   "input_names": np.array(self.input_names)})
        (self.dir / RAW_NAME).unlink(missing_ok=True)
        self.closed = True
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _read_raw(log_dir: Path, mmap: bool = False) -> dict:
    meta = json.loads((log_dir / META_NAME).read_text())
    n_cols = int(meta["n_cols"])
    if mmap:
        n = row_count(log_dir / RAW_NAME, n_cols)
        rows = np.memmap(log_dir / RAW_NAME, dtype="<f8", mode="r", shape=(n, n_cols)) if n else np.empty((0, n_cols))
        take = lambda a: a  # noqa: E731  (views of the mapped file)
    else:
        rows = read_rows(log_dir / RAW_NAME, n_cols)
        take = np.array
    ns, ni = len(meta["state_names"]), len(meta["input_names"])
    out = {
        "t": take(rows[:, 0]), "x": take(rows[:, 1:1 + ns]), "u": take(rows[:, 1 + ns:1 + ns + ni]),
        "command": take(rows[:, 1 + ns + ni:1 + ns + 2 * ni]),
        "state_names": np.array(meta["state_names"]), "input_names": np.array(meta["input_names"]),
    }
    c = 1 + ns + 2 * ni
    for name, width in meta.get("derived", []):  # logs written before the derived columns have none
        out[name] = take(rows[:, c:c + width])
        c += width
    return out


def _mapped_npz(path: Path) -> dict:
    """The arrays of an uncompressed ``.npz`` as read-only memory maps (what
    :meth:`TruthRecorder.close` writes); compressed members are read whole."""
    out = {}
    with zipfile.ZipFile(path) as z, open(path, "rb") as f:
        for info in z.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            with z.open(info) as member:
                version = np.lib.format.read_magic(member)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, fortran, dtype = read_header(member)
                header_len = member.tell()
                small = int(np.prod(shape)) * dtype.itemsize < SMALL_ARRAY_BYTES
                if small or info.compress_type != zipfile.ZIP_STORED or dtype.hasobject:
                    with np.load(path) as whole:
                        out[name] = whole[name]
                    continue
            # the member's data start: its local header (30 bytes + name + extra) then the .npy header
            f.seek(info.header_offset + 26)
            name_len, extra_len = np.frombuffer(f.read(4), dtype="<u2")
            start = info.header_offset + 30 + int(name_len) + int(extra_len) + header_len
            out[name] = np.memmap(path, dtype=dtype, mode="r", offset=start, shape=shape,
                                  order="F" if fortran else "C")
    return out


def read_truth(path, mmap: bool = False) -> dict:
    """Read a truth log: a directory (``truth.npz``, or the raw chunks of an
    unfinished run) or a ``truth.npz`` file.

    Parameters
    ----------
    path : str or Path
    mmap : bool
        Memory-map the arrays instead of loading them (read-only; a log of a
        days-long run then costs the pages a reader touches, not its size).

    Returns
    -------
    dict
        ``t`` (N,), ``x`` (N, n_state), ``u`` (N, 7), ``command`` (N, 7),
        ``v_body_m_s`` (N, 3), ``omega_body_rad_s`` (N, 3),
        ``tip_deflection_m`` (N, 2), ``tip_twist_rad`` (N, 2),
        ``state_names``, ``input_names`` (see the module docstring).
    """
    p = Path(path)
    if p.is_dir():
        if (p / NPZ_NAME).exists():
            p = p / NPZ_NAME
        else:
            return _read_raw(p, mmap)
    if mmap:
        return _mapped_npz(p)
    with np.load(p) as z:
        return {k: z[k] for k in z.files}
