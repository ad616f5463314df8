"""The live ingest's collector settings: the start-up's objects frozen out of the full
passes, what the run makes still collected; the passes timed per generation."""

import gc
import weakref

from corrmeas import gcpause


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def test_settle_freezes_the_start_up_and_later_cycles_are_still_collected():
    try:
        before = _Node()
        n = gcpause.settle()
        assert n == gc.get_freeze_count() > 1000  # the test process' imports at least
        # a full pass no longer sees the frozen objects: it walks only what came after
        assert not any(o is before for o in gc.get_objects())
        a, b = _Node(), _Node()
        a.other, b.other = b, a  # a reference cycle made during the run
        gone = weakref.ref(a)
        del a, b
        assert gone() is not None  # reference counting alone cannot free a cycle
        gc.collect()
        assert gone() is None
    finally:
        gc.unfreeze()
    assert gc.get_freeze_count() == 0


def test_pauses_are_timed_per_generation_and_taken_afresh():
    pauses = gcpause.GcPauses().start()
    try:
        gc.collect(2)
        gc.collect(0)
        gc.collect(0)
        got = pauses.take()
        assert got[2].count >= 1
        assert got[0].count >= 2
        assert got[2].max_s > 0
        assert got[2].total_s >= got[2].max_s
        again = pauses.take()
        assert [s.count for s in again] == [0, 0, 0]
    finally:
        pauses.stop()
    gc.collect(2)
    assert pauses.take()[2].count == 0  # stopped: no longer called
