"""The autopilot's own log: what it measured, wanted and commanded.

Rows at the sensor rate appended in chunks to ``autopilot.f64`` (raw
little-endian float64, column names in ``autopilot.json``), merged into
``autopilot.npz`` on close; an unfinished run's raw file is read by
:func:`read_autopilot_log`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hale_sitl.chunked import ChunkedRows, read_rows, save_npz_atomic

RAW, META, NPZ = "autopilot.f64", "autopilot.json", "autopilot.npz"


class AutopilotLog:
    """One row per logged sensor period, columns named by ``columns``."""

    def __init__(self, log_dir, columns, chunk_rows: int = 250) -> None:
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        (self.dir / META).write_text(json.dumps({"columns": list(self.columns), "dtype": "<f8"}, indent=1))
        self._chunks = ChunkedRows(self.dir / RAW, len(self.columns), chunk_rows)
        self.closed = False

    @property
    def rows(self) -> int:
        return self._chunks.rows

    def append(self, row) -> None:
        self._chunks.append(row)

    def slot(self):
        """The next row's buffer (a view) to fill in place before :meth:`commit` (no row array built)."""
        return self._chunks.slot()

    def commit(self) -> None:
        self._chunks.commit()

    def flush(self) -> None:
        self._chunks.flush()

    def close(self) -> Path:
        if self.closed:
            return self.dir / NPZ
        self._chunks.close()
        save_npz_atomic(self.dir / NPZ, read_autopilot_log(self.dir, prefer_npz=False))
        (self.dir / RAW).unlink(missing_ok=True)
        self.closed = True
        return self.dir / NPZ


def read_autopilot_log(log_dir, prefer_npz: bool = True) -> dict:
    """Columns by name (arrays) and ``columns`` (their order)."""
    d = Path(log_dir)
    if prefer_npz and (d / NPZ).exists():
        with np.load(d / NPZ) as z:
            return {k: z[k] for k in z.files}
    cols = json.loads((d / META).read_text())["columns"]
    rows = read_rows(d / RAW, len(cols))
    out = {name: rows[:, i].copy() for i, name in enumerate(cols)}
    out["columns"] = np.array(cols)
    return out
