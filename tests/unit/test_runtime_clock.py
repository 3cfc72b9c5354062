"""The clocks' companion for real-time loops: the heap frozen while a loop runs, and the
garbage collector's pauses measured."""

from __future__ import annotations

import gc

import pytest

from i2snake.runtime.clock import GcPauses


class Cycle:
    """An object in a reference cycle: only the collector frees it (found by ``type(o) is``:
    ``isinstance`` on every tracked object trips objects that refuse attribute access)."""

    def __init__(self) -> None:
        self.me = self


@pytest.fixture(autouse=True)
def no_frozen_heap():
    gc.unfreeze()  # a test of freezing starts from a heap nobody froze
    yield
    gc.unfreeze()


def test_the_heap_built_before_is_frozen_and_unfrozen_after():
    before = [Cycle() for _ in range(1000)]
    with GcPauses(collect=True):
        assert gc.get_freeze_count() >= 1000
        frozen = gc.get_freeze_count()
        made_inside = [Cycle() for _ in range(500)]
        # what the loop allocates is not frozen: the collector still sees it
        assert gc.get_freeze_count() == frozen
    assert gc.get_freeze_count() == 0
    del before, made_inside


def test_garbage_made_before_is_collected_not_frozen():
    Cycle()  # unreachable at once, freed only by a collection
    counts = []
    with GcPauses(collect=True):
        counts.append(sum(type(o) is Cycle for o in gc.get_objects()))
    assert counts == [0]


def test_without_collect_the_garbage_is_frozen_too():
    Cycle()
    with GcPauses():  # (the default: no collection before freezing)
        assert gc.get_freeze_count() > 0
    gc.collect()
    assert not any(type(o) is Cycle for o in gc.get_objects())


def test_collections_inside_are_counted_with_their_pause():
    with GcPauses(collect=True) as p:
        for _ in range(3):
            gc.collect()
    assert p.collections == 3 and p.max_pause > 0.0
    gc.collect()
    assert p.collections == 3  # its callback is gone with the context


def test_nested_contexts_freeze_more_and_only_the_outermost_unfreezes():
    with GcPauses(collect=False):
        outer = gc.get_freeze_count()
        more = [Cycle() for _ in range(200)]
        with GcPauses(collect=True):  # inner: never collects
            assert gc.get_freeze_count() >= outer + 200
        assert gc.get_freeze_count() >= outer + 200  # the inner exit keeps the heap frozen
    assert gc.get_freeze_count() == 0
    del more
