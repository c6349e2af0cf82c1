"""Assembler and cycle-exact interpreter for RP2040 PIO programs written with ``rp2.asm_pio``.

The interpreter is lazy: a running state machine is advanced to the chip time at which
anything observes it (FIFO access, ``active``, ``exec``, reading the pin history).
A ``jmp(x_dec, label)`` onto itself, and an unconditional ``jmp`` onto itself (an idle
loop), are executed in one step, so a loop of millions of cycles costs one operation
and edges still fall on exact cycles. ``mov(x, status)`` reads the FIFO-level
comparison that EXECCTRL's STATUS_SEL/STATUS_N select (``machine.mem32``).
"""

from __future__ import annotations

from collections import deque

from sim_bench.devices.fake_hw.chip import Chip

MASK = 0xFFFFFFFF
FIFO_DEPTH = 4

OPERANDS = ("x", "y", "osr", "isr", "null", "pins", "pc", "status", "exec")
CONDITIONS = ("x_dec", "y_dec", "not_x", "not_y", "x_not_y", "pin", "not_osre")
FLAGS = ("block", "noblock", "iffull", "ifempty")


class Instruction:
    """One PIO instruction: operation, operands, side-set value and delay."""

    def __init__(self, op: str, *args):
        self.op = op
        self.args = args
        self.side_value: int | None = None
        self.delay = 0

    def side(self, value: int) -> "Instruction":
        self.side_value = value
        return self

    def __getitem__(self, delay: int) -> "Instruction":
        self.delay = delay
        return self

    def __repr__(self) -> str:
        return f"{self.op}{self.args} side={self.side_value} [{self.delay}]"


class Program:
    """An assembled program: instructions, labels, wrap points, side-set pin count."""

    def __init__(self, sideset_init: tuple = (), out_init=None, set_init=None):
        self.sideset_count = len(sideset_init) if isinstance(sideset_init, tuple) else 1
        self.sideset_init = sideset_init if isinstance(sideset_init, tuple) else (sideset_init,)
        self.instructions: list[Instruction] = []
        self.labels: dict[str, int] = {}
        self.wrap_target = 0
        self.wrap_end: int | None = None

    def namespace(self, collect: bool = True) -> dict:
        """Names visible inside an ``asm_pio`` function (or an ``exec`` string)."""
        def emitter(op):
            def emit(*args):
                instruction = Instruction(op, *args)
                if collect:
                    self.instructions.append(instruction)
                return instruction
            return emit

        names = {name: name for name in OPERANDS + CONDITIONS + FLAGS}
        for op in ("nop", "jmp", "wait", "in_", "out", "push", "pull", "mov", "irq", "set"):
            names[op] = emitter(op)
        names["label"] = lambda name: self.labels.__setitem__(name, len(self.instructions))
        names["wrap_target"] = lambda: setattr(self, "wrap_target", len(self.instructions))
        names["wrap"] = lambda: setattr(self, "wrap_end", len(self.instructions) - 1)
        return names

    def last(self) -> int:
        return len(self.instructions) - 1 if self.wrap_end is None else self.wrap_end


def asm_pio(sideset_init=(), out_init=None, set_init=None, **_options):
    """Decorator like ``rp2.asm_pio``: runs the function once to assemble it.

    Refuses a delay longer than the instruction word leaves room for beside the
    side-set bits (31 >> side-set bits, one more bit when side-set is optional), as
    the MicroPython assembler does.
    """
    def assemble(function):
        program = Program(sideset_init, out_init, set_init)
        names = program.namespace()
        scope = function.__globals__
        saved = {name: scope[name] for name in names if name in scope}
        scope.update(names)
        try:
            function()
        finally:
            for name in names:
                scope.pop(name, None)
            scope.update(saved)
        _check_delays(program)
        return program
    return assemble


def _check_delays(program: Program) -> None:
    bits = program.sideset_count
    if bits and any(instruction.side_value is None for instruction in program.instructions):
        bits += 1
    delay_max = 31 >> bits
    for index, instruction in enumerate(program.instructions):
        if instruction.delay > delay_max:
            raise ValueError(f"instruction {index} ({instruction!r}): delay {instruction.delay} too large, "
                             f"at most {delay_max} beside {bits} side-set bits")


class StateMachineCore:
    """Registers, FIFOs and the interpreter of one state machine on a ``Chip``."""

    def __init__(self, chip: Chip, program: Program, freq: int, sideset_base: int | None):
        self.chip = chip
        self.program = program
        self.freq = freq
        self.sideset_base = sideset_base
        self.tx: deque[int] = deque()
        self.rx: deque[int] = deque()
        self.x = self.y = self.isr = self.osr = 0
        self.pc = 0
        self.status_sel = 0
        self.status_n = 0
        self.running = False
        self.origin_s = 0.0
        self.cycle = 0

    def _time(self, cycle: int) -> float:
        return self.origin_s + cycle / self.freq

    def activate(self, on: bool, now_s: float) -> None:
        self.advance_to(now_s)
        if on and not self.running:
            self.origin_s, self.cycle, self.running = now_s, 0, True
        elif not on:
            self.running = False

    def halt(self) -> None:
        self.running = False

    def restart(self) -> None:
        self.pc, self.x, self.y, self.isr, self.osr = 0, 0, 0, 0, 0

    def _side(self, instruction: Instruction, cycle: int, t_s: float | None = None) -> None:
        if instruction.side_value is None or self.sideset_base is None:
            return
        at = self._time(cycle) if t_s is None else t_s
        for bit in range(self.program.sideset_count):
            level = (instruction.side_value >> bit) & 1
            self.chip.drive(self.sideset_base + bit, level, at, "pio")

    def _read(self, source: str) -> int:
        if source == "null":
            return 0
        if source == "pins":
            return 0
        if source == "status":
            level = len(self.rx) if self.status_sel else len(self.tx)
            return MASK if level < self.status_n else 0
        return getattr(self, source)

    def _condition(self, condition: str | None) -> bool:
        if condition is None:
            return True
        if condition == "x_dec":
            taken, self.x = self.x != 0, (self.x - 1) & MASK
            return taken
        if condition == "y_dec":
            taken, self.y = self.y != 0, (self.y - 1) & MASK
            return taken
        if condition == "not_x":
            return self.x == 0
        if condition == "not_y":
            return self.y == 0
        if condition == "x_not_y":
            return self.x != self.y
        if condition == "not_osre":
            return False
        raise NotImplementedError(f"jmp condition {condition!r} is not simulated")

    def execute(self, instruction: Instruction, budget: int | None = None) -> tuple[int, bool]:
        """Run ``instruction`` once: (cycles used, stalled). Updates ``pc`` unless stalled."""
        op, args = instruction.op, instruction.args
        next_pc = self.pc + 1 if self.pc < self.program.last() else self.program.wrap_target
        if op == "pull":
            if self.tx:
                self.osr = self.tx.popleft()
            elif args and args[0] == "noblock":
                self.osr = self.x
            else:
                return 0, True
        elif op == "push":
            if len(self.rx) < FIFO_DEPTH:
                self.rx.append(self.isr)
            elif not args or args[0] != "noblock":
                return 0, True
            self.isr = 0
        elif op == "mov":
            destination, source = args
            setattr(self, destination, self._read(source))
        elif op == "set":
            destination, value = args
            if destination in ("x", "y"):
                setattr(self, destination, value & 0x1F)
        elif op == "jmp":
            condition, label = (None, args[0]) if len(args) == 1 else args
            target = self.program.labels[label]
            if target == self.pc and condition is None and instruction.delay == 0 and budget:
                return budget, False
            if target == self.pc and condition in ("x_dec", "y_dec") and instruction.delay == 0 and budget:
                register = condition[0]
                remaining = getattr(self, register) + 1
                steps = min(remaining, budget)
                setattr(self, register, (getattr(self, register) - steps) & MASK)
                if steps == remaining:
                    self.pc = next_pc
                return steps, False
            if self._condition(condition):
                next_pc = target
        elif op != "nop":
            raise NotImplementedError(f"PIO instruction {op!r} is not simulated")
        self.pc = next_pc
        return 1 + instruction.delay, False

    def advance_to(self, t_s: float) -> None:
        """Execute every cycle up to chip time ``t_s`` (to the nearest cycle)."""
        if not self.running:
            return
        target = round((t_s - self.origin_s) * self.freq)
        while self.cycle < target:
            instruction = self.program.instructions[self.pc]
            self._side(instruction, self.cycle)
            used, stalled = self.execute(instruction, budget=target - self.cycle)
            if stalled:
                self.cycle = target
                return
            self.cycle += used

    def exec_now(self, text: str) -> None:
        """``sm.exec(text)``: assemble and execute one instruction immediately."""
        now = self.chip.now()
        self.advance_to(now)
        instruction = eval(text, {}, self.program.namespace(collect=False))
        self._side(instruction, self.cycle, now)
        saved_pc = self.pc
        self.execute(instruction)
        if instruction.op != "jmp":
            self.pc = saved_pc
