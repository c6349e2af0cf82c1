"""Copied to the board as ``/main.py``: serve the PWM protocol on USB serial from boot."""

from firmware.main import boot

boot()
