"""The `[simulation]` and `[instruments.NAME.faults]` numbers of a bench are bounded (`labq.bounds.SIMULATION`)
before anything starts: one line naming the file and the field, exit 2 (`labq bench check`, and so
`labq run` and `labq sim serve`, which read the bench the same way)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from abuse_support import SIM, cli, one_line_error

FAULTS = "[instruments.chamber.faults]\n{}\n[instruments.chamber.limits]"
CASES = [
    ("simulation", "max_step_s = 1e-300", "simulation.max_step_s"),  # the world stepped for ever
    ("simulation", "max_step_s = 1e308", "simulation.max_step_s"),
    ("simulation", "seed = -1", "simulation.seed"),  # numpy refuses a negative seed (a traceback)
    ("simulation", "seed = 100000000000000000000", "simulation.seed"),
    ("chamber", "reply_delay_s = 1e308", "instruments.chamber.faults.reply_delay_s"),
    ("chamber", "reply_jitter_s = 1e9", "instruments.chamber.faults.reply_jitter_s"),
    ("chamber", "timeout_probability = 1.5", "instruments.chamber.faults.timeout_probability"),
    ("chamber", "alarm_at_s = -5.0", "instruments.chamber.faults.alarm_at_s"),
    ("chamber", "alarm_at_s = 1e308", "instruments.chamber.faults.alarm_at_s"),
    ("chamber", "max_reachable_c = 1e308", "instruments.chamber.faults.max_reachable_c"),
    ("chamber", "disconnect_after_writes = 10000000000", "instruments.chamber.faults.disconnect_after_writes"),
    ("simulation", "[simulation.chamber]\nambient_c = 1e308", "simulation.chamber.ambient_c"),
    ("simulation", "[simulation.chamber]\nresponse_time_s = -60.0", "simulation.chamber.response_time_s"),
    ("simulation", "[simulation.vacuum]\nvolume_m3 = 0.0", "simulation.vacuum.volume_m3"),
    ("simulation", "[simulation.deviations]\nf0_spread_ppm = 1e300", "simulation.deviations.f0_spread_ppm"),
]


def bad_bench(tmp_path: Path, where: str, text: str) -> Path:
    bench = SIM.read_text()
    if where == "simulation":
        head, tail = bench.split("[simulation]", 1)
        first, rest = tail.split("\n", 1)
        if text.startswith("["):  # a sub-table goes after the [simulation] table's own keys
            bench = bench.replace("\n[instruments.chamber]", f"\n{text}\n\n[instruments.chamber]", 1)
        else:
            bench = f"{head}[simulation]{first}\n{text}\n{rest}"
            if "seed" in text:  # the bench's own seed line goes, so the bad one is the only one
                bench = re.sub(r"(\[simulation\][^\[]*?)\nseed = 2018\n", r"\1\n", bench, count=1)
    else:
        bench = bench.replace("[instruments.chamber.limits]", FAULTS.format(text), 1)
    path = tmp_path / "bad.toml"
    path.write_text(bench)
    return path


@pytest.mark.parametrize(("where", "text", "field"), CASES)
def test_a_simulation_or_fault_number_out_of_bounds_is_one_line_naming_file_and_field(
    tmp_path: Path, where: str, text: str, field: str
) -> None:
    path = bad_bench(tmp_path, where, text)
    code, _out, err = cli("bench", "check", path)
    assert one_line_error(code, err), err
    assert f"{path}: {field}:" in err, err


def test_the_bounds_leave_the_built_in_benches_alone() -> None:
    from labq.bench import load_bench

    for name in ("sim", "sim_tcp"):
        assert load_bench(name).simulated
