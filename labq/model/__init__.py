"""The Q loss-budget model: pure, vectorised numpy, usable on its own.

device = load_device("data/devices/mcvg_2018.toml")
b = budget(device, "drive", temperature_c=20.0, pressure_pa=10.0, package="sealed")
b.q["total"], b.share_percent["air"], b.dominant          # 42406, 75.26, "air"
band = prediction_band(device, "drive", 20.0, [0.017, 10.0, 3000.0])   # .low, .high at 95 %
"""

from labq.model.band import Band, prediction_band
from labq.model.budget import MECHANISMS, PACKAGES, Budget, budget, resonance_frequency_hz
from labq.model.device import Device, Mode, load_device, parse_device, sealing_pressure_pa

__all__ = [
    "MECHANISMS",
    "PACKAGES",
    "Band",
    "Budget",
    "Device",
    "Mode",
    "budget",
    "load_device",
    "parse_device",
    "prediction_band",
    "resonance_frequency_hz",
    "sealing_pressure_pa",
]
