"""Quantisation of period and duty onto PIO clock cycles."""

import random

import pytest

from firmware.timing import plan_drive

CLOCK_HZ = 125_000_000


@pytest.mark.parametrize("field, args", [
    ("period_us", (4999.9, 0.5, 1)), ("period_us", (200000.1, 0.5, 1)),
    ("duty", (35000, 0.049, 1)), ("duty", (35000, 0.951, 1)), ("cycles", (35000, 0.5, -1)),
])
def test_out_of_range_requests_are_refused_naming_the_field(field, args):
    with pytest.raises(ValueError, match=field):
        plan_drive(*args, CLOCK_HZ)


def test_plan_is_whole_cycles_and_reports_what_it_will_produce():
    plan = plan_drive(35000.0, 0.8, 100, CLOCK_HZ)
    assert (plan.period_cycles, plan.high_cycles) == (4_375_000, 3_500_000)
    assert plan.period_us == 35000.0 and plan.duty == 0.8
    assert plan.program_words() == (99, 3_500_000 - 2, 875_000 - 11)


def test_until_stopped_counts_the_full_32_bit_range():
    assert plan_drive(35000.0, 0.8, 0, CLOCK_HZ).program_words()[0] == 0xFFFFFFFF


def test_achievable_period_error_over_20_to_80_ms_is_below_one_microsecond(record_property, capsys):
    rng = random.Random(1)
    requests = [20000 + 60000 * rng.random() for _ in range(20000)]
    requests += [20000 + 0.001 * k for k in range(2000)] + [80000.0, 26839.0, 35000.0]
    worst_period_us = max(abs(plan_drive(p, 0.8, 1, CLOCK_HZ).period_us - p) for p in requests)
    worst_duty = max(abs(plan_drive(p, d, 1, CLOCK_HZ).duty - d)
                     for p, d in zip(requests, (rng.uniform(0.05, 0.95) for _ in requests)))
    record_property("worst_period_error_us", worst_period_us)
    with capsys.disabled():
        print(f"\nachievable period error 20-80 ms: worst {worst_period_us * 1e3:.3f} ns "
              f"({len(requests)} periods); worst duty error {worst_duty:.2e}")
    assert worst_period_us <= 1.0
    assert worst_period_us <= 0.5e6 / CLOCK_HZ + 1e-9
