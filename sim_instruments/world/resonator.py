"""The electrical path of a resonance probe (lock-in or analyser) through its device under test.

One complex linear system, advanced exactly between commands (docs/simulation.md):

    dA_k/dt = −λ_k A_k + u_k,  λ_k = γ_k/2 − i(ω0_k − ω)      each mode's envelope (metres, peak), in the
                                                             frame of the drive phase θ = ∫ω dt
    v_in    = Σ_k (ρ/√2)·A_k + B(f)·V + e(t)                  readout, in volts rms: gain ρ, feedthrough
                                                             B(f) of the drive V (rms), white noise e
    dy_1/dt = (v_in − y_1)/T,  dy_j/dt = (y_{j−1} − y_j)/T    the lock-in's n RC stages: X + iY = y_n
    dI/dt   = v_in                                           an analyser's receiver integrates a point

u_k = λ_k·F_k/(m_k(ω0_k² − ω² + iγ_k ω)) makes the steady state the exact driven response (not only its
near-resonance Lorentzian), with F_k = κ_k·η·√2·V the mode's peak force. A frequency step changes λ and u
but not A, so the transient after it comes out by itself; a drive of 0 leaves the free ring-down.
Thermomechanical force noise (S_F = 4 k_B T m γ) drives each A_k, the readout noise (e_n² per
quadrature) enters v_in; both are propagated exactly as the covariance of the discretised system.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from labq.sim_instruments.world.noise import LinearStepper

if TYPE_CHECKING:
    from labq.sim_instruments.world.dut import SimDut

BOLTZMANN = 1.380649e-23
KELVIN = 273.15
SQRT2 = math.sqrt(2.0)


class Probe:
    """One instrument's electrical path to its DUT (`dut` None: an open input, noise only).

    Emulators set the drive and the filter at the clock's now and read the output; the lab advances the
    state (`advance`) in lockstep with the chamber, so the DUT's f0 and Q follow the device temperature.
    """

    def __init__(
        self, name: str, dut: SimDut | None, rng: np.random.Generator, sync: object = None, here: object = None
    ) -> None:
        self.name, self.dut = name, dut
        self._rng = rng
        self._sync = sync  # brings the world and this probe to the clock's now
        self._here = here  # brings this probe to the world's present time (a lazily advanced probe)
        self.t = 0.0
        self.frequency_hz = 1000.0
        self.amplitude_v = 0.0  # rms at the source, as it reaches the DUT
        self.time_constant_s = 0.1
        self.stages = 1
        self.integrator = False
        self.noise_v_per_rt_hz = dut.noise_v_per_rt_hz if dut is not None else 1e-6
        self.modes = list(dut.device.modes) if dut is not None else []
        self._s = np.zeros(len(self.modes) + self.stages, dtype=complex)
        self._steppers: dict[tuple, LinearStepper] = {}
        self._memory: tuple[tuple, float] | None = None  # (version, stages, T) -> memory_s

    # -- what emulators call ---------------------------------------------------------------------
    def set_drive(
        self, frequency_hz: float | None = None, amplitude_v: float | None = None, *, sync: bool = True
    ) -> None:
        """Change the drive at now (phase-continuous: the envelope carries over). `sync=False`: at the
        lab's present time, for a sampler called back by the lab."""
        if sync:
            self._now()
        else:
            self._at_lab()
        if frequency_hz is not None:
            self.frequency_hz = float(frequency_hz)
        if amplitude_v is not None:
            self.amplitude_v = max(0.0, float(amplitude_v))
            if self.dut is not None:  # an amplitude-dependent device re-evaluates f0 and Q (world.deviations)
                self.dut.set_drive_level(self.amplitude_v)

    def configure(
        self, *, time_constant_s: float | None = None, stages: int | None = None, integrator: bool | None = None
    ) -> None:
        """The readout chain: `stages` RC stages of `time_constant_s`, and/or an integrator (analyser)."""
        self._now()
        k = len(self.modes)
        old = self._s
        old_stages = old[k : k + self.stages]
        old_int = old[k + self.stages] if self.integrator else 0j
        if time_constant_s is not None:
            if not time_constant_s > 0:
                raise ValueError("time constant must be > 0")
            self.time_constant_s = float(time_constant_s)
        if stages is not None:
            self.stages = int(stages)
        if integrator is not None:
            self.integrator = bool(integrator)
        fill = old_stages[-1] if old_stages.size else 0j
        new_stages = np.full(self.stages, fill, dtype=complex)
        n = min(self.stages, old_stages.size)
        new_stages[:n] = old_stages[:n]
        tail = np.array([old_int]) if self.integrator else np.zeros(0, dtype=complex)
        self._s = np.concatenate([old[:k], new_stages, tail])

    def output(self) -> complex:
        """The filter output y_n at now (volts rms, in the drive's phase frame)."""
        self._now()
        return self.output_now()

    def output_now(self) -> complex:
        """The filter output at the probe's own time (no sync; for a caller that advanced the lab)."""
        if self.stages == 0:
            raise ValueError("no filter stages configured")
        self._at_lab()
        return complex(self._s[len(self.modes) + self.stages - 1])

    def integral_now(self) -> complex:
        """The integrator's state at the probe's own time (volt-seconds)."""
        if not self.integrator:
            raise ValueError("no integrator configured")
        self._at_lab()
        return complex(self._s[-1])

    def envelope_m(self) -> dict[str, complex]:
        """Each mode's complex envelope (metres, peak) at now: simulation truth, for tests."""
        self._now()
        return {m: complex(self._s[i]) for i, m in enumerate(self.modes)}

    def steady_state_v(self, frequency_hz: float | None = None) -> complex:
        """The noise-free steady-state readout v_in at `frequency_hz` for the present drive (truth)."""
        self._now()
        f = self.frequency_hz if frequency_hz is None else frequency_hz
        if self.dut is None:
            return 0j
        w = 2 * math.pi * f
        v = self.dut.feedthrough(f) * self.amplitude_v
        for m in self.modes:
            st = self.dut.modes[m]
            v += self.dut.readout_v_per_m / SQRT2 * self._exact_amplitude_m(st, w)
        return complex(v)

    def memory_s(self) -> float:
        """How long the outputs remember the past: the slowest envelope's decay time 2/γ = Q/(π f0) plus
        the filter's n·T (the integrator, read only as a difference across a sweep point, not counted)."""
        key = (self.dut.version if self.dut is not None else 0, self.stages, self.time_constant_s)
        if self._memory is None or self._memory[0] != key:
            dut = self.dut
            ring = max((2.0 / dut.modes[m].gamma_per_s for m in self.modes), default=0.0) if dut else 0.0
            self._memory = (key, ring + self.stages * self.time_constant_s)
        return self._memory[1]

    def rule_memory_s(self) -> float:
        """The memory the step rule uses: the DUT's envelope decay time where the rule last evaluated
        the model (`SimDut.rule_ring_s`), plus the filter's n·T."""
        ring = self.dut.rule_ring_s() if self.dut is not None and self.dut.modes else 0.0
        return ring + self.stages * self.time_constant_s

    # -- dynamics ------------------------------------------------------------------------------
    def _now(self) -> None:
        if self._sync is not None:
            self._sync()

    def _at_lab(self) -> None:
        if self._here is not None:
            self._here()

    def _exact_amplitude_m(self, st: object, w: float) -> complex:
        w0 = 2 * math.pi * st.f0_hz
        force = st.coupling * self.dut.drive_force_n_per_v * SQRT2 * self.amplitude_v
        return force / (st.effective_mass_kg * (w0 * w0 - w * w + 1j * st.gamma_per_s * w))

    def _build(self, temperature_k: float) -> LinearStepper:
        k, n = len(self.modes), self.stages
        size = k + n + (1 if self.integrator else 0)
        m = np.zeros((size, size), dtype=complex)
        b = np.zeros(size, dtype=complex)
        qc = np.zeros((size, size), dtype=complex)
        w = 2 * math.pi * self.frequency_hz
        tc = self.time_constant_s
        couple = np.zeros(size, dtype=complex)  # v_in as a row over the states
        drive = 0j
        if self.dut is not None:
            drive = self.dut.feedthrough(self.frequency_hz) * self.amplitude_v
            for i, name in enumerate(self.modes):
                st = self.dut.modes[name]
                w0, gamma = 2 * math.pi * st.f0_hz, st.gamma_per_s
                lam = gamma / 2 - 1j * (w0 - w)
                m[i, i] = -lam
                b[i] = lam * self._exact_amplitude_m(st, w)
                couple[i] = self.dut.readout_v_per_m / SQRT2
                s_force = 4 * BOLTZMANN * temperature_k * st.effective_mass_kg * gamma
                qc[i, i] = s_force / (2 * st.effective_mass_kg**2 * w0 * w0)
        noise_in = np.zeros(size, dtype=complex)  # where v_in's white noise enters
        if n:
            m[k, :] += couple / tc
            m[k, k] -= 1 / tc
            b[k] = drive / tc
            noise_in[k] = 1 / tc
            for j in range(1, n):
                m[k + j, k + j - 1] = 1 / tc
                m[k + j, k + j] = -1 / tc
        if self.integrator:
            m[-1, :] += couple
            b[-1] = drive
            noise_in[-1] = 1.0
        qc += self.noise_v_per_rt_hz**2 * np.outer(noise_in, noise_in.conj())
        return LinearStepper(m, b, qc)

    def advance(self, t: float, temperature_c: float, version: int) -> None:
        """Step exactly to clock time `t` with the DUT's present parameters (`version` names them)."""
        h = t - self.t
        if h <= 0:
            return
        key = (
            version,
            self.frequency_hz,
            self.amplitude_v,
            self.time_constant_s,
            self.stages,
            self.integrator,
            round(temperature_c, 1),
        )
        st = self._steppers.get(key)
        if st is None:
            if len(self._steppers) > 256:
                self._steppers.clear()
            st = self._steppers[key] = self._build(temperature_c + KELVIN)
        self._s = st.step(self._s, h, self._rng)
        self.t = t
