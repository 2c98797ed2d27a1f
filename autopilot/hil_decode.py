"""The period's DEBUG_FLOAT_ARRAY messages (ELASTIC, WINGSENS) from their payload's values in wire
order (a light record's ``wire_fields()``: time_usec, array_id, the raw name, the 58 floats), as
``hale_sitl.mavlink.elastic.ElasticDecoder.feed`` and ``hale_sitl.mavlink.wingsens.decode_wingsens``
decode the message: the same records, without the message's fields (a 58-float list and a name
string it would build for nothing).  Anything off the usual path goes to those functions."""

from __future__ import annotations

from hale_sitl.mavlink import elastic, wingsens

ELASTIC_NAME = elastic.ELASTIC_NAME.encode("ascii")
WINGSENS_NAME = wingsens.WINGSENS_NAME.encode("ascii")
_N_HEADER = len(elastic.ELASTIC_HEADER)


def array_name(w) -> bytes:
    """The name of a DEBUG_FLOAT_ARRAY of wire values ``w``: its bytes up to the first NUL (what
    pymavlink's ``str`` of the field, less trailing NULs, compares equal to an ASCII name by)."""
    return w[2].split(b"\x00", 1)[0]


class _Readings:
    """What ``wingsens.decode_wingsens`` reads of a message."""

    __slots__ = ("time_usec", "data")

    def __init__(self, time_usec: int, data) -> None:
        self.time_usec, self.data = time_usec, data


def wingsens_of(w):
    """``wingsens.decode_wingsens`` of a WINGSENS message's wire values ``w`` (raises as it does)."""
    return wingsens.decode_wingsens(_Readings(w[0], w[3:]))


def elastic_of(w, decoder: elastic.ElasticDecoder, msg):
    """``decoder.feed(msg)`` of an ELASTIC message ``msg`` with wire values ``w``: a whole sample in
    one message while the decoder holds no chunks (the usual layout) is built here, from the
    floats; the rest (chunks, odd counts) is the decoder's.  (The decoder's only state is its
    chunks: with none held, a whole one-message sample leaves it as it was.)"""
    if w[1] == 0 and decoder.pending == 0:
        nb, nt = int(round(w[3])), int(round(w[4]))
        if nb >= 0 and nt >= 0 and _N_HEADER + 4 * (nb + nt) <= elastic.FLOATS_PER_MESSAGE:
            return elastic._one_message_sample(w[3:], nb, nt, w[0] * 1e-6)
    return decoder.feed(msg)
