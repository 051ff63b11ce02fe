"""capture.indexset: indices as sorted, merged ranges, each counted once."""

import pytest

from capture.indexset import IndexSet


@pytest.mark.parametrize(
    "adds, ranges",
    [
        ([1, 2, 3, 7], [[1, 3], [7, 7]]),
        ([5, 6, 1, 2, 4], [[1, 2], [4, 6]]),
        ([5, 1, 3, 2, 4], [[1, 5]]),
        ([3, 3, 1, 3, 1], [[1, 1], [3, 3]]),
    ],
)
def test_dropped_ranges_stay_sorted_merged_and_count_each_index_once(adds, ranges):
    r = IndexSet()
    for i in adds:
        r.add(i)
    assert r.ranges() == ranges and len(r) == len(set(adds))


def test_add_says_how_many_indices_were_new_and_takes_ranges():
    r = IndexSet()
    assert r.add(10, 19) == 10
    assert r.add(15) == 0
    assert r.add(18, 25) == 6
    assert r.add(3, 2) == 0  # an empty range
    assert r.ranges() == [[10, 25]] and len(r) == 16 and r
    r.clear()
    assert not r and r.ranges() == []
