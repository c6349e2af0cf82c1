"""Reply lines of laboratory balances, parsed into a :class:`BalanceReading` (mass in kg).

Three families are read:

- **Mettler Toledo MT-SICS** (level 0/1): a weight reply is ``S S <value> <unit>``
  (stable) or ``S D <value> <unit>`` (dynamic, to ``SI``); ``S I`` the command cannot be
  executed now (no stability reached, balance busy), ``S +`` overload, ``S -``
  underload; ``ES`` syntax error, ``ET`` transmission error, ``EL`` logical error.
- **Ohaus** print format (``IP``/``P``/``SP`` and continuous print): the weight right
  aligned, a space, the unit, and ``?`` after the unit while the reading is unstable,
  optionally followed by ``G``/``N`` (gross/net): ``"    25.3121 g   "`` stable,
  ``"    25.3121 g ? "`` unstable.
- **Sartorius** SBI print format, 16 characters (or 22 with a 6-character ID such as
  ``"N     "``): sign, the value, and the unit only once the reading is stable:
  ``"+    25.3121 g  "`` stable, ``"+    25.3121     "`` unstable; ``High``/``Low`` for
  overload/underload.

Every parser raises :class:`GarbledReply` (or the overload/underload errors) naming the
line it was given.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from rig.instruments.errors import CommandRejected, GarbledReply, InstrumentError

MASS_UNITS_KG = {"g": 1e-3, "mg": 1e-6, "kg": 1.0, "ug": 1e-9}
"""Unit text of a balance reply (lower case) -> kg per unit."""

MT_SICS_ERRORS = {
    "ES": "syntax error: the balance did not recognise the command",
    "ET": "transmission error: the balance received a garbled command (parity, framing)",
    "EL": "logical error: the command cannot be executed (wrong parameter or state)",
}
MT_SICS_STATUS = {
    "I": "command understood but not executable now (no stable weight within the balance's time, or busy)",
    "L": "command understood but a parameter is wrong",
}


class BalanceOverload(InstrumentError):
    """The load exceeds the balance's weighing range."""


class BalanceUnderload(InstrumentError):
    """The load is below the balance's weighing range (weighing pan missing?)."""


class BalanceNotStable(InstrumentError):
    """No stable weight came within the time allowed."""


@dataclass(frozen=True)
class BalanceReading:
    """One reading: ``mass_kg`` [kg], ``stable`` as the balance reports it, the ``raw`` line."""

    mass_kg: float
    stable: bool
    raw: str


def _mass(value: str, unit: str, line: str, where: str) -> float:
    factor = MASS_UNITS_KG.get(unit.lower())
    if factor is None:
        raise GarbledReply(f"{where}: unit {unit!r} in {line!r} is not a mass unit "
                           f"(allowed: {', '.join(MASS_UNITS_KG)})")
    try:
        return float(value.replace(" ", "")) * factor
    except ValueError:
        raise GarbledReply(f"{where}: weight {value!r} in {line!r} is not a number") from None


MT_SICS_WEIGHT = re.compile(r"(?P<command>S|SI)\s+(?P<status>[SD])\s+(?P<value>[-+]?\s*[\d.]+)\s+(?P<unit>\S+)\s*")


def check_mt_sics_status(line: str, command: str, where: str = "MT-SICS balance") -> None:
    """Raise the error an MT-SICS reply ``line`` to ``command`` stands for; return if it is none.

    ``ES``/``ET``/``EL`` and ``<cmd> I``/``<cmd> L`` raise :class:`CommandRejected`,
    ``<cmd> +``/``<cmd> -`` :class:`BalanceOverload`/:class:`BalanceUnderload`.
    """
    text = line.strip()
    if text in MT_SICS_ERRORS:
        raise CommandRejected(f"{where}: {command!r} answered {text!r}, {MT_SICS_ERRORS[text]}", code=text)
    parts = text.split()
    if len(parts) == 2 and parts[1] in MT_SICS_STATUS:
        raise CommandRejected(f"{where}: {command!r} answered {text!r}, {MT_SICS_STATUS[parts[1]]}", code=parts[1])
    if len(parts) == 2 and parts[1] == "+":
        raise BalanceOverload(f"{where}: {command!r} answered {text!r}: overload, the load exceeds the weighing range")
    if len(parts) == 2 and parts[1] == "-":
        raise BalanceUnderload(f"{where}: {command!r} answered {text!r}: underload, the load is below the weighing "
                               f"range (is the pan on?)")


def parse_mt_sics_weight(line: str, command: str = "S", where: str = "MT-SICS balance") -> BalanceReading:
    """The reading in an MT-SICS reply to ``S`` or ``SI`` (``S S 25.3121 g``, ``S D ...``)."""
    check_mt_sics_status(line, command, where)
    match = MT_SICS_WEIGHT.fullmatch(line)
    if match is None or match["command"] != "S":
        raise GarbledReply(f"{where}: reply {line!r} to {command!r} is not a weight (expected 'S S <value> <unit>' "
                           f"or 'S D <value> <unit>')")
    return BalanceReading(_mass(match["value"], match["unit"], line, where), match["status"] == "S", line)


OHAUS_LINE = re.compile(r"\s*(?P<value>[-+]?\s*[\d.]+)\s+(?P<unit>[a-zA-Z]+)\s*(?P<unstable>\?)?\s*(?P<mode>[GN])?\s*")


def parse_ohaus(line: str, where: str = "Ohaus balance") -> BalanceReading:
    """The reading in an Ohaus print line (``?`` after the unit marks an unstable reading)."""
    match = OHAUS_LINE.fullmatch(line)
    if match is None:
        raise GarbledReply(f"{where}: line {line!r} is not an Ohaus print line (expected '<value> <unit> [?] [G|N]')")
    return BalanceReading(_mass(match["value"], match["unit"], line, where), match["unstable"] is None, line)


SARTORIUS_LINE = re.compile(r"(?P<sign>[-+ ])\s*(?P<value>[\d.]+)\s*(?P<unit>[a-zA-Z]+)?\s*")
SARTORIUS_ID_CHARACTERS = 6


def parse_sartorius(line: str, where: str = "Sartorius balance") -> BalanceReading:
    """The reading in a Sartorius SBI print line, 16 characters or 22 with an ID prefix;
    a line without unit is unstable (its value read in g, the balance's usual unit);
    ``High``/``Low`` raise overload/underload."""
    body = line.rstrip("\r\n")
    if len(body) == 16 + SARTORIUS_ID_CHARACTERS:
        body = body[SARTORIUS_ID_CHARACTERS:]
    if body.strip() == "High":
        raise BalanceOverload(f"{where}: {line!r}: overload, the load exceeds the weighing range")
    if body.strip() == "Low":
        raise BalanceUnderload(f"{where}: {line!r}: underload, the load is below the weighing range")
    match = SARTORIUS_LINE.fullmatch(body)
    if match is None:
        raise GarbledReply(f"{where}: line {line!r} is not a Sartorius print line (expected '<sign><value> [<unit>]')")
    sign = -1.0 if match["sign"] == "-" else 1.0
    if match["unit"] is None:
        try:
            return BalanceReading(sign * float(match["value"]) * MASS_UNITS_KG["g"], False, line)
        except ValueError:
            raise GarbledReply(f"{where}: weight {match['value']!r} in {line!r} is not a number") from None
    return BalanceReading(sign * _mass(match["value"], match["unit"], line, where), True, line)
