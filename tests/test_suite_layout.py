"""The suite itself: pytest imports test modules by their file name (no packages under
``tests/``), so two modules of one name make it refuse to collect the second."""

from collections import Counter
from pathlib import Path


def test_no_two_test_modules_share_a_file_name():
    names = Counter(p.name for p in Path(__file__).parent.rglob("test_*.py"))
    assert [n for n, count in names.items() if count > 1] == []
