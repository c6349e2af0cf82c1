"""Fake ``machine`` and ``rp2`` modules for running the firmware's pulse output under the
WebAssembly MicroPython (also runs under CPython).

A cycle-exact interpreter of the PIO instructions the firmware uses, on a chip clock
that only the caller moves (``advance_to``, in system-clock cycles since boot), with
the level history of every pin as ``(cycle, level)``. ``install()`` makes ``import
machine`` and ``import rp2`` load this module.
"""

import sys

CLOCK_HZ = 125000000
MASK = 0xFFFFFFFF
FIFO_DEPTH = 4
PIO_BASES = (0x50200000, 0x50300000)
SM0_EXECCTRL = 0x0CC
SM_STRIDE = 0x18


class _Chip:
    """Chip time [cycles], pins ``id -> [function, level, [(cycle, level), ...]]``, state machines."""

    def __init__(self):
        self.cycle = 0
        self.pins = {}
        self.machines = {}

    def pin(self, pin_id):
        if pin_id not in self.pins:
            self.pins[pin_id] = ["sio", 0, [(0, 0)]]
        return self.pins[pin_id]

    def drive(self, pin_id, level, cycle, function):
        pin = self.pin(pin_id)
        if pin[0] == function and pin[1] != level:
            pin[1] = level
            pin[2].append((cycle, level))

    def sync(self):
        for core in self.machines.values():
            core.advance_to(self.cycle)


chip = _Chip()


def install():
    """Serve ``import machine`` and ``import rp2`` from this module."""
    module = sys.modules[__name__]
    sys.modules["machine"] = module
    sys.modules["rp2"] = module


def reset():
    """A fresh chip at cycle 0: pins low, no state machines."""
    global chip
    chip = _Chip()


def advance_to(cycle):
    """Move the chip's time forward to ``cycle`` [cycles since boot]."""
    chip.cycle = cycle
    chip.sync()


def edges(pin_id):
    """Level changes of GPIO ``pin_id`` up to now as ``(cycle, level)``, oldest first."""
    chip.sync()
    return list(chip.pin(pin_id)[2])


class Clock:
    """MicroPython tick functions on the chip's clock."""

    def ticks_ms(self):
        return chip.cycle * 1000 // CLOCK_HZ

    def ticks_us(self):
        return chip.cycle * 1000000 // CLOCK_HZ

    def ticks_diff(self, a, b):
        return a - b


def freq():
    """System clock [Hz]."""
    return CLOCK_HZ


class Pin:
    """GPIO: constructing it in a mode takes the pin back from PIO."""

    IN = 0
    OUT = 1
    PULL_UP = 1

    def __init__(self, pin_id, mode=-1, pull=-1, value=None):
        self.id = pin_id
        if mode in (Pin.IN, Pin.OUT):
            chip.sync()
            pin = chip.pin(pin_id)
            pin[0] = "sio"
            chip.drive(pin_id, pin[1] if value is None else (1 if value else 0), chip.cycle, "sio")


class _Mem32:
    """``mem32[address]`` for the state machines' EXECCTRL STATUS_SEL/STATUS_N fields."""

    def _core(self, address):
        for pio in range(2):
            offset = address - PIO_BASES[pio] - SM0_EXECCTRL
            if 0 <= offset < 4 * SM_STRIDE and offset % SM_STRIDE == 0:
                return chip.machines[4 * pio + offset // SM_STRIDE]
        raise NotImplementedError("register 0x%08x is not simulated" % address)

    def __getitem__(self, address):
        core = self._core(address)
        return core.status_sel << 4 | core.status_n

    def __setitem__(self, address, value):
        core = self._core(address)
        core.status_sel = (value >> 4) & 1
        core.status_n = value & 0xF


mem32 = _Mem32()


class PIO:
    OUT_LOW = 0
    OUT_HIGH = 1


class _Instruction:
    def __init__(self, op, args):
        self.op = op
        self.args = args
        self.side_value = None
        self.delay = 0

    def side(self, value):
        self.side_value = value
        return self

    def __getitem__(self, delay):
        self.delay = delay
        return self


class _Program:
    def __init__(self, sideset_init):
        self.sideset_init = sideset_init
        self.instructions = []
        self.labels = {}

    def names(self, collect):
        def emitter(op):
            def emit(*args):
                instruction = _Instruction(op, args)
                if collect:
                    self.instructions.append(instruction)
                return instruction
            return emit

        names = {}
        for name in ("x", "y", "osr", "isr", "null", "status", "x_dec", "y_dec", "not_x", "not_y",
                     "block", "noblock"):
            names[name] = name
        for op in ("nop", "jmp", "push", "pull", "mov"):
            names[op] = emitter(op)
        names["label"] = lambda name: self.labels.__setitem__(name, len(self.instructions))
        return names


def asm_pio(sideset_init=()):
    """Decorator like ``rp2.asm_pio``: runs the function once to collect its instructions."""
    def assemble(function):
        program = _Program(sideset_init)
        names = program.names(True)
        scope = function.__globals__
        saved = {}
        for name in names:
            if name in scope:
                saved[name] = scope[name]
        scope.update(names)
        function()
        for name in names:
            scope.pop(name)
        scope.update(saved)
        return program
    return assemble


class _Core:
    """Registers, FIFOs and interpreter of one state machine."""

    def __init__(self, program, sideset_base):
        self.program = program
        self.sideset_base = sideset_base
        self.tx = []
        self.rx = []
        self.x = self.y = self.isr = self.osr = 0
        self.pc = 0
        self.status_sel = 0
        self.status_n = 0
        self.running = False
        self.origin = 0
        self.cycle = 0

    def read(self, source):
        if source == "null":
            return 0
        if source == "status":
            level = len(self.rx) if self.status_sel else len(self.tx)
            return MASK if level < self.status_n else 0
        return getattr(self, source)

    def side(self, instruction, cycle):
        if instruction.side_value is None:
            return
        for bit in range(len(self.program.sideset_init)):
            chip.drive(self.sideset_base + bit, (instruction.side_value >> bit) & 1, cycle, "pio")

    def execute(self, instruction, budget):
        """Run ``instruction`` once: (cycles used, stalled); updates ``pc`` unless stalled."""
        op, args = instruction.op, instruction.args
        next_pc = self.pc + 1 if self.pc + 1 < len(self.program.instructions) else 0
        if op == "pull":
            if self.tx:
                self.osr = self.tx.pop(0)
            elif args[0] == "noblock":
                self.osr = self.x
            else:
                return 0, True
        elif op == "push":
            if len(self.rx) < FIFO_DEPTH:
                self.rx.append(self.isr)
            elif args[0] != "noblock":
                return 0, True
            self.isr = 0
        elif op == "mov":
            setattr(self, args[0], self.read(args[1]))
        elif op == "jmp":
            condition, label = (None, args[0]) if len(args) == 1 else args
            target = self.program.labels[label]
            if target == self.pc and instruction.delay == 0 and budget:
                if condition is None:
                    return budget, False
                if condition in ("x_dec", "y_dec"):
                    register = condition[0]
                    steps = min(getattr(self, register) + 1, budget)
                    if steps == getattr(self, register) + 1:
                        self.pc = next_pc
                    setattr(self, register, (getattr(self, register) - steps) & MASK)
                    return steps, False
            if condition is None:
                taken = True
            elif condition == "not_x":
                taken = self.x == 0
            elif condition == "not_y":
                taken = self.y == 0
            else:
                register = condition[0]
                taken = getattr(self, register) != 0
                setattr(self, register, (getattr(self, register) - 1) & MASK)
            if taken:
                next_pc = target
        elif op != "nop":
            raise NotImplementedError("PIO instruction %s is not simulated" % op)
        self.pc = next_pc
        return 1 + instruction.delay, False

    def advance_to(self, cycle):
        if not self.running:
            return
        target = cycle - self.origin
        while self.cycle < target:
            instruction = self.program.instructions[self.pc]
            self.side(instruction, self.origin + self.cycle)
            used, stalled = self.execute(instruction, target - self.cycle)
            if stalled:
                self.cycle = target
                return
            self.cycle += used


class StateMachine:
    """Like ``rp2.StateMachine(id, program, freq=..., sideset_base=Pin)``."""

    def __init__(self, sm_id, program, freq=-1, sideset_base=None):
        chip.sync()
        core = _Core(program, sideset_base.id)
        chip.machines[sm_id] = core
        self._core = core
        for bit in range(len(program.sideset_init)):
            chip.pin(core.sideset_base + bit)[0] = "pio"
            chip.drive(core.sideset_base + bit, program.sideset_init[bit], chip.cycle, "pio")

    def active(self, value):
        core = self._core
        core.advance_to(chip.cycle)
        if value and not core.running:
            core.origin, core.cycle, core.running = chip.cycle, 0, True
        elif not value:
            core.running = False

    def exec(self, text):
        core = self._core
        core.advance_to(chip.cycle)
        instruction = eval(text, core.program.names(False))
        core.side(instruction, chip.cycle)
        saved_pc = core.pc
        core.execute(instruction, 0)
        core.pc = saved_pc

    def put(self, word):
        """Queue ``word``; a full FIFO would block the firmware, so it raises here."""
        self._core.advance_to(chip.cycle)
        if len(self._core.tx) >= FIFO_DEPTH:
            raise RuntimeError("TX FIFO full: put would block the firmware")
        self._core.tx.append(word & MASK)

    def get(self):
        self._core.advance_to(chip.cycle)
        return self._core.rx.pop(0)

    def rx_fifo(self):
        self._core.advance_to(chip.cycle)
        return len(self._core.rx)

    def tx_fifo(self):
        self._core.advance_to(chip.cycle)
        return len(self._core.tx)
