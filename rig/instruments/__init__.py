"""Instrument drivers: our PWM board, the KA3005P supply and SCPI function generators.

Transport (``transport.SerialTransport`` over pyserial's ``serial_for_url``) is separate
from the instruments; settings are declared with ``properties.control``. Every PWM
source implements ``pwm_source.PwmSource``.
"""
