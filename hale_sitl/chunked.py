"""Crash-tolerant logs of float64 rows: the one mechanism behind the plant's
truth log and the autopilot's log.

Rows are buffered and appended as raw little-endian float64 to a file every
``chunk_rows`` rows (:meth:`ChunkedRows.flush` also flushes to the OS), so a
killed process loses at most one chunk and the raw file stays readable
(:func:`read_rows` keeps whole rows only).  On a clean close the owner
merges the rows into an ``.npz`` (:func:`save_npz_atomic`) and removes the
raw file.  Depends on numpy only (the autopilot uses it too).

:func:`save_npz_atomic` takes arrays in memory (fine for short logs);
:func:`rows_to_npz_chunked` writes the ``.npz`` straight from the raw file
in bounded memory (a few MiB whatever the length of the log: the truth log
of a days-long run).
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

MERGE_CHUNK_ROWS = 4096
"""Rows read at a time by :func:`rows_to_npz_chunked`."""


class ChunkedRows:
    """Buffered append-only file of ``n_cols``-wide float64 rows.

    Fill :meth:`slot` in place and :meth:`commit` it, or :meth:`append` a row.
    """

    def __init__(self, path, n_cols: int, chunk_rows: int = 500, fill: float = np.nan) -> None:
        self.path = Path(path)
        self._buf = np.full((int(chunk_rows), int(n_cols)), fill)
        self._n = 0
        self.rows = 0
        self._file = open(self.path, "wb")

    def slot(self) -> np.ndarray:
        """The next row's buffer (a view), to fill before :meth:`commit`."""
        return self._buf[self._n]

    def commit(self) -> None:
        self._n += 1
        self.rows += 1
        if self._n == self._buf.shape[0]:
            self.flush()

    def append(self, row) -> None:
        self._buf[self._n] = row
        self.commit()

    def flush(self) -> None:
        """Append the buffered rows to the file and flush it to the OS."""
        if self._n and not self._file.closed:
            self._file.write(np.ascontiguousarray(self._buf[: self._n], dtype="<f8").tobytes())
            self._file.flush()
        self._n = 0

    def close(self) -> None:
        self.flush()
        self._file.close()


def read_rows(path, n_cols: int) -> np.ndarray:
    """The whole rows of a raw file (a torn last row of a killed writer is left out)."""
    raw = np.fromfile(path, dtype="<f8")
    return raw[: (raw.size // n_cols) * n_cols].reshape(-1, n_cols)


def save_npz_atomic(path, data: dict) -> Path:
    """``np.savez`` to a temporary name, then rename: a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **data)
    os.replace(tmp, path)
    return path


def row_count(path, n_cols: int) -> int:
    """Whole rows in a raw file."""
    return Path(path).stat().st_size // (8 * int(n_cols))


def rows_to_npz_chunked(path, raw_path, n_cols: int, columns: dict, extra: dict | None = None,
                        chunk_rows: int = MERGE_CHUNK_ROWS) -> Path:
    """Write ``path`` (.npz, readable by ``numpy.load``) from the raw rows of
    ``raw_path`` without holding them in memory.

    One pass over the raw file splits the column groups into one ``.npy``
    file each (next to ``path``), then they are stored (uncompressed, ZIP64
    when large) into the archive, written aside and renamed: a reader never
    sees half a file.  Memory: ``chunk_rows`` rows at a time.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` to write.
    raw_path : str or Path
        Raw little-endian float64 rows (a torn last row is left out).
    n_cols : int
        Row width.
    columns : dict
        Array name -> column index (a 1-D array) or ``(start, stop)`` (a 2-D
        array of those columns).
    extra : dict, optional
        Small arrays stored as they are (e.g. names).
    """
    path, raw_path, n_cols = Path(path), Path(raw_path), int(n_cols)
    n = row_count(raw_path, n_cols)
    parts = {}
    files = {}
    try:
        for name, spec in columns.items():
            sl = (spec, spec + 1, True) if isinstance(spec, (int, np.integer)) else (int(spec[0]), int(spec[1]), False)
            part = path.with_name(f".{path.name}.{name}.npy.tmp")
            f = open(part, "wb")
            files[name] = f
            parts[name] = (part, sl)
            shape = (n,) if sl[2] else (n, sl[1] - sl[0])
            np.lib.format.write_array_header_2_0(f, {"descr": "<f8", "fortran_order": False, "shape": shape})
        with open(raw_path, "rb") as raw:
            left = n
            while left > 0:
                k = min(int(chunk_rows), left)
                block = np.fromfile(raw, dtype="<f8", count=k * n_cols).reshape(k, n_cols)
                for name, (_part, (a, b, _one)) in parts.items():
                    files[name].write(np.ascontiguousarray(block[:, a:b]).data)
                left -= k
        for f in files.values():
            f.close()
        tmp = path.with_name(path.name + ".tmp.npz")
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
            for name, (part, _sl) in parts.items():
                z.write(part, arcname=name + ".npy")
            for name, value in (extra or {}).items():
                with z.open(name + ".npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
        os.replace(tmp, path)
    finally:
        for f in files.values():
            f.close()
        for part, _sl in parts.values():
            part.unlink(missing_ok=True)
    return path
