"""The fake RP2040's PIO features behind the firmware's retune: ``mov(x, status)`` set by
EXECCTRL through ``machine.mem32``, the assembler's delay bound, the TX FIFO limit and
the idle loop, on a chip clock the test moves [cycles]."""
# ruff: noqa: F821 - the PIO instruction names are provided by rp2.asm_pio while it assembles

import pytest

from sim_bench.devices import fake_hw

fake_hw.install()

import machine  # noqa: E402
import rp2  # noqa: E402

CLOCK_HZ = fake_hw.SYSTEM_CLOCK_HZ
EXECCTRL_SM1 = 0x502000CC + 0x18


@rp2.asm_pio(sideset_init=rp2.PIO.OUT_LOW)
def report_status():
    label("loop")
    mov(isr, status).side(0)
    push(noblock).side(1)
    label("idle")
    jmp("idle").side(0)


@pytest.fixture
def clock():
    return {"cycle": 0}


@pytest.fixture
def chip(clock):
    chip = fake_hw.Chip(now=lambda: clock["cycle"] / CLOCK_HZ)
    with chip.activated():
        yield chip


def status_seen(clock, tx_words, status_n):
    sm = rp2.StateMachine(1, report_status, sideset_base=machine.Pin(5))
    machine.mem32[EXECCTRL_SM1] = machine.mem32[EXECCTRL_SM1] & ~0x1F | status_n
    for word in range(tx_words):
        sm.put(word)
    sm.active(1)
    clock["cycle"] = 10_000_000
    seen = sm.get()
    sm.active(0)
    return seen


@pytest.mark.parametrize("tx_words, status_n, expected", [
    (0, 0, 0), (0, 2, 0xFFFFFFFF), (1, 2, 0xFFFFFFFF), (2, 2, 0), (3, 2, 0)])
def test_mov_status_is_all_ones_while_the_tx_level_is_below_status_n(chip, clock, tx_words, status_n, expected):
    assert status_seen(clock, tx_words, status_n) == expected


def test_an_idle_loop_of_ten_million_cycles_keeps_its_side_set_and_its_place(chip, clock):
    sm = rp2.StateMachine(1, report_status, sideset_base=machine.Pin(5))
    sm.active(1)
    clock["cycle"] = 10_000_000
    assert chip.level(5) == 0 and [level for _, level in chip.trace(5)] == [0, 1, 0]
    assert chip.state_machines[1].pc == report_status.labels["idle"]


def test_mem32_names_the_registers_it_does_not_simulate(chip):
    with pytest.raises(NotImplementedError, match="0x40014000"):
        machine.mem32[0x40014000] = 1


def test_a_full_tx_fifo_raises_instead_of_blocking(chip):
    sm = rp2.StateMachine(1, report_status, sideset_base=machine.Pin(5))
    for word in range(4):
        sm.put(word)
    with pytest.raises(RuntimeError, match="TX FIFO full"):
        sm.put(4)


def test_a_delay_longer_than_the_side_set_leaves_room_for_is_refused():
    with pytest.raises(ValueError, match="delay 8 too large, at most 7 beside 2 side-set bits"):
        @rp2.asm_pio(sideset_init=(rp2.PIO.OUT_LOW, rp2.PIO.OUT_LOW))
        def too_long():
            nop().side(0)[8]
