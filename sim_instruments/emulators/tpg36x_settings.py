"""The TPG 36x's stored settings and identity mnemonics: what a set stores and a query (then ENQ) prints.

Each setting is one value, or one per gauge (`FIL,1,1`); a set checks every value before it stores any
and refuses an inadmissible one (the "inadmissible parameter" bit, NAK). The codes and ranges are the
TPG 26x's, taken for the 36x (docs/instruments/tpg36x.md#other-mnemonics-clients-send): `BAU` 0-2 (0 =
9600 baud; a stored code, the simulated line keeps its rate), `FIL` 0 fast / 1 medium / 2 slow, `CAL`
calibration factor (logarithmic gauges 0.100-9.990, linear 0.500-2.000), `FSR` full scale of a linear
gauge (codes 0-9, 0.01 mbar ... 50 bar), `LNG` 0-2, `DCD` display digits 2-3, `ETH` `mode,ip,mask,gateway`
(0 static, 1 DHCP).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from labq.sim_instruments.emulators.base import Refused

SYNTAX, INADMISSIBLE = 0b0001, 0b0010
LOG_GAUGES = frozenset({"TPR/PCR", "PKR", "IKR", "PBR", "IMR"})  # logarithmic: Pirani, cold and hot cathode
# FSR code -> full scale in Pa (TPG 26x p. 78: 0.01 mbar ... 1000 mbar, 2, 5, 10, 50 bar).
FULL_SCALE_PA = (1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 2e5, 5e5, 1e6, 5e6)
_QUAD = r"(?:\d{1,3}\.){3}\d{1,3}"
_ETH = re.compile(rf"[01](?:,{_QUAD},{_QUAD},{_QUAD})?")


@dataclass(frozen=True)
class Setting:
    """`check(text, gauge)` -> the value as the gauge prints it, or Refused; `default(gauge)` at power-up."""

    check: Callable[[str, str], str]
    default: Callable[[str], str]
    per_gauge: bool = True


def _code(*allowed: str) -> Callable[[str, str], str]:
    def check(text: str, _gauge: str) -> str:
        if text not in allowed:
            raise Refused(INADMISSIBLE)
        return text

    return check


def _calibration(text: str, gauge: str) -> str:
    try:
        factor = float(text)
    except ValueError:
        raise Refused(SYNTAX) from None
    low, high = (0.100, 9.990) if gauge in LOG_GAUGES else (0.500, 2.000)
    if not low <= factor <= high:
        raise Refused(INADMISSIBLE)
    return f"{factor:.3f}"


def _ethernet(text: str, _gauge: str) -> str:
    if not _ETH.fullmatch(text) or any(int(part) > 255 for part in re.findall(r"\d+", text[1:])):
        raise Refused(INADMISSIBLE)
    return text


def default_full_scale(gauge: str, high_pa: float) -> str:
    """The FSR code of the full scale a linear gauge of range `high_pa` (110 % of full scale) has."""
    wanted = high_pa / 1.1
    return str(min(range(len(FULL_SCALE_PA)), key=lambda i: abs(FULL_SCALE_PA[i] - wanted)))


def settings(full_scale_code: Callable[[str], str]) -> dict[str, Setting]:
    """The settings table; `full_scale_code(gauge)` is the FSR each gauge is configured with at power-up."""
    return {
        "BAU": Setting(_code("0", "1", "2"), lambda _g: "0", per_gauge=False),
        "FIL": Setting(_code("0", "1", "2"), lambda _g: "1"),
        "CAL": Setting(_calibration, lambda _g: "1.000"),
        "FSR": Setting(_code(*(str(i) for i in range(len(FULL_SCALE_PA)))), full_scale_code),
        "LNG": Setting(_code("0", "1", "2"), lambda _g: "0", per_gauge=False),
        "DCD": Setting(_code("2", "3"), lambda _g: "2", per_gauge=False),
        "ETH": Setting(_ethernet, lambda _g: "0,192.168.1.10,255.255.255.0,192.168.1.1", per_gauge=False),
    }


class SettingStore:
    """The values of the settings table, per gauge where the setting is per gauge."""

    def __init__(self, table: dict[str, Setting], gauges: list[str]) -> None:
        self.table, self.gauges = table, gauges
        self.values = {
            name: [s.default(g) for g in gauges] if s.per_gauge else [s.default(gauges[0])] for name, s in table.items()
        }

    def handle(self, name: str, args: list[str]) -> Callable[[], str]:
        """`NAME` reads, `NAME,a[,b]` sets (every value checked first); either way ENQ prints the values."""
        setting, values = self.table[name], self.values[name]
        if name == "ETH" and args:
            args = [",".join(args)]  # one value with commas of its own
        if args:
            if len(args) != len(values):
                raise Refused(SYNTAX)
            checked = [setting.check(a, g) for a, g in zip(args, self.gauges, strict=False)]
            values[:] = checked
        return lambda: ",".join(values)

    def number(self, name: str, channel: int) -> float:
        return float(self.values[name][channel - 1])
