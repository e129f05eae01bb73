"""The physical and practical bounds of the numbers labq reads, in one place, each with its reason.

Every number in a protocol, a bench, a device file or a CSV is checked against a bound before anything
is created or touched: beyond it the value is a typo or an attack (`repeats = 1e9`, `poll_s = 1e308`),
never a measurement. The fields that use them (`labq.protocol`, `labq.bench.spec`, the CSV readers)
name which bound applies; a bound here is wide enough for any bench this software drives.
"""

from __future__ import annotations

# Conditions
TEMPERATURE_C = (-273.15, 1000.0)  # absolute zero to far above any environmental chamber (-70..+180 °C)
PRESSURE_PA = (0.0, 1e7)  # vacuum to 100 bar: a resonator chamber is at most a few bar
FREQUENCY_HZ = (0.0, 1e10)  # to 10 GHz: above every probe labq drives (SR830 102 kHz, E5061B 3 GHz)
DRIVE_V = (0.0, 10.0)  # the probes' sine outputs are at most 5 V rms (SR830); a MEMS drive needs far less
Q_MAX = 1e10  # the best mechanical resonators reach ~1e9; a Q beyond is not a measurement
TEMPERATURE_RATE_C_PER_MIN = (0.01, 100.0)  # 100 °C in a week to thermal-shock chambers (~60 °C/min)
BOOST_GAIN_MAX = 100.0  # device-aware settling: a set point driven ahead by more than 100x the error oscillates
BOOST_MAX_C = 200.0  # ... and never further than the span of any environmental chamber
RATE_PER_MIN = (1e-6, 1e9)  # any other ramp limit: below it a step takes years, above it is no limit

# Time
WAIT_MAX_S = 7 * 86400.0  # a week: no settling, hold, dwell or timeout on a bench lasts longer
POLL_MAX_S = 3600.0  # conditions are read at least hourly while waiting, so a stop is seen
LINK_TIMEOUT_MAX_S = 3600.0  # an instrument silent for an hour is gone
TIME_SCALE_MAX = 1e6  # lab seconds per wall second of a scaled clock (a week in under a second)

# Sizes
REPEATS_MAX = 1000  # repeats of one point: beyond, a run never ends (and the plan fills memory)
PLAN_POINTS_MAX = 100_000  # a year of points at 5 minutes each; the plan is kept in the run file as JSON
SWEEP_POINTS_MAX = 1601  # the E5061B's most points; a stepped lock-in sweep beyond takes hours a point
SEARCH_POINTS_MAX = 100_001  # a coarse search finer than 100k steps never pays
TAU_MAX = 100.0  # excitation, recording and settling in decay times τ: e^-100 is far below any noise
SPAN_LINEWIDTHS_MAX = 1e4  # a sweep 10^4 linewidths wide no longer resolves the peak
RETRY_ATTEMPTS_MAX = 100
BAUD_RATE = (50, 4_000_000)  # RS-232 from teletype speed to the fastest USB-serial bridges

# Device files (`labq.model.device`), by field name: what a MEMS resonator and its gas can be.
_LENGTH_M = (1e-12, 1.0)  # a MEMS structure is smaller than a metre; above a picometre
DEVICE = {
    "density_kg_m3": (1.0, 1e5),  # aerogel to beyond osmium (22.6e3)
    "youngs_modulus_pa": (1e3, 1e13),  # soft polymers to beyond diamond (1.2e12)
    "thermal_expansion_per_k": (0.0, 1e-3),
    "thermal_conductivity_w_mk": (1e-3, 1e4),  # beyond diamond (2200)
    "specific_heat_j_kgk": (1.0, 1e5),
    "sound_speed_m_s": (1.0, 1e5),  # beyond diamond (18e3)
    "grueneisen": (0.0, 100.0),
    "tce_ppm_per_k": (-1e4, 1e4),
    "tce2_ppb_per_k2": (-1e6, 1e6),
    "tcf_ppm_per_k": (-1e4, 1e4),
    "tcf2_ppb_per_k2": (-1e6, 1e6),
    "reference_temperature_c": TEMPERATURE_C,
    "sealing_temperature_c": TEMPERATURE_C,
    "viscosity_temperature_c": TEMPERATURE_C,
    "temperature_c": TEMPERATURE_C,
    "sealing_pressure_pa": PRESSURE_PA,
    "molecule_diameter_m": (1e-11, 1e-8),  # H2 (0.27 nm) to large molecules
    "viscosity_pa_s": (1e-7, 1.0),  # gases are ~1e-5 Pa s
    "sutherland_k": (0.0, 1e4),
    "molar_mass_kg_mol": (1e-3, 1.0),
    "f0_hz": (1e-3, FREQUENCY_HZ[1]),
    "effective_mass_kg": (1e-18, 1.0),
    "width_m": _LENGTH_M,
    "length_m": _LENGTH_M,
    "thickness_m": _LENGTH_M,
    "gap_m": _LENGTH_M,
    "loss_parameter_m": (0.0, 1.0),  # surface loss δ·E_surf/E: sub-picometre in the paper's silicon
    "area_m2": (1e-24, 1.0),
    "energy_fraction": (0.0, 1.0),
    "q": (1.0, Q_MAX),
    "coefficient": (0.0, 1e6),
    "count": (0.0, 1e9),
}

# The simulated world (`[simulation]` of a bench) and its injected faults (`[instruments.NAME.faults]`),
# by field name; any other number there by its unit suffix (`SIMULATION_UNITS`), else `SIMULATION_OTHER`.
SIMULATION = {
    "seed": (0, 2**63 - 1),  # numpy's seed sequences take non-negative integers; int64 in the run file
    "max_step_s": (1e-3, 3600.0),  # the world's longest exact step: below 1 ms a lab hour is 3.6e6 steps
    "damping_ratio": (0.01, 100.0),  # ζ of the chamber's air loop: from ringing for ever to overdamped
    "calibration_factor": (1e-3, 1e3),  # a gauge reading a thousand times off is no gauge
    "ramp_c_per_min": TEMPERATURE_RATE_C_PER_MIN,
    "reply_delay_s": (0.0, LINK_TIMEOUT_MAX_S),  # a reply later than the longest link timeout is lost
    "reply_jitter_s": (0.0, LINK_TIMEOUT_MAX_S),
    "down_s": (0.0, 1e9),  # a link down for good (1e9 s: 30 years of lab clock) is a fault worth simulating
    "disconnect_after_writes": (0, 10**9),
    "fault_channel": (1, 2),  # a TPG 362 has two channels
    "sensor_error": (0.0, 1e9),  # [from_s, to_s] on the lab clock: 30 years is beyond any run
    "overrange": (0.0, 1e9),
    "alarm_at_s": (0.0, 1e9),
    # [simulation.model_form] (sim_instruments/world/deviations.py): the signed ones, stiffening or
    # softening, outgassing or a getter (the module bounds every magnitude more tightly where it reads it)
    "duffing_ppm_per_um2": (-1e4, 1e4),
    "gas_density_per_k": (-0.1, 0.1),
}
SIMULATION_UNITS = {
    "probability": (0.0, 1.0),
    "c": TEMPERATURE_C,
    "pa": PRESSURE_PA,
    "s": (0.0, 1e9),  # a time constant or a time on the lab clock: 30 years at most, never negative
    "k": (0.0, 1000.0),  # a temperature fluctuation
    "ppm": (0.0, 1e6),
    "m3": (1e-9, 1e6),  # a chamber's volume
    "sigma": (0.0, 10.0),  # a relative spread
    "max": (0.0, 1.0),  # extra_inverse_q_max: an extra 1/Q above 1 is no resonator
}
SIMULATION_OTHER = (0.0, 1e12)  # flows and other positive SI quantities of the world
