"""The wing's elastic state in ``DEBUG_FLOAT_ARRAY`` messages named "ELASTIC".

Float layout (documented field by field in ``docs/mavlink.md``)::

    ELASTIC_HEADER (10 floats), then the modal arrays of ELASTIC_ARRAYS in
    order, each n_bending (q, s) or n_torsion (xi, eta) floats long.

so a sample with ``nb`` bending and ``nt`` torsion modes per half-wing takes
``10 + 4 * (nb + nt)`` floats.  One message carries 58 floats; a longer layout
is split over several messages with the same ``time_usec`` and
``array_id = 0, 1, 2, ...`` (chunk ``k`` holds floats ``58 k .. 58 k + 57``);
unused trailing floats are 0.  Values are float32 on the wire.
"""

from __future__ import annotations

import dataclasses
import math
import operator

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from hale_sitl.records import ElasticSample, record_maker

from .codec import FLOAT64, time_usec

ELASTIC_NAME = "ELASTIC"
_NAME = ELASTIC_NAME.encode("ascii")
FLOATS_PER_MESSAGE = 58

ELASTIC_HEADER: tuple[str, ...] = (
    "n_bending",
    "n_torsion",
    "tip_deflection_r_m",
    "tip_deflection_l_m",
    "tip_twist_r_rad",
    "tip_twist_l_rad",
    "tip_accel_z_r_m_s2",
    "tip_accel_z_l_m_s2",
    "root_bending_moment_r_nm",
    "root_bending_moment_l_nm",
)
"""Names of the first floats; the first two are the mode counts per half-wing."""

ELASTIC_ARRAYS: tuple[tuple[str, str], ...] = (
    ("q_r", "n_bending"),
    ("q_l", "n_bending"),
    ("xi_r", "n_torsion"),
    ("xi_l", "n_torsion"),
    ("s_r", "n_bending"),
    ("s_l", "n_bending"),
    ("eta_r", "n_torsion"),
    ("eta_l", "n_torsion"),
)
"""Modal arrays after the header, in order, with the count that sizes each."""


def elastic_layout(n_bending: int, n_torsion: int) -> tuple[str, ...]:
    """Name of every float, e.g. ``("n_bending", ..., "q_r[0]", ...)``."""
    counts = {"n_bending": n_bending, "n_torsion": n_torsion}
    names = list(ELASTIC_HEADER)
    for name, count in ELASTIC_ARRAYS:
        names.extend(f"{name}[{i}]" for i in range(counts[count]))
    return tuple(names)


def _size(x) -> int:
    return x.size if type(x) is np.ndarray else np.size(x)


_BENDING = tuple(count == "n_bending" for _, count in ELASTIC_ARRAYS)
_FIRST_BENDING, _FIRST_TORSION = _BENDING.index(True), _BENDING.index(False)


def _counts_of(sizes: list) -> tuple[int, int]:
    """(n_bending, n_torsion) from the sizes of the arrays of ELASTIC_ARRAYS, in its order: each
    count is its first array's size, and every array must have its count's size."""
    nb, nt = sizes[_FIRST_BENDING], sizes[_FIRST_TORSION]
    expected = [nb if bending else nt for bending in _BENDING]
    if sizes != expected:
        k = next(i for i, (n, e) in enumerate(zip(sizes, expected)) if n != e)
        name, count = ELASTIC_ARRAYS[k]
        raise ValueError(f"ElasticSample.{name} has {sizes[k]} values, expected {expected[k]} ({count})")
    return nb, nt


def _mode_counts(sample: ElasticSample) -> tuple[int, int]:
    return _counts_of([_size(getattr(sample, name)) for name, _ in ELASTIC_ARRAYS])


def pack_elastic(sample: ElasticSample) -> np.ndarray:
    """ElasticSample -> flat float vector in the documented layout (SI)."""
    nb, nt = _mode_counts(sample)
    head = [float(nb), float(nt)] + [float(getattr(sample, n)) for n in ELASTIC_HEADER[2:]]
    arrays = [np.asarray(getattr(sample, name), dtype=float).ravel() for name, _ in ELASTIC_ARRAYS]
    return np.concatenate([np.array(head)] + arrays)


def unpack_elastic(values, time_s: float) -> ElasticSample:
    """Flat float vector (documented layout) -> ElasticSample.

    Raises
    ------
    ValueError
        If the vector is shorter than its header says.
    """
    values = np.asarray(values, dtype=float)
    if values.size < len(ELASTIC_HEADER):
        raise ValueError(f"elastic vector has {values.size} floats, header needs {len(ELASTIC_HEADER)}")
    counts = {"n_bending": int(round(values[0])), "n_torsion": int(round(values[1]))}
    need = len(ELASTIC_HEADER) + 4 * (counts["n_bending"] + counts["n_torsion"])
    if min(counts.values()) < 0 or values.size < need:
        raise ValueError(f"elastic vector has {values.size} floats, layout needs {need}")
    at = len(ELASTIC_HEADER)
    arrays = []
    for _name, count in ELASTIC_ARRAYS:
        n = counts[count]
        arrays.append(values[at : at + n].copy())
        at += n
    # ElasticSample's fields: time, the arrays in ELASTIC_ARRAYS' order, then the header's floats
    return _SAMPLE(time_s, *arrays, *values[2:len(ELASTIC_HEADER)].tolist())


def _one_message_sample(data, nb: int, nt: int, time_s: float) -> ElasticSample:
    """:func:`unpack_elastic` of one message's floats ``data`` (counts ``nb``, ``nt`` >= 0 read from
    it, the layout within it): the same numbers, the modal arrays as slices of one array made for
    this sample (not copies of a shared vector)."""
    at = len(ELASTIC_HEADER)
    flat = np.array(data[at:at + 4 * (nb + nt)], dtype=float)
    arrays, k = [], 0
    for _name, count in ELASTIC_ARRAYS:
        n = nb if count == "n_bending" else nt
        arrays.append(flat[k:k + n])
        k += n
    return _SAMPLE(time_s, *arrays, *[float(x) for x in data[2:at]])


_SAMPLE = record_maker(ElasticSample)
if tuple(f.name for f in dataclasses.fields(ElasticSample)) != \
        ("time_s", *(name for name, _ in ELASTIC_ARRAYS), *ELASTIC_HEADER[2:]):
    raise ImportError("ElasticSample's fields are not in the order unpack_elastic builds them")


def elastic_fields(sample: ElasticSample) -> list[tuple]:
    """The field values (pymavlink's constructor order) of each ELASTIC ``DEBUG_FLOAT_ARRAY`` of
    ``sample``: the floats of :func:`elastic_values` in chunks of 58, ``array_id`` 0, 1, ..."""
    values = elastic_values(sample)
    t_us = time_usec(sample.time_s)
    return [(t_us, _NAME, k, values[k * FLOATS_PER_MESSAGE:(k + 1) * FLOATS_PER_MESSAGE])
            for k in range(len(values) // FLOATS_PER_MESSAGE)]


def encode_elastic(sample: ElasticSample) -> list:
    """ElasticSample -> list of ``DEBUG_FLOAT_ARRAY`` messages (one unless the
    layout exceeds 58 floats)."""
    return [mavlink.MAVLink_debug_float_array_message(*fields) for fields in elastic_fields(sample)]


def _float_list(a) -> list:
    """An array's floats, flattened, as Python floats (a 1-D float64 array's own, without a copy)."""
    if type(a) is np.ndarray and (a.dtype is FLOAT64 or a.dtype == FLOAT64):
        return (a if a.ndim == 1 else a.ravel()).tolist()
    return np.asarray(a, dtype=float).ravel().tolist()


_ARRAYS_OF = operator.attrgetter(*(name for name, _ in ELASTIC_ARRAYS))
_HEADER_OF = operator.attrgetter(*ELASTIC_HEADER[2:])


def elastic_values(sample: ElasticSample) -> list:
    """The floats of :func:`pack_elastic` as Python floats, without the intermediate arrays, zero-padded
    to whole messages (what :func:`encode_elastic` sends)."""
    arrays = [_float_list(a) for a in _ARRAYS_OF(sample)]
    nb, nt = _counts_of([len(a) for a in arrays])
    values = [float(nb), float(nt)]
    values += map(float, _HEADER_OF(sample))
    for a in arrays:
        values += a
    n_msgs = max(1, math.ceil(len(values) / FLOATS_PER_MESSAGE))
    return values + [0.0] * (n_msgs * FLOATS_PER_MESSAGE - len(values))


class ElasticDecoder:
    """Reassemble "ELASTIC" ``DEBUG_FLOAT_ARRAY`` chunks into ElasticSample.

    Chunks of one sample share ``time_usec``; a chunk with a new time starts
    a new sample and discards an incomplete one (counted in ``incomplete``).
    """

    def __init__(self) -> None:
        self._time_usec: int | None = None
        self._chunks: dict[int, list[float]] = {}
        self.incomplete = 0

    @property
    def pending(self) -> int:
        """Chunks held of a sample not complete yet (0: none)."""
        return len(self._chunks)

    def feed(self, msg) -> ElasticSample | None:
        """Feed one message; returns a sample when all its chunks are in."""
        if msg.get_type() != "DEBUG_FLOAT_ARRAY":
            return None
        name = msg.name.decode("ascii", "replace") if isinstance(msg.name, bytes) else msg.name
        if name.rstrip("\x00") != ELASTIC_NAME:
            return None
        if msg.time_usec != self._time_usec:
            if self._chunks:
                self.incomplete += 1
            self._time_usec, self._chunks = msg.time_usec, {}
        data = msg.data
        if msg.array_id == 0 and not self._chunks:
            nb, nt = int(round(data[0])), int(round(data[1]))
            if len(ELASTIC_HEADER) + 4 * (nb + nt) <= FLOATS_PER_MESSAGE:
                # a whole sample in one message (the usual layout): what the reassembly below gives
                if nb < 0 or nt < 0:
                    return unpack_elastic(np.array(data, dtype=float), msg.time_usec * 1e-6)  # (raises)
                return _one_message_sample(data, nb, nt, msg.time_usec * 1e-6)
        self._chunks[msg.array_id] = list(data)
        if 0 not in self._chunks:
            return None
        head = self._chunks[0]
        need = len(ELASTIC_HEADER) + 4 * (int(round(head[0])) + int(round(head[1])))
        n_msgs = max(1, math.ceil(need / FLOATS_PER_MESSAGE))
        if any(k not in self._chunks for k in range(n_msgs)):
            return None
        flat = np.concatenate([self._chunks[k] for k in range(n_msgs)])
        self._chunks = {}
        return unpack_elastic(flat, msg.time_usec * 1e-6)
