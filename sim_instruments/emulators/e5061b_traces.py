"""The E5061B's data formatting: display formats of a trace, ENA numbers and IEEE 488.2 binary blocks.

`:CALC:DATA:FDAT?` returns two numbers per point (the second 0 for a scalar format, the phase or the
imaginary part for a polar or Smith one); `:FORM:DATA` chooses ASCII NR3 or a definite-length block of
float64 (`REAL`) or float32 (`REAL32`) in the byte order of `:FORM:BORD` (E5061B programming manual,
"Data transfer format").
"""

from __future__ import annotations

import math
import struct

import numpy as np

# Display formats (`:CALC:FORM`), as the manual lists them.
FORMATS = (
    "MLOG",
    "PHAS",
    "GDEL",
    "SLIN",
    "SLOG",
    "SCOM",
    "SMIT",
    "SADM",
    "PLIN",
    "PLOG",
    "POL",
    "MLIN",
    "SWR",
    "REAL",
    "IMAG",
    "UPH",
    "PPH",
)


def nr3(x: float) -> str:
    """An ENA number: `+1.00000000000E+003`; SCPI's not-a-number for a non-finite value."""
    if not math.isfinite(x):
        return "+9.91000000000E+037"
    mantissa, exponent = f"{x:+.11E}".split("E")
    return f"{mantissa}E{int(exponent):+04d}"


def formatted(z: np.ndarray, fmt: str, frequency_hz: np.ndarray) -> np.ndarray:
    """The formatted data of complex trace `z`: two numbers per point, flattened."""
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.abs(z)
        zero = np.zeros_like(mag)
        if fmt == "MLOG":
            pair = (20 * np.log10(mag), zero)
        elif fmt == "MLIN":
            pair = (mag, zero)
        elif fmt == "PHAS":
            pair = (np.degrees(np.angle(z)), zero)
        elif fmt == "UPH":
            pair = (np.degrees(np.unwrap(np.angle(z))), zero)
        elif fmt == "PPH":
            pair = (np.degrees(np.angle(z)) % 360.0, zero)
        elif fmt == "REAL":
            pair = (z.real, zero)
        elif fmt == "IMAG":
            pair = (z.imag, zero)
        elif fmt == "GDEL":
            w = 2 * np.pi * frequency_hz
            pair = (-np.gradient(np.unwrap(np.angle(z)), w) if len(w) > 1 else zero, zero)
        elif fmt == "SWR":
            pair = ((1 + mag) / (1 - mag), zero)
        elif fmt in ("SLOG", "PLOG"):
            pair = (20 * np.log10(mag), np.degrees(np.angle(z)))
        elif fmt in ("SLIN", "PLIN"):
            pair = (mag, np.degrees(np.angle(z)))
        else:  # POL, SCOM, SMIT, SADM: rectangular pairs
            pair = (z.real, z.imag)
    return np.column_stack(pair).ravel()


def interleaved(z: np.ndarray) -> np.ndarray:
    """Corrected data as `:CALC:DATA:SDAT?` sends it: real, imaginary, per point."""
    return np.column_stack([z.real, z.imag]).ravel()


def encode(values: np.ndarray, data_format: str, byte_order: str) -> str | bytes:
    """ASCII NR3 list (`ASC`), or an IEEE 488.2 definite block `#6nnnnnn<data>` (`REAL`, `REAL32`) in
    `NORM` (big-endian) or `SWAP` (little-endian) byte order; the message terminator follows it."""
    if data_format == "ASC":
        return ",".join(nr3(float(v)) for v in values)
    order = "<" if byte_order == "SWAP" else ">"
    code = "d" if data_format == "REAL" else "f"
    body = struct.pack(f"{order}{len(values)}{code}", *(float(v) for v in values))
    return f"#6{len(body):06d}".encode() + body
