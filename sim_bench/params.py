"""Model parameters (paper Table 2) and the excitation (rectangle or RL coil current), in SI units."""

from __future__ import annotations

import json
import math
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field


class ModelParams(BaseModel):
    """Physical parameters of the capsule model, SI units throughout.

    Defaults are the identified prototype values of the paper's Table 2.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    m_magnet: float = Field(1.8e-3, gt=0, description="inner magnet mass Mm [kg]")
    m_capsule: float = Field(1.67e-3, gt=0, description="capsule mass Mc [kg]")
    mu: float = Field(0.2293, ge=0, description="Coulomb friction coefficient [-]")
    gap1: float = Field(1.6e-3, ge=0, description="gap G1 to the primary constraint [m]")
    gap2: float = Field(0.0, ge=0, description="gap G2 to the secondary constraint [m]")
    k: float = Field(62.0, gt=0, description="helical spring stiffness [N/m]")
    k1: float = Field(27.9e3, gt=0, description="primary constraint stiffness [N/m]")
    k2: float = Field(53.5e3, gt=0, description="secondary constraint stiffness [N/m]")
    c: float = Field(0.0156, ge=0, description="damping coefficient [N s/m]")
    g: float = Field(9.81, gt=0, description="gravitational acceleration [m/s^2]")

    @property
    def friction_force(self) -> float:
        """Static friction threshold Pf = mu (Mm + Mc) g [N]."""
        return self.mu * (self.m_magnet + self.m_capsule) * self.g

    @classmethod
    def from_dict(cls, data: dict) -> "ModelParams":
        """Build from a flat mapping of fields, or from a calibration file's mapping.

        A calibration file carries ``{"values": {name: {"value": v, ...}}}`` and perhaps
        ``{"identified": {"values": {...}}}``; every name that is a field here replaces the
        default, an identified value taking precedence over a calibrated one; the others
        are ignored.
        """
        if "values" in data and isinstance(data["values"], dict):
            sections = [data["values"], (data.get("identified") or {}).get("values") or {}]
            picked = {
                name: entry["value"]
                for section in sections
                for name, entry in section.items()
                if name in cls.model_fields and isinstance(entry, dict) and "value" in entry
            }
            return cls(**picked)
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> "ModelParams":
        """Read a parameter file or a calibration file (JSON)."""
        return cls.from_dict(json.loads(Path(path).read_text(encoding="utf-8")))

    def save(self, path: str | Path) -> None:
        """Write the parameters as JSON."""
        Path(path).write_text(self.model_dump_json(indent=2) + "\n", encoding="utf-8")


class Excitation(BaseModel):
    """Force on the magnet from a rectangular coil voltage of period T and duty D.

    ``time_constant`` = 0 (the paper's rectangle): Fe(t) = force while (t mod period) <
    duty * period, else 0.  ``time_constant`` tau = L/R > 0: Fe follows the coil
    current, rising as force + (Fe_on - force) exp(-(t - t_on) / tau) while the voltage
    is on and decaying as Fe_off exp(-(t - t_off) / tau) while it is off, Fe_on and
    Fe_off being its values at the switch instants.  ``force`` is then the asymptote
    P_d, the force of the settled current V/R (V/R times the pull per ampere), not the
    on-phase mean; the mean force over a period is duty * force either way.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    period: float = Field(gt=0, description="period T [s]")
    duty: float = Field(gt=0, lt=1, description="duty cycle D [-]")
    force: float = Field(ge=0, description="amplitude P_d [N] (the settled-current force when time_constant > 0)")
    time_constant: float = Field(0.0, ge=0, allow_inf_nan=False, description="coil time constant L/R [s]; 0: rectangle")

    @property
    def on_time(self) -> float:
        """Duration of the forcing-on phase D*T [s]."""
        return self.duty * self.period

    @property
    def periodic_forces(self) -> tuple[float, float]:
        """Excitation force [N] of the periodic coil current at phase 0 and at the switch-off D*T.

        The current of the square-wave drive in periodic steady state; (0, force) for the
        rectangle.
        """
        tau = self.time_constant
        if tau == 0.0:
            return 0.0, self.force
        on_end = self.force * math.expm1(-self.on_time / tau) / math.expm1(-self.period / tau)
        return on_end * math.exp(-(self.period - self.on_time) / tau), on_end
