"""mgdispatch.errors: the one way a message lists many names."""
from mgdispatch.errors import listed


def test_listed_names_the_first_n_and_counts_the_rest():
    # 12 items, 10 shown: "and 2 more" (12 - 10); the separator is the caller's
    assert listed(range(12)) == "0, 1, 2, 3, 4, 5, 6, 7, 8, 9 and 2 more"
    assert listed(["a", "b", "c"], 2, sep="; ") == "a; b and 1 more"


def test_listed_says_nothing_more_when_all_fit():
    assert listed(["a", "b"], 2) == "a, b"
    assert listed([], 3) == ""
    assert listed(iter(["x"])) == "x"  # an iterator is read once
