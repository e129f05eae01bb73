"""The bounds of every numeric field of a protocol, a bench, a device file and a CSV: an absurd value is
refused in one line naming the file and the field (exit 2), before anything is created or touched (no
run file, no runs/ folder), and `--dry-run` already catches what the bench refuses."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest
from abuse_support import REPO, SIM, TINY_PROTOCOL, cli, one_line_error

from labq.protocol import Measure, Search, Settle

ABSURD = (1e308, -1e308)
ABSURD_INTEGERS = (10**9, 10**19, -1)


def _numeric_fields(cls: type) -> list[tuple[str, bool]]:
    """(field, is an integer) of a protocol table's dataclass."""
    out = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        if isinstance(default, int | float | tuple):
            out.append((f.name, isinstance(default, int) and not isinstance(default, bool)))
    return out


PROTOCOL_CASES = [
    (table, name, value)
    for table, cls in (("settle", Settle), ("measure", Measure), ("search", Search))
    for name, integer in _numeric_fields(cls)
    for value in (ABSURD_INTEGERS if integer else ABSURD)
] + [("protocol", "repeats", v) for v in ABSURD_INTEGERS] + [
    ("setpoints", "temperature_c", 1e308), ("setpoints", "temperature_c", -1e308),
    ("setpoints", "temperature_c", "{ start = 0, stop = 1, step = 1e-9 }"),
    ("measure", "ringdown_excite_tau", 1e308), ("measure", "sweep_points", 10**9),
    ("measure", "ringdown_record_tau", 1e12), ("settle", "poll_s", 1e308),
]  # fmt: skip


def _with(text: str, table: str, name: str, value: object) -> str:
    """The protocol `text` with `name = value` set in `[table]` (added, or replacing the line)."""
    line = f"{name} = {value}"
    if re.search(rf"^{name} = ", text, flags=re.M):
        return re.sub(rf"^{name} = .*$", line, text, flags=re.M)
    if f"[{table}]" in text:
        return text.replace(f"[{table}]\n", f"[{table}]\n{line}\n")
    return text + f"\n[{table}]\n{line}\n"


def _dry_run(tmp_path: Path, protocol: str, bench: Path = SIM) -> tuple[int, str]:
    path = tmp_path / "protocol.toml"
    path.write_text(protocol)
    before = sorted(tmp_path.rglob("*"))
    code, _, err = cli("run", path, "--bench", bench, "--out", tmp_path / "runs" / "x.h5", "--dry-run")
    assert sorted(tmp_path.rglob("*")) == before  # nothing created
    return code, err


@pytest.mark.parametrize(("table", "name", "value"), PROTOCOL_CASES, ids=lambda v: str(v)[:24])
def test_every_protocol_number_is_bounded(tmp_path, table, name, value):
    code, err = _dry_run(tmp_path, _with(TINY_PROTOCOL, table, name, value))
    assert one_line_error(code, err), err
    assert f"{table}.{name}" in err or (table == "protocol" and "plan would have" in err), err


def test_a_drive_above_the_bench_limit_is_caught_by_the_dry_run(tmp_path):
    code, err = _dry_run(tmp_path, _with(TINY_PROTOCOL, "measure", "drive_v", 2.0))
    assert one_line_error(code, err) and "lockin1: drive_v 2 is outside the limits [0.004, 1]" in err, err


BENCH_CASES = [
    ('time_scale = 1e308', "[bench]", "bench.time_scale"),
    ("seed = 99999999999999999999", "[bench]", "bench.seed"),
    ("timeout_s = 1e308", "[instruments.chamber]", "instruments.chamber.timeout_s"),
    ("baudrate = 1000000000", "[instruments.chamber]", "instruments.chamber.baudrate"),
    ("retry_attempts = 1000000000", "[instruments.chamber]", "instruments.chamber.retry_attempts"),
    ("retry_backoff_s = 1e308", "[instruments.chamber]", "instruments.chamber.retry_backoff_s"),
    ("ramp_step_s = 1e-300", "[instruments.chamber]", "instruments.chamber.ramp_step_s"),
    ("safe_temperature_c = nan", "[instruments.chamber]", "instruments.chamber.safe_temperature_c"),
    ("safe_temperature_c = 1e308", "[instruments.chamber]", "instruments.chamber.safe_temperature_c"),
    ("safe_temperature_c = 200", "[instruments.chamber]", "instruments.chamber.safe_temperature_c"),
    ('safe_temperature_c = "nan"', "[instruments.chamber]", "instruments.chamber.safe_temperature_c"),
    ("safe_target_pa = 5000.0", "[instruments.valve]", "instruments.valve.safe_target_pa"),
    ("slave = 1000000000", "[instruments.chamber]", "instruments.chamber.slave"),
    ("ramp_c_per_min = 1e-300", "[instruments.chamber.limits]", "instruments.chamber.limits.ramp_c_per_min"),
    ("ramp_c_per_min = 1e308", "[instruments.chamber.limits]", "instruments.chamber.limits.ramp_c_per_min"),
    ("temperature_c = [-45.0, 1e308]", "[instruments.chamber.limits]", "instruments.chamber.limits.temperature_c"),
    ("drive_v = [-5.0, 1e308]", "[instruments.lockin1.limits]", "instruments.lockin1.limits.drive_v"),
    ("frequency_hz = [1000.0, 1e308]", "[instruments.lockin1.limits]", "instruments.lockin1.limits.frequency_hz"),
    ("pressure_pa = [0.01, 1e308]", "[instruments.valve.limits]", "instruments.valve.limits.pressure_pa"),
    ("sealing_pressure_pa = 1e308", "[duts.gyro1]", "duts.gyro1.sealing_pressure_pa"),
    ("sealing_temperature_c = 1e308", "[duts.gyro1]", "duts.gyro1.sealing_temperature_c"),
]  # fmt: skip


@pytest.mark.parametrize(("line", "table", "field"), BENCH_CASES, ids=[c[0][:32] for c in BENCH_CASES])
def test_every_bench_number_is_bounded(tmp_path, line, table, field):
    text = SIM.read_text()
    key = line.split(" = ")[0]
    start = text.index(table + " ") if table + " " in text else text.index(table + "\n")
    end = text.find("\n[", start + 1)
    section = text[start:end]
    edited = (
        re.sub(rf"^{key} = .*$", line, section, flags=re.M)
        if re.search(rf"^{key} = ", section, re.M)
        else (section.replace("\n", f"\n{line}\n", 1))
    )
    bench = tmp_path / "bench.toml"
    bench.write_text(text[:start] + edited + text[end:])
    tomllib.loads(bench.read_text())  # still valid TOML: the value, not the syntax, is refused
    code, err = _dry_run(tmp_path, TINY_PROTOCOL, bench)
    assert one_line_error(code, err) and field in err, err
    code, _, err = cli("bench", "check", bench)
    assert one_line_error(code, err) and field in err, err


def _device_leaves() -> list[str]:
    doc = tomllib.loads((REPO / "data/devices/mcvg_2018.toml").read_text())
    out = []

    def walk(value: object, path: str) -> None:
        if path == "tolerances":  # its keys name other inputs; each tolerance is bounded with them (test below)
            return
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{path}.{k}" if path else k)
        elif isinstance(value, list):
            for i, v in enumerate(value):
                walk(v, f"{path}[{i}]")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out.append(path)

    walk(doc, "")
    return out


def _set_leaf(doc: dict, path: str, value: float) -> None:
    parts = [int(p) if p.isdigit() else p for p in re.split(r"\.|\[|\]\.?", path) if p != ""]
    target = doc
    for part in parts[:-1]:
        target = target[part]
    target[parts[-1]] = value


def _toml(value: object, prefix: str = "") -> str:
    """A minimal TOML writer for the device document (tables, arrays of tables, numbers, strings, lists)."""
    import json

    lines, tables = [], []
    for key, v in value.items():  # type: ignore[union-attr]
        if isinstance(v, dict):
            tables.append(_toml(v, f"{prefix}{key}."))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                tables.append(f"[[{prefix}{key}]]\n" + _toml(item).strip())
        else:
            lines.append(f"{key} = {json.dumps(v)}")
    head = f"[{prefix[:-1]}]\n" if prefix and lines else ""
    return head + "\n".join(lines) + "\n" + "\n".join(tables) + "\n"


@pytest.mark.filterwarnings("error::RuntimeWarning")  # not even computed with: no overflow on the way
@pytest.mark.parametrize("leaf", _device_leaves())
def test_every_device_number_is_bounded(tmp_path, leaf):
    for value in (1e308, -1e308):
        doc = tomllib.loads((REPO / "data/devices/mcvg_2018.toml").read_text())
        _set_leaf(doc, leaf, value)
        device = tmp_path / "device.toml"
        device.write_text(_toml(doc))
        code, _, err = cli("model", "budget", "--device", device, "--temperature", 20, "--pressure", 10)
        assert one_line_error(code, err), (leaf, value, err)


FIT_CSV_CASES = [
    ("frequency_hz,x,y\n-4000,1e-3,0\n-3999,2e-3,1e-3\n-3998,1e-3,0\n", "frequency_hz"),
    ("frequency_hz,x,y\n4000,1e308,0\n4001,1,1\n4002,1,0\n", "column x"),
    ("time_s,x,y\n0,1,0\n1e308,1,1\n2,1,0\n", "column time_s"),
]


@pytest.mark.parametrize(("text", "field"), FIT_CSV_CASES, ids=["negative f", "x 1e308", "t 1e308"])
def test_fit_csv_numbers_are_bounded(tmp_path, text, field):
    path = tmp_path / "data.csv"
    path.write_text(text)
    code, out, err = cli("fit", path, "--demod-hz", 4000)
    assert one_line_error(code, err) and field in err and out == "", err


@pytest.mark.parametrize("column", ["q", "temperature_c", "pressure_pa", "q_sigma"])
def test_measured_csv_numbers_are_bounded(tmp_path, column):
    row = {
        "device": "d",
        "temperature_c": "20",
        "pressure_pa": "10",
        "package": "sealed",
        "q": "40000",
        "q_sigma": "40",
    }
    row[column] = "1e308"
    path = tmp_path / "measured.csv"
    path.write_text(",".join(row) + "\n" + ",".join(row.values()) + "\n")
    code, _, err = cli("report", "--measured", path, "--device", REPO / "data/devices/mcvg_2018.toml", "--quiet")
    assert one_line_error(code, err) and column in err, err
