"""A run-file writer for the kill test, and the deterministic sample points the store tests share.

    python tests/store_kill_writer.py RUN.h5 [MAX_POINTS]     (default 1000)

prints `start`, creates RUN.h5 (or resumes it if it exists), prints `ready` once it is open, appends points
as fast as it can, printing each index after `append` returned (the point is committed). Every point
is a pure function of its index, so a reader can check, point by point, that what it finds is intact.
"""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np

from labq.roles import FrequencyResponse, GaugeStatus, Ringdown
from labq.store import PointRecord, RunMetadata, RunWriter

FR_POINTS = 1601
RD_SAMPLES = 10_000


def sample_metadata(n_plan: int = 50, simulation: bool = True) -> RunMetadata:
    """Metadata with every field set, including texts with non-ASCII characters."""
    return RunMetadata(
        protocol_name="t-sweep",
        protocol_text='[protocol]\nname = "t-sweep"\ntemperatures_c = [-40, 20, 60]  # °C\n',
        bench_text='[bench]\nclock = "virtual"\nseed = 7\n',
        device_texts={"gyro1": '[device]\nname = "mcvg"\n', "gyro2": '[device]\nname = "mcvg-b"  # Ω\n'},
        seed=7,
        simulation=simulation,
        operator_note="overnight, chamber door resealed — µ check",
        instrument_identities={"lockin": "Stanford_Research_Systems,SR830,s/n00111,ver1.07", "gauge": "TPG362"},
        instrument_settings={"lockin": {"time_constant_s": 0.01, "sensitivity_v": 1e-3}, "gauge": {"unit": "Pa"}},
        plan=[{"index": i, "device": "gyro1", "mode": "drive", "temperature_c": 20.0} for i in range(n_plan)],
        sources={"protocol": "protocols/t.toml", "bench": "data/benches/sim.toml"},
    )


def sample_point(index: int, *, fr_points: int = FR_POINTS, rd_samples: int = RD_SAMPLES) -> PointRecord:
    """A fully populated point whose every value follows from `index`."""
    rng = np.random.default_rng(1000 + index)
    f0, q = 10_000.0 + index, 5_000.0 + 10 * index
    f = np.linspace(f0 - 20, f0 + 20, fr_points)
    noise = rng.standard_normal(fr_points) + 1j * rng.standard_normal(fr_points)
    resp = 1e-3 / (1 + 2j * q * (f - f0) / f0) + 1e-6 * noise
    t = np.arange(rd_samples) / 2000.0
    env = 1e-3 * np.exp(-np.pi * f0 / q * t) * np.exp(0.3j) + 1e-7 * rng.standard_normal(rd_samples)
    fits = (
        SimpleNamespace(
            method="lorentzian",
            f0_hz=f0 + 0.01,
            f0_sigma_hz=0.002,
            q=q * 1.001,
            q_sigma=3.0,
            chi2_red=1.02,
            n=fr_points,
            flags=(),
            extra={"background": [1e-7, -2e-8]},
        ),
        SimpleNamespace(
            method="ringdown",
            f0_hz=f0,
            f0_sigma_hz=float("nan"),
            q=q * 0.999,
            q_sigma=2.5,
            chi2_red=0.98,
            n=rd_samples,
            flags=("filter_transient_dropped",),
            extra={},
        ),
    )
    return PointRecord(
        index=index,
        device="gyro1" if index % 2 == 0 else "gyro2",
        mode="drive",
        repeat=index % 3,
        temperature_c_set=20.0 + index,
        pressure_pa_set=float("nan") if index % 2 else 10.0,
        package="open" if index % 4 else "sealed",
        temperature_c=20.01 + index,
        device_temperature_c=float("nan"),
        pressure_pa=9.97,
        gauge_status=GaugeStatus.OK if index % 5 else GaugeStatus.UNDERRANGE,
        time_start_s=100.0 * index,
        time_end_s=100.0 * index + 42.5,
        drive_v=0.05,
        started_utc="2026-12-13T21:00:00.000000Z",
        method="auto",
        frequency_response=FrequencyResponse(
            frequency_hz=f,
            response=resp,
            time_s=100.0 * index + np.arange(fr_points) * 0.01,
            settings={"time_constant_s": 0.003, "sweep": "stepped", "drive_v": 0.05},
        ),
        ringdown=Ringdown(
            time_s=t,
            envelope=env,
            demod_hz=f0,
            time_constant_s=1e-4,
            filter_order=4,
            drive_off_time_s=100.0 * index + 30.0,
            settings={"sample_rate_hz": 2000.0},
        ),
        fits=fits,
        status=("ok", "flagged", "failed")[index % 3],
        reasons=("q_sigma above 1 %", "drift") if index % 3 == 1 else (),
        error="E5061B: timeout" if index % 3 == 2 else "",
        truth={"f0_hz": f0, "q": q, "temperature_c": 20.0 + index, "pressure_pa": 10.0},
        conditions={"chamber_setpoint_c": 20.0 + index},
    )


def main(argv: list[str]) -> None:
    path, limit = argv[0], int(argv[1]) if len(argv) > 1 else 1000  # at most ~300 MB if never killed
    print("start", flush=True)  # imports done: from here on a kill may land anywhere, creation included
    try:
        writer = RunWriter.resume(path)
    except Exception as exc:  # a fresh run when there is nothing to resume
        if "no such file" not in str(exc):
            raise
        writer = RunWriter.create(path, sample_metadata(n_plan=min(limit, 1000)))
    print("ready", flush=True)
    index = max(writer.completed, default=-1) + 1
    while index < limit:
        writer.append(sample_point(index))
        print(index, flush=True)
        index += 1
    writer.close()


if __name__ == "__main__":
    main(sys.argv[1:])
