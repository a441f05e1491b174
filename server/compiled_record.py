"""A tuple of arrays and scalars held as one compiled record: one argument where there were dozens.

Each array handed to a numba kernel from Python is checked and unboxed at every call, a fraction
of a microsecond each (its type worked out, a reference wrapped), and a tuple of them costs more
(each element typed in Python). A kernel called once per control period with some seventy arrays
(the control pass) spent ~26 µs a call on that alone. What stays the same from call to call goes
into a `Record` once instead (`record(items)`, one unboxing of the arrays when it is made); a
call then unboxes the record alone, ~3 µs, and the kernel unpacks `rec.items`.

The record holds the arrays themselves, not copies: what is edited in place, and views into other
libraries' buffers (pinocchio's placements, MuJoCo's `MjData`, which never move), the kernel sees
as they are at the call. Its scalars are fixed when it is made: make a new record when one
changes, or when an array is replaced by another.

The record's type is the items' tuple type; the maker is compiled (and cached) once per such type
(numba's `structref.define_proxy` constructor would be compiled anew in every process).
"""

from __future__ import annotations

import numba
from numba.core import types
from numba.core.extending import overload
from numba.experimental import structref


@structref.register
class RecordType(types.StructRef):
    """The compiled type of a `Record`: one field, `items`, typed as its tuple."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Record(structref.StructRefProxy):
    """A tuple of arrays and scalars as one compiled object (`record` makes it)."""


structref.define_boxing(RecordType, Record)


def _new_record(items):
    raise NotImplementedError("compiled only: `record`")


@overload(_new_record)
def _new_record_typed(items):
    record_type = RecordType([("items", items)])

    def make(items):
        rec = structref.new(record_type)
        rec.items = items
        return rec

    return make


@numba.njit(cache=True)
def record(items):
    """`items` (a tuple, nested tuples allowed) as one `Record`; compiled code reads `rec.items`."""
    return _new_record(items)
