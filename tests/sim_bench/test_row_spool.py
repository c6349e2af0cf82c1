"""The spool of a long run's rows: everything appended reads back in order, whether it
stayed in memory or went to the file, and memory holds no more than its bound."""

import numpy as np
import pytest

from sim_bench.row_spool import RowSpool


def test_rows_read_back_in_order_across_the_file_and_memory():
    spool = RowSpool(3, in_memory=8)
    expected = np.arange(3 * 50, dtype=float).reshape(-1, 3)
    for chunk in np.array_split(expected, [1, 4, 13, 14, 30, 31]):
        spool.extend(chunk)
    assert len(spool) == 50 and spool._used <= 8
    np.testing.assert_array_equal(spool.rows(), expected)
    spool.extend(np.array([[1.0, 2.0, 3.0]]))
    np.testing.assert_array_equal(spool.rows()[-2:], [expected[-1], [1.0, 2.0, 3.0]])


def test_a_cleared_spool_is_empty_and_fills_again():
    spool = RowSpool(2, in_memory=4)
    spool.extend(np.ones((10, 2)))
    spool.clear()
    assert len(spool) == 0 and spool.rows().shape == (0, 2)
    spool.extend(np.full((5, 2), 7.0))
    np.testing.assert_array_equal(spool.rows(), np.full((5, 2), 7.0))


def test_a_spool_needs_room_for_two_rows():
    with pytest.raises(ValueError, match="in_memory=1"):
        RowSpool(4, in_memory=1)
