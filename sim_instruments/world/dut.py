"""Simulated devices under test: the model's modes plus each device's own hidden, seeded deviations.

The simulated truth is not the model: every device draws a fabrication offset of f0 per mode, an extra
loss 1/Q per mode and a scale of its gas damping from the lab's seed (or takes them from the bench file),
and its Q(T, P) is the model's at the device temperature with these deviations, and with the model-form
deviations of labq.sim_instruments.world.deviations where the bench switches them on. The model is evaluated
only when the temperature or the gas pressure has moved appreciably, so stepping the world stays cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from labq.sim_instruments.world.deviations import FormDeviations, drive_force_n
from labq.sim_instruments.world.vacuum import sealed_gas_pressure_pa

from labq.errors import InputError
from labq.model import Device, budget, resonance_frequency_hz

PACKAGES = ("open", "sealed")
TEMPERATURE_STEP_K = 5e-4  # f0 and Q follow the device temperature on this grid (62 µHz at 4 kHz)
Q_TEMPERATURE_STEP_K = 0.1  # the model (costly) is evaluated at nodes this far apart in temperature ...
PRESSURE_STEP = 1e-3  # ... and in ln(gas pressure); Q in between is interpolated (error < 1e-6)
PRESSURE_FINE_STEP = 1e-5  # Q follows ln(gas pressure) on this grid (1e-5 of P: < 1e-5 of Q)
NODE_CACHE = 64  # model evaluations kept (nodes × modes) before the cache is cleared
SENSITIVITY_STEP_K = 1.0  # re-evaluate the sensitivities (for the step rule) past this change ...
SENSITIVITY_PRESSURE_STEP = 0.2  # ... or this relative change of the gas pressure
_P_GRID = 1.2  # step_rates' pressure points: powers of 1.2 Pa (its temperature points: whole °C)
_LN_P_STEP = math.log(_P_GRID)
RINGDOWN_CUT = 0.1  # a drive cut below this fraction of the drive level is a ring-down's, not a new level


@dataclass(frozen=True)
class DeviationSpread:
    """How far simulated devices stray from the model (bench file `[simulation.deviations]`)."""

    f0_spread_ppm: float = 300.0  # σ of the fabrication offset of f0, per mode
    extra_inverse_q_max: float = 3e-6  # extra 1/Q drawn uniformly in [0, max], per mode
    air_scale_sigma: float = 0.05  # σ of the gas-damping scale (gap and area tolerances)
    gauge_error_sigma: float = 0.02  # σ of each gauge's calibration factor


@dataclass(frozen=True)
class HiddenDeviations:
    """One simulated device's own deviations from the model (hidden from the measuring side)."""

    f0_offset_ppm: dict[str, float]
    extra_inverse_q: dict[str, float]
    air_scale: float

    @classmethod
    def draw(cls, modes: list[str], spread: DeviationSpread, rng: np.random.Generator) -> HiddenDeviations:
        f0 = {m: float(rng.normal(0.0, spread.f0_spread_ppm)) for m in modes}
        extra = {m: float(rng.uniform(0.0, spread.extra_inverse_q_max)) for m in modes}
        air = float(max(0.1, rng.normal(1.0, spread.air_scale_sigma)))
        return cls(f0, extra, air)


@dataclass
class ModeState:
    """One mode's parameters at the last evaluation: what the resonator is stepped with."""

    f0_hz: float
    q: float
    effective_mass_kg: float
    coupling: float  # the drive's force on this mode, relative to the device's drive force

    @property
    def gamma_per_s(self) -> float:
        """Energy damping rate γ = ω0/Q (the amplitude decays at γ/2)."""
        return 2 * math.pi * self.f0_hz / self.q


@dataclass
class SimDut:
    """A simulated device under test, wired to one probe instrument."""

    name: str
    device: Device
    probe: str | None
    package: str
    sealing_pressure_pa: float
    hidden: HiddenDeviations
    coupling: dict[str, float]
    drive_force_n_per_v: float = 1e-8  # peak force per volt of drive amplitude
    readout_v_per_m: float = 1e4  # readout gain (front end), V per m of motion
    feedthrough_v_per_v: complex = 0j  # capacitive feedthrough, output per drive volt
    feedthrough_slope_per_hz: complex = 0j  # its slope with frequency, about feedthrough_reference_hz
    feedthrough_reference_hz: float = 0.0
    noise_v_per_rt_hz: float = 1e-6  # white electronic noise of the readout, per quadrature
    form: FormDeviations = field(default_factory=FormDeviations)  # model-form deviations (none by default)
    drive_level_v: float = 0.0  # the last non-zero drive (V rms): sets the amplitude if `form` depends on it
    modes: dict[str, ModeState] = field(default_factory=dict)
    version: int = 0  # counts re-evaluations, so a probe knows when to rebuild its system
    _at: tuple[float, float] | None = None  # (T, P) of the last Q evaluation
    _nodes: dict[tuple[str, int, int], float] = field(default_factory=dict)  # the model's Q at grid nodes
    _f0_at: float = math.nan  # T of the last f0 evaluation
    _amplitude_um: dict[str, float] = field(default_factory=dict)  # per mode, at the last Q evaluation
    _q_grid: dict[tuple, float] = field(default_factory=dict)  # step_rates' model points
    _sens: tuple[float, ...] | None = None  # (T, P, |∂f0/∂T|/Δf, |∂lnQ/∂T|, |∂lnQ/∂lnP|, 2/γ max)

    def __post_init__(self) -> None:
        if self.package not in PACKAGES:
            raise InputError(self.name, f"must be one of {', '.join(PACKAGES)}, not {self.package!r}", "package")
        if self.feedthrough_reference_hz == 0.0 and self.device.modes:
            self.feedthrough_reference_hz = next(iter(self.device.modes.values())).f0_hz

    # -- the truth -----------------------------------------------------------------------------
    def gas_pressure_pa(self, chamber_pressure_pa: float, temperature_c: float) -> float:
        """The pressure of the gas around the device: the chamber's, or the sealed package's own."""
        if self.package == "sealed":
            t_seal = self.device.sealing_temperature_c
            p_seal = self.form.sealing_pressure_pa(self.sealing_pressure_pa, t_seal, temperature_c)
            return sealed_gas_pressure_pa(p_seal, t_seal, temperature_c)
        return chamber_pressure_pa

    def true_f0_hz(self, mode: str, temperature_c: float) -> float:
        f0 = float(resonance_frequency_hz(self.device, mode, temperature_c))
        f0 = f0 * (1.0 + 1e-6 * self.hidden.f0_offset_ppm[mode])
        if self.form.amplitude_dependent:  # Duffing: at the amplitude of the last Q evaluation
            f0 *= self.form.f0_factor(self._amplitude_um.get(mode, 0.0))
        return f0

    def true_q(self, mode: str, temperature_c: float, chamber_pressure_pa: float) -> float:
        form = self.form
        if self.package == "sealed":
            p = form.sealing_pressure_pa(self.sealing_pressure_pa, self.device.sealing_temperature_c, temperature_c)
            package = "sealed"
        else:
            p, package = chamber_pressure_pa, "open"
        b = budget(
            form.true_device(self.device),
            mode,
            temperature_c,
            p,
            package,
            extra_inverse_q=self.hidden.extra_inverse_q[mode] + form.temperature_inverse_q(temperature_c),
            air_scale=self.hidden.air_scale,
        )
        q = float(b.q["total"])
        if form.amplitude_dependent:
            q = self._at_amplitude(mode, temperature_c, q)
        return q

    def _at_amplitude(self, mode: str, temperature_c: float, q_linear: float) -> float:
        """Q at the steady-state resonant amplitude of the present drive level (quasi-static)."""
        m = self.device.modes[mode]
        f0 = float(resonance_frequency_hz(self.device, mode, temperature_c))
        force = drive_force_n(self.coupling.get(mode, 0.0), self.drive_force_n_per_v, self.drive_level_v)
        a = self.form.steady_amplitude_um(q_linear, f0, force, m.effective_mass_kg)
        self._amplitude_um[mode] = a
        return 1.0 / (1.0 / q_linear + self.form.amplitude_inverse_q(a))

    def set_drive_level(self, drive_v: float) -> None:
        """The probe's drive changed: with an amplitude-dependent form, re-evaluate f0 and Q at once. A drive
        cut below a tenth of the level (a ring-down's record: the SR830 cuts to 4 mV, an analyser to 0) keeps
        the level: the ring-down decays at the Q of the excitation's amplitude (quasi-static)."""
        if not self.form.amplitude_dependent or drive_v == self.drive_level_v:
            return
        if drive_v < RINGDOWN_CUT * self.drive_level_v or drive_v <= 0.0:
            return
        self.drive_level_v = float(drive_v)
        if self._at is not None:
            last_t, last_p = self._f0_at, self._at[1]
            self._at = None  # update() evaluates Q (and with it the amplitude) before f0
            self._nodes.clear()  # the nodes' Q belong to the old level
            self.update(last_t, last_p)

    def truth(self, temperature_c: float, chamber_pressure_pa: float) -> dict[str, object]:
        modes = {}
        for m in self.device.modes:
            q = self.true_q(m, temperature_c, chamber_pressure_pa)  # first: it sets an amplitude-dependent f0's A
            f0 = self.true_f0_hz(m, temperature_c)
            modes[m] = {"f0_hz": f0, "q": q, "ringdown_tau_s": q / (math.pi * f0), "linewidth_hz": f0 / q}
        out = {
            "device_temperature_c": temperature_c,
            "package": self.package,
            "gas_pressure_pa": self.gas_pressure_pa(chamber_pressure_pa, temperature_c),
            "probe": self.probe,
            "modes": modes,
        }
        if self.form.active:
            out["model_form"] = self.form.as_dict()
        return out

    # -- what the resonator is stepped with ------------------------------------------------------
    def update(self, temperature_c: float, chamber_pressure_pa: float) -> bool:
        """Re-evaluate f0 and Q on a 0.5 mK grid of the device temperature (62 µHz at 4 kHz, 0.24 % of the
        narrowest linewidth) and Q on a 1e-5 grid of ln(gas pressure); True if anything changed. The model
        (costly) is evaluated only at nodes 0.1 K and 1e-3 in ln P apart, and Q interpolated between them
        linearly in (T, ln P): Q itself is never rounded to a node (a node grid alone put the stepped Q up
        to ±3e-4 away from the Q the truth reports, a bias no measurement's σ covers). A grid, not a
        threshold, so the parameters round to the nearest point instead of lagging behind a drift."""
        p_gas = 0.0 if self.package == "sealed" else chamber_pressure_pa
        t_f0 = TEMPERATURE_STEP_K * round(temperature_c / TEMPERATURE_STEP_K)
        p_q = math.exp(PRESSURE_FINE_STEP * round(math.log(p_gas) / PRESSURE_FINE_STEP)) if p_gas > 0 else 0.0
        new_q = self._at != (t_f0, p_q)
        if not new_q and t_f0 == self._f0_at:
            return False
        self._at, self._f0_at = (t_f0, p_q), t_f0
        self.version += 1
        p_q_chamber = chamber_pressure_pa if p_gas == 0.0 else p_q
        for m, mode in self.device.modes.items():
            old = self.modes.get(m)
            q = self._interpolated_q(m, t_f0, p_q_chamber, p_gas > 0) if new_q or old is None else old.q
            self.modes[m] = ModeState(
                f0_hz=self.true_f0_hz(m, t_f0),  # after Q: an amplitude-dependent f0 uses Q's amplitude
                q=q,
                effective_mass_kg=mode.effective_mass_kg,
                coupling=self.coupling.get(m, 0.0),
            )
        return True

    def _interpolated_q(self, mode: str, temperature_c: float, chamber_pressure_pa: float, open_gas: bool) -> float:
        """Q at (T, P) from the model at the surrounding nodes, linear in T and in ln P (in 1/Q: the losses
        add). Second order in the node spacing: < 1e-6 of Q for the device models' curvature. An
        amplitude-dependent form is evaluated where it is (its Q and amplitude must agree: no nodes)."""
        if self.form.amplitude_dependent:
            return self.true_q(mode, temperature_c, chamber_pressure_pa)
        u = temperature_c / Q_TEMPERATURE_STEP_K
        i0 = math.floor(u)
        wt = u - i0
        if open_gas:
            v = math.log(chamber_pressure_pa) / PRESSURE_STEP
            j0 = math.floor(v)
            wp = v - j0
        else:
            j0, wp = 0, 0.0
        inverse = 0.0
        for di, a in ((0, 1.0 - wt), (1, wt)):
            for dj, b in ((0, 1.0 - wp), (1, wp)):
                if a * b == 0.0:
                    continue
                inverse += a * b / self._node_q(mode, i0 + di, j0 + dj, chamber_pressure_pa, open_gas)
        return 1.0 / inverse

    def _node_q(self, mode: str, i: int, j: int, chamber_pressure_pa: float, open_gas: bool) -> float:
        key = (mode, i, j)
        q = self._nodes.get(key)
        if q is None:
            if len(self._nodes) >= NODE_CACHE:
                self._nodes.clear()
            p = math.exp(j * PRESSURE_STEP) if open_gas else chamber_pressure_pa
            q = self._nodes[key] = self.true_q(mode, i * Q_TEMPERATURE_STEP_K, p)
        return q

    def step_rates(self, temperature_c: float, chamber_pressure_pa: float) -> tuple[float, float, float]:
        """The sensitivities the lab's step rule needs, worst over the modes the drive reaches:
        (|∂f0/∂T| in linewidths per K, |∂ln Q/∂T| per K, |∂ln Q/∂ln P| of the chamber pressure).
        Central differences (±1 K, ±20 %) about the nearest point of a 1 K grid and a grid of ln P in
        steps of ln 1.2, re-evaluated past a 1 K or 20 % change; the model's Q at the grid points is
        kept, so that neighbouring re-evaluations share most of their points."""
        p_gas = 0.0 if self.package == "sealed" else chamber_pressure_pa
        at = self._sens
        if (
            at is None
            or abs(temperature_c - at[0]) > SENSITIVITY_STEP_K
            or (abs(p_gas - at[1]) > SENSITIVITY_PRESSURE_STEP * max(at[1], 1e-12))
        ):
            f0_lw = lnq_t = lnq_p = ring = 0.0
            k = round(temperature_c)
            t = float(k)
            j = round(math.log(p_gas) / _LN_P_STEP) if p_gas > 0 else None
            amplitudes = dict(self._amplitude_um)  # true_q sets them: these probes must not
            for m in self.device.modes:
                q = self._grid_q(m, k, j, chamber_pressure_pa)
                ring = max(ring, q / (math.pi * self.true_f0_hz(m, t)))
                if self.coupling.get(m, 0.0) == 0.0:
                    continue
                linewidth = self.true_f0_hz(m, t) / q
                f0_lw = max(f0_lw, abs(self.true_f0_hz(m, t + 1.0) - self.true_f0_hz(m, t - 1.0)) / (2 * linewidth))
                dq_t = self._grid_q(m, k + 1, j, chamber_pressure_pa) / self._grid_q(m, k - 1, j, chamber_pressure_pa)
                lnq_t = max(lnq_t, abs(math.log(dq_t)) / 2)
                if j is not None:
                    dq = math.log(self._grid_q(m, k, j + 1, 0.0) / self._grid_q(m, k, j - 1, 0.0))
                    lnq_p = max(lnq_p, abs(dq) / (2 * _LN_P_STEP))
            self._amplitude_um = amplitudes
            at = self._sens = (temperature_c, p_gas, f0_lw, lnq_t, lnq_p, ring)
        return at[2], at[3], at[4]

    def _grid_q(self, mode: str, k: int, j: int | None, pressure_pa: float) -> float:
        """The model's Q at k °C and (open package) 1.2^j Pa, else `pressure_pa`; kept per point."""
        key = (mode, k, j, self.drive_level_v)
        q = self._q_grid.get(key)
        if q is None:
            if len(self._q_grid) > 4096:
                self._q_grid.clear()
            q = self._q_grid[key] = self.true_q(mode, float(k), pressure_pa if j is None else _P_GRID**j)
        return q

    def rule_ring_s(self) -> float:
        """The slowest envelope decay time 2/γ = Q/(π f0) where `step_rates` last evaluated the model (the
        step rule's memory: independent of how far a lazily advanced probe has got)."""
        if self._sens is not None:
            return self._sens[5]
        return max((2.0 / st.gamma_per_s for st in self.modes.values()), default=0.0)

    def feedthrough(self, frequency_hz: float) -> complex:
        return self.feedthrough_v_per_v + self.feedthrough_slope_per_hz * (frequency_hz - self.feedthrough_reference_hz)


def default_coupling(modes: list[str]) -> dict[str, float]:
    """The drive electrode acts mostly on the first mode (the drive mode), a little on the others."""
    return {m: (1.0 if i == 0 else 0.05) for i, m in enumerate(modes)}
