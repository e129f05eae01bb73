"""How well the ramp's ring-down model (labq/runner/chirp_fit.py) describes a ring-down under a chirp
with the SR830's 4 mV drive floor, against a direct ODE solve of the envelope and the lock-in filter.

    python benchmarks/ramp_floor_model.py

At the shipped ramp's conditions (paper_2018_temperature_ramp: f0 = 4004 Hz, Q = 4.9e4, f0 moving at
−1.55 mHz/s, 0.5 V drive for 2.5τ then the 4 mV floor, a 6τ record, a 4-pole 100 ms filter at 64 Sa/s)
the envelope dA/dt = −(γ/2 − iΔ(t))A + u(t) and the filter stages dy_k/dt = (y_{k−1} − y_k)/T are solved
by scipy's solve_ivp (DOP853, rtol 1e-11) from a state settled on the floor. Printed:

1. The floor's response alone (u = 4 mV always), filtered, against four models each with its best
   complex amplitude: a constant, the old chirped constant, the quasi-static F·H(Δ(t)) and the exact S(t)
   (both n·T late): the largest misfit after the filter transient, as a fraction of the floor's response
   and of the signal at the record's end.
2. Q and f0 from `fit_ringdown_chirped` on the noiseless solve, against the truth, at several detunings.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from scipy.integrate import solve_ivp

from labq.fit.ringdown import transient_s
from labq.runner.chirp_fit import chirped_response, fit_ringdown_chirped

F0_HZ, Q = 4004.25, 4.88e4
BETA_HZ_PER_S = -1.55e-3  # 0.8 °C/min × −31 ppm/K × 4 kHz
DRIVE_V, FLOOR_V = 0.5, 0.004
TIME_CONSTANT_S, ORDER, RATE_HZ = 0.1, 4, 64.0
EXCITE_TAU, RECORD_TAU = 2.5, 6.0  # the shipped ramp protocol's ringdown_excite_tau, ringdown_record_tau


def solve(detuning_hz: float, *, drive_v: float = DRIVE_V, floor_v: float = FLOOR_V, beta: float = BETA_HZ_PER_S):
    """(t, y): the filtered envelope over the record (t from the cut), solved directly."""
    tau = Q / (math.pi * F0_HZ)
    excite_s, record_s = EXCITE_TAU * tau, RECORD_TAU * tau
    demod = F0_HZ - detuning_hz  # detuning at the cut
    half_gamma = 1.0 / tau

    def lam(t: float) -> complex:
        return half_gamma - 2j * math.pi * (F0_HZ + beta * t - demod)

    def rhs(t: float, s: np.ndarray) -> np.ndarray:
        u = drive_v if -excite_s <= t < 0 else floor_v
        out = np.empty_like(s)
        out[0] = -lam(t) * s[0] + u
        out[1] = (s[0] - s[1]) / TIME_CONSTANT_S
        out[2:] = (s[1:-1] - s[2:]) / TIME_CONSTANT_S
        return out

    start = -excite_s - 15.0 * tau
    p0 = complex(lam(start))
    a0 = floor_v * complex(chirped_response(np.array([p0]), math.pi * beta)[0][0])
    state = np.full(ORDER + 1, a0, dtype=complex)
    t = np.arange(0.0, record_s, 1.0 / RATE_HZ)
    kw = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-16, "max_step": TIME_CONSTANT_S / 4}
    first = solve_ivp(rhs, (start, -excite_s), state, **kw)
    second = solve_ivp(rhs, (-excite_s, 0.0), first.y[:, -1], **kw)
    third = solve_ivp(rhs, (0.0, t[-1]), second.y[:, -1], t_eval=t, **kw)
    return t, third.y[-1], demod


def misfit(y: np.ndarray, row: np.ndarray) -> float:
    """max |y − c·row| / max |y| with the best complex c (least squares)."""
    c = np.vdot(row, y) / np.vdot(row, row)
    return float(np.max(np.abs(y - c * row)) / np.max(np.abs(y)))


def main() -> int:
    tau = Q / (math.pi * F0_HZ)
    delay = ORDER * TIME_CONSTANT_S
    drop = transient_s(TIME_CONSTANT_S, ORDER)
    moved = abs(BETA_HZ_PER_S) * RECORD_TAU * tau / (F0_HZ / Q)
    print(f"tau = {tau:.3f} s, record {RECORD_TAU:g}τ, f0 moves {moved:.2f} linewidth")
    print("1. the floor's response alone, filtered (direct solve) against the models:")
    print(f"{'detuning/lw':>11} {'constant':>9} {'chirped c':>9} {'quasi-st.':>9} {'exact S':>9}   (of the floor;")
    for lw in (-0.5, 0.0, 0.5):
        t, y, demod = solve(lw * F0_HZ / Q, drive_v=FLOOR_V)
        keep = t >= drop
        t, y = t[keep], y[keep]
        p = 1.0 / tau - 2j * math.pi * (F0_HZ + BETA_HZ_PER_S * (t - delay) - demod)
        rows = {
            "constant": np.ones_like(y),
            "chirped": np.exp(1j * math.pi * BETA_HZ_PER_S * t * t),
            "quasi": 1.0 / p,
            "exact": chirped_response(p, math.pi * BETA_HZ_PER_S)[0],
        }
        m = {k: misfit(y, r) for k, r in rows.items()}
        print(f"{lw:11.2f} " + " ".join(f"{100 * v:8.3f}%" for v in m.values()))
    t, y, _ = solve(0.0)
    end = float(np.abs(y[-1]))
    _, y_floor, _ = solve(0.0, drive_v=FLOOR_V)
    print(f"   the floor is {100 * np.abs(y_floor[-1]) / end:.1f} % of the signal at the record's end)")
    print("2. fit_ringdown_chirped on the noiseless solve (truth Q, f0 at the cut):")
    print(f"{'detuning/lw':>11} {'Q error':>10} {'f0 error':>12} {'floor/drive':>11}")
    worst = 0.0
    for lw in (-0.6, -0.3, 0.0, 0.3, 0.6):
        t, y, demod = solve(lw * F0_HZ / Q)
        fit = fit_ringdown_chirped(t, y, demod, BETA_HZ_PER_S, time_constant_s=TIME_CONSTANT_S, filter_order=ORDER)
        floor = abs(complex(fit.extra["floor_drive_re"], fit.extra["floor_drive_im"]))
        q_err = fit.q / (Q * (1 + 0.0)) - 1
        worst = max(worst, abs(q_err))
        print(f"{lw:11.2f} {1e6 * q_err:8.1f}ppm {1e3 * (fit.f0_hz - F0_HZ):9.3f} mHz {floor / DRIVE_V:11.5f}")
    print(f"worst |Q error| {1e6 * worst:.1f} ppm (the truth's floor/drive: {FLOOR_V / DRIVE_V:.5f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
