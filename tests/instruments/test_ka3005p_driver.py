"""Ka3005pSupply against the simulated KA3005P over a pty."""

import time

import pytest

from rig.instruments.errors import GarbledReply, PortError, ReadbackMismatch, ReplyTimeout, SettingOutOfRange
from rig.instruments.ka3005p import Ka3005pSupply
from rig.ports.rig import retried
from sim_bench.devices.ka3005p import SimulatedKa3005p


@pytest.fixture
def supply_sim():
    with SimulatedKa3005p(load_ohm=10.0) as sim:
        yield sim


def test_every_command_round_trips_and_the_history_records_it(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        assert supply.identity.startswith("KORAD KA3005P")
        supply.set_voltage(12.34)
        supply.set_current_limit(2.0)
        assert (supply.voltage_setpoint, supply.current_limit) == (12.34, 2.0)
        supply.output_on()
        status = supply.status()
        assert status.output_on and status.constant_voltage
        assert supply.measure() == (12.34, 1.234)
        t_on = time.monotonic()
        supply.set_current_limit(0.5)
        assert not supply.status().constant_voltage
        assert supply.measure() == (5.0, 0.5)
    states = [(s.voltage_set_V, s.current_limit_A, s.output_on) for s in supply_sim.history()]
    assert states == [(0.0, 0.0, False), (12.34, 0.0, False), (12.34, 2.0, False), (12.34, 2.0, True),
                      (12.34, 0.5, True), (12.34, 0.5, False)]
    assert supply_sim.output_voltage_at(t_on) == 12.34
    assert supply_sim.output_voltage_at(time.monotonic()) == 0.0
    assert supply_sim.ignored() == []


def test_the_extra_byte_after_iset_is_discarded_and_replies_stay_aligned(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        supply.set_current_limit(1.5)
        assert supply.current_limit == 1.5
        assert supply.voltage_setpoint == 0.0


def test_commands_sent_too_close_together_merge_and_are_ignored(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        supply.transport.min_gap_s = 0.0
        supply.write("VSET1:05.00")
        supply.write("OUT1")
        supply.transport.min_gap_s = 0.05
        assert supply.voltage_setpoint == 0.0
        assert not supply.status().output_on
    assert supply_sim.ignored()[0][1] == b"VSET1:05.00OUT1"


def test_readback_mismatch_is_detected_and_switches_the_output_off(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        supply.set_voltage(5.0)
        supply.output_on()
        supply_sim.faults.voltage_readback_offset_V = 0.5
        with pytest.raises(ReadbackMismatch, match=r"voltage_setpoint set to 6.0 V but reads back 6.5 V"):
            supply.set_voltage(6.0)
        assert not supply_sim.state.output_on


def test_out_of_range_setting_names_the_field(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        with pytest.raises(SettingOutOfRange, match=r"voltage_setpoint=31.0 .*0.0..30.0 V"):
            supply.set_voltage(31.0)


def test_a_garbled_readback_raises_and_leaves_the_output_to_the_callers_retry(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        supply.set_voltage(5.0)
        supply.set_current_limit(1.0)
        supply.output_on()
        supply_sim.faults.garble_replies = 1
        with pytest.raises(GarbledReply, match="VOUT1"):
            supply.measure()
        assert supply_sim.state.output_on
        supply_sim.faults.garble_replies = 1
        assert retried(supply.measure)[0] == pytest.approx(5.0)
        assert supply_sim.state.output_on


@pytest.mark.parametrize("fault", ["garble_replies", "drop_replies"])
def test_a_setting_whose_read_back_is_lost_once_is_read_again_and_kept(supply_sim, fault, caplog):
    with Ka3005pSupply(supply_sim.path, timeout_s=0.2) as supply:
        supply.set_voltage(5.0)
        supply.output_on()
        setattr(supply_sim.faults, fault, 1)
        with caplog.at_level("WARNING", logger="rig.instruments.properties"):
            supply.set_voltage(6.0)
        assert supply_sim.state.output_on and supply_sim.state.voltage_set_V == pytest.approx(6.0)
        assert "read-back of voltage_setpoint was lost" in caplog.text


def test_a_garbled_reply_to_a_setting_twice_switches_the_output_off(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        supply.set_voltage(5.0)
        supply.output_on()
        supply_sim.faults.garble_replies = 2
        with pytest.raises(GarbledReply, match="VSET1"):
            supply.set_voltage(6.0)
        assert not supply_sim.state.output_on


def test_missing_replies_time_out_and_switch_the_output_off(supply_sim):
    with Ka3005pSupply(supply_sim.path, timeout_s=0.2) as supply:
        supply.set_voltage(5.0)
        supply.output_on()
        supply_sim.faults.drop_replies = 2
        with pytest.raises(ReplyTimeout, match=r"got 0 of 5 bytes"):
            supply.set_voltage(6.0)
        assert not supply_sim.state.output_on


def test_missing_port_is_a_port_error():
    with pytest.raises(PortError):
        Ka3005pSupply("/dev/does-not-exist-supply")


def test_connect_that_fails_still_switches_off_an_output_left_on(supply_sim):
    abandoned = Ka3005pSupply(supply_sim.path)
    abandoned.set_voltage(5.0)
    abandoned.output_on()
    abandoned.transport.close()
    supply_sim.faults.drop_replies = 1
    with pytest.raises(ReplyTimeout):
        Ka3005pSupply(supply_sim.path, timeout_s=0.2)
    assert not supply_sim.state.output_on


def test_a_reply_later_than_the_timeout_is_never_taken_for_a_later_query(supply_sim):
    with Ka3005pSupply(supply_sim.path, timeout_s=0.2) as supply:
        supply.set_voltage(12.0)
        supply.set_current_limit(1.0)
        supply_sim.faults.stalls, supply_sim.faults.stall_s = 1, 0.3
        with pytest.raises(ReplyTimeout):
            supply.voltage_setpoint
        assert supply.voltage == 0.0
        assert (supply.voltage_setpoint, supply.current_limit) == (12.0, 1.0)
        supply.output_on()
        supply_sim.faults.stalls = 1
        assert retried(supply.measure) == supply.measure()
        assert supply_sim.state.output_on
        supply_sim.faults.stalls = 1
        assert retried(lambda: supply.voltage_setpoint) == 12.0
        assert supply.status().output_on


def test_a_starved_supply_executes_well_spaced_commands_and_ignores_what_it_cannot_split(supply_sim):
    with Ka3005pSupply(supply_sim.path) as supply:
        supply_sim.faults.stalls, supply_sim.faults.stall_s = 1, 0.3
        supply.write("VSET1:05.00")
        supply.write("OUT1")
        assert supply.voltage_setpoint == 5.0
        assert supply.status().output_on
        assert supply_sim.ignored() == []
        supply_sim.faults.stalls = 1
        supply.write("VSET1:07.00")
        supply.write("VSET1:7.5.0")
        time.sleep(0.5)
        assert supply.voltage_setpoint == 5.0
    assert [command for _, command in supply_sim.ignored()] == [b"VSET1:07.00VSET1:7.5.0"]
    assert [(s.voltage_set_V, s.output_on) for s in supply_sim.history()][1:3] == [(5.0, False), (5.0, True)]
