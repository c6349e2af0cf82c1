"""MicroPython firmware of the RP2040 PWM board (importable from CPython for the twin)."""
