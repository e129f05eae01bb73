"""Tolerances of a device file's inputs, and devices with an input moved.

    [tolerances]                                    # 1σ standard uncertainty of each named input
    "modes.drive.gas_surfaces[0].gap_m" = 0.25e-6   # absolute, in the input's unit
    "modes.drive.thermoelastic.q" = "10%"           # or relative; a list moves all its entries together

A key is the input's dotted path in the file (list entries by index). The inputs are taken as
independent. `moved(device, path, k)` is the device with that input k standard uncertainties away.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from labq.config import Fields
from labq.errors import InputError

if TYPE_CHECKING:
    from labq.model.device import Device

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


@dataclass(frozen=True)
class Tolerance:
    """The 1σ uncertainty of one input: `sigma` absolute, or a fraction of the value if `relative`."""

    path: str
    sigma: float
    relative: bool

    def sigma_of(self, value: float) -> float:
        return self.sigma * abs(value) if self.relative else self.sigma

    def label(self) -> str:
        return f"{self.path} ± {100 * self.sigma:g} %" if self.relative else f"{self.path} ± {self.sigma:g}"


def _steps(path: str) -> list[str | int]:
    out: list[str | int] = []
    for part in path.split("."):
        m = _STEP.fullmatch(part)
        if m is None:
            raise ValueError(part)
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return out


def _locate(data: dict[str, Any], path: str) -> tuple[Any, str | int]:
    """The container holding the input at `path` and its key there; ValueError if there is none."""
    steps = _steps(path)
    node: Any = data
    for step in steps[:-1]:
        node = node[step]
    last = steps[-1]
    node[last]  # (KeyError, IndexError, TypeError: not there)
    return node, last


def _numeric(value: Any) -> bool:
    if isinstance(value, list):
        return bool(value) and all(_numeric(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


MAX_RELATIVE_SIGMA = 0.5  # beyond this a first-order (linearised) band is not a band


def parse_tolerances(t: Fields, data: dict[str, Any]) -> tuple[Tolerance, ...]:
    """The `[tolerances]` table: each key names a numeric input of `data`; values "x%" or a number > 0."""
    out = []
    for key in list(t.data):
        raw = t.raw(key)
        try:
            container, last = _locate(data, key)
        except (ValueError, KeyError, IndexError, TypeError):
            raise InputError(t.source, "names no input of this file", field=f'tolerances."{key}"') from None
        if not _numeric(container[last]):
            raise InputError(t.source, "names an input that is not a number", field=f'tolerances."{key}"')
        if isinstance(raw, str) and raw.strip().endswith("%"):
            try:
                sigma = float(raw.strip()[:-1]) / 100.0
            except ValueError:
                sigma = math.nan
            relative = True
        elif isinstance(raw, int | float) and not isinstance(raw, bool):
            sigma, relative = float(raw), False
        else:
            sigma, relative = math.nan, False
        if not (math.isfinite(sigma) and sigma > 0):
            raise InputError(
                t.source, f'must be a number > 0 or a percentage like "5%", not {raw!r}', field=f'tolerances."{key}"'
            )
        tol = Tolerance(key, sigma, relative)
        values = container[last] if isinstance(container[last], list) else [container[last]]
        if any(tol.sigma_of(float(v)) > MAX_RELATIVE_SIGMA * abs(float(v)) for v in values):
            raise InputError(
                t.source,
                f"a 1σ tolerance above {100 * MAX_RELATIVE_SIGMA:g} % of the value is not a "
                f"tolerance (the linearised band means nothing there), not {raw!r}",
                field=f'tolerances."{key}"',
            )
        out.append(tol)
    return tuple(out)


def _shift(value: Any, tol: Tolerance, k: float) -> Any:
    if isinstance(value, list):
        return [_shift(v, tol, k) for v in value]
    return float(value) + k * tol.sigma_of(float(value))


def moved_data(data: dict[str, Any], tol: Tolerance, k: float) -> dict[str, Any]:
    """A copy of the file's data with the input of `tol` moved by k of its σ."""
    out = copy.deepcopy(data)
    container, last = _locate(out, tol.path)
    container[last] = _shift(container[last], tol, k)
    return out


def can_move_down(data: dict[str, Any], tol: Tolerance) -> bool:
    """Whether one σ down keeps the input positive (else the band uses a one-sided difference)."""
    container, last = _locate(data, tol.path)
    values = container[last] if isinstance(container[last], list) else [container[last]]
    return all(float(v) - tol.sigma_of(float(v)) > 0 for v in values)


def moved(device: Device, tol: Tolerance, k: float) -> Device:
    """The device with the input of `tol` moved by k standard uncertainties."""
    from labq.model.device import device_from_data

    return device_from_data(moved_data(device.data, tol, k), device.path, device.source_text)
