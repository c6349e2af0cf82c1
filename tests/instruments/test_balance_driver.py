"""Balance drivers against the simulated balance over a pty, and the print-format parsers."""

import time

import pytest

from rig.instruments.balance import MtSicsBalance, open_balance
from rig.instruments.balance_formats import (BalanceNotStable, BalanceOverload, BalanceUnderload, parse_mt_sics_weight,
                                             parse_ohaus, parse_sartorius)
from rig.instruments.errors import CommandRejected, GarbledReply, PortError
from sim_bench.devices.balance import SimulatedBalance

TARE_G = 25.31


class Pan:
    """A load that steps when told: force [N] on the pan from ``t_s`` on."""

    def __init__(self):
        self.force_N = 0.0

    def __call__(self, t_s: float) -> float:
        return self.force_N


@pytest.fixture
def pan():
    return Pan()


@pytest.fixture
def balance_sim(pan):
    with SimulatedBalance(pan, settling_s=0.03, seed=3) as sim:
        yield sim


def test_identity_stable_and_dynamic_readings_and_zero(balance_sim, pan):
    with MtSicsBalance(balance_sim.path) as balance:
        assert balance.identity == "B123456789"
        assert balance.stable_weight().mass_kg == pytest.approx(TARE_G * 1e-3, abs=0.3e-6)
        pan.force_N = -0.1  # the coil lifts the magnet by about 10.19 g
        moving = balance.weight()
        assert not moving.stable and moving.raw.startswith("S D")
        settled = balance.stable_weight(timeout_s=5.0)
        assert settled.stable and settled.mass_kg == pytest.approx(TARE_G * 1e-3 - 0.1 / 9.81, abs=0.3e-6)
        balance.zero()
        assert balance.stable_weight().mass_kg == pytest.approx(0.0, abs=0.3e-6)


@pytest.mark.parametrize("reply, meaning", [("ES", "syntax error"), ("ET", "transmission error"),
                                            ("EL", "logical error")])
def test_mt_sics_error_replies_raise_naming_the_reply_and_its_meaning(balance_sim, reply, meaning):
    with MtSicsBalance(balance_sim.path) as balance:
        balance_sim.faults.replies = [reply]
        with pytest.raises(CommandRejected, match=rf"'SI' answered '{reply}', {meaning}") as info:
            balance.weight()
        assert info.value.code == reply
        assert balance.weight().stable  # the next exchange is aligned again


@pytest.mark.parametrize("reply, error, text", [("S +", BalanceOverload, "overload"),
                                                ("S -", BalanceUnderload, "underload"),
                                                ("S I", BalanceNotStable, "'S I'")])
def test_overload_underload_and_not_executable(balance_sim, reply, error, text):
    with MtSicsBalance(balance_sim.path) as balance:
        balance_sim.faults.replies = [reply]
        with pytest.raises(error, match=text):
            balance.stable_weight(timeout_s=2.0)


def test_a_balance_that_never_settles_times_out_naming_the_reading_then_answers_again(balance_sim):
    with MtSicsBalance(balance_sim.path) as balance:
        balance_sim.faults.never_settle = True
        started = time.monotonic()
        with pytest.raises(BalanceNotStable, match=r"no stable weight within 0.4 s \(it shows 25\.3\d* g, dynamic"):
            balance.stable_weight(timeout_s=0.4)
        assert time.monotonic() - started < 5.0
        balance_sim.faults.never_settle = False
        assert balance.stable_weight(timeout_s=2.0).stable


def test_the_balance_giving_up_itself_is_not_stable_either(pan):
    with SimulatedBalance(pan, give_up_s=0.2) as sim, MtSicsBalance(sim.path) as balance:
        sim.faults.never_settle = True
        with pytest.raises(BalanceNotStable, match=r"answered 'S I'.*dynamic"):
            balance.stable_weight(timeout_s=3.0)


def test_a_vanished_port_raises_port_error_naming_the_port(balance_sim):
    with MtSicsBalance(balance_sim.path) as balance:
        balance_sim.faults.vanish_after_replies = 1
        assert balance.weight().stable
        with pytest.raises(PortError, match=balance_sim.path):
            balance.weight()


@pytest.mark.parametrize("protocol", ["ohaus", "sartorius"])
def test_print_format_balances_over_a_pty(pan, protocol):
    with SimulatedBalance(pan, protocol=protocol, settling_s=0.03) as sim:
        with open_balance(sim.path, protocol) as balance:
            pan.force_N = 0.05
            assert balance.stable_weight(timeout_s=5.0).mass_kg == pytest.approx(TARE_G * 1e-3 + 0.05 / 9.81, abs=3e-7)
            sim.faults.never_settle = True
            with pytest.raises(BalanceNotStable, match="unstable"):
                balance.stable_weight(timeout_s=0.3)


@pytest.mark.parametrize("line, grams, stable", [
    ("    25.3121 g   N", 25.3121, True), ("    25.3121 g ? N", 25.3121, False), ("  -0.0150 g", -0.015, True),
    ("   0.253121 kg ?", 253.121, False),
])
def test_ohaus_lines(line, grams, stable):
    reading = parse_ohaus(line)
    assert reading.mass_kg == pytest.approx(grams * 1e-3) and reading.stable is stable


@pytest.mark.parametrize("line, grams, stable", [
    ("+    25.3121 g  ", 25.3121, True), ("+    25.3121    ", 25.3121, False), ("-     0.0150 g  ", -0.015, True),
    ("N     +    25.3121 g  ", 25.3121, True), ("+  25312.1 mg ", 25.3121, True),
])
def test_sartorius_lines(line, grams, stable):
    reading = parse_sartorius(line)
    assert reading.mass_kg == pytest.approx(grams * 1e-3) and reading.stable is stable


def test_sartorius_high_and_low_and_garbled_lines_name_what_came():
    with pytest.raises(BalanceOverload):
        parse_sartorius("    High        ")
    with pytest.raises(BalanceUnderload):
        parse_sartorius("    Low         ")
    with pytest.raises(GarbledReply, match=r"'\*\*\*'"):
        parse_sartorius("***")
    with pytest.raises(GarbledReply, match=r"unit 'lb' in '  1.5 lb' is not a mass unit"):
        parse_ohaus("  1.5 lb")
    with pytest.raises(GarbledReply, match=r"reply 'S X 1 g' to 'S' is not a weight"):
        parse_mt_sics_weight("S X 1 g")
