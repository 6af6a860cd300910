"""renderer.bounded_memo.BoundedMemo against a plain model of least-recently-used eviction."""
from __future__ import annotations

import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer.bounded_memo import BoundedMemo


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 5), st.lists(st.tuples(st.booleans(), st.integers(0, 7)), max_size=40))
def test_it_keeps_the_most_recently_used_entries_as_a_list_model_does(size, operations):
    memo, model, hits, misses = BoundedMemo(size), [], 0, 0      # model: keys, oldest use first
    for is_put, key in operations:
        if is_put:
            memo.put(key, key * 10)
            if key in model:
                model.remove(key)
            model.append(key)
            del model[:-size]
        else:
            got = memo.get(key)
            if key in model:
                hits += 1
                model.remove(key)
                model.append(key)
                assert got == key * 10
            else:
                misses += 1
                assert got is None and memo.get(key, "none") == "none"
                misses += 1
        assert len(memo) == len(model)
    assert (memo.hits, memo.misses) == (hits, misses)
    memo.clear()
    assert len(memo) == 0


def test_threads_putting_at_once_leave_at_most_its_size():
    memo = BoundedMemo(8)

    def work(t):
        for i in range(2000):
            memo.put((t, i), i)
            memo.get((t, i - 1))

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(memo) == 8


def test_a_memo_that_keeps_nothing_is_refused():
    with pytest.raises(ValueError):
        BoundedMemo(0)
