"""The tracking benchmarks are found by the benchmark dispatcher."""

from sim_bench.benchmarks import available


def test_tracking_benchmarks_are_available():
    names = available()
    assert "tracking" in names and "tracking_methods" in names
    assert "decoding" in names["tracking"]
