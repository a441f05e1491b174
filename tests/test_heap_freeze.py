"""The long-lived heap is left out of the garbage collector's passes before a run
(`warmup.freeze_long_lived`): once per process, and what is made afterwards is still collected."""

from __future__ import annotations

import gc
import weakref

from server.session.warmup import freeze_long_lived


class _Node:
    pass


def test_the_heap_is_frozen_once_and_later_cycles_are_still_collected():
    freeze_long_lived()
    frozen = gc.get_freeze_count()
    assert frozen > 0
    # a second call freezes nothing more: once per process. Made between the calls, 1000 live
    # objects a second freeze would take; the count may only fall meanwhile (a frozen object
    # another thread of this worker frees leaves the permanent generation: 364235 → 364233 seen)
    kept = [_Node() for _ in range(1000)]
    freeze_long_lived()
    assert gc.get_freeze_count() < frozen + len(kept)
    # a reference cycle made after the freeze, dropped: the collector still frees it
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    gone = weakref.ref(a)
    del a, b
    gc.collect()
    assert gone() is None
