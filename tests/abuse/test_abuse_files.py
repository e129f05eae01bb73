"""Damaged, cut, foreign and read-only run files through every command that reads one: a wrong value is
never shown as ok, a file is never renamed or replaced without saying so, and what the committed count
and the checksums prove intact is recovered."""

from __future__ import annotations

import csv
import json
import os
import random
import stat
from pathlib import Path

import h5py
import numpy as np
import pytest
from abuse_support import FULL, cli, digest, isolated, labq, one_line_error

from labq.store import open_run

FLIPS = 400 if FULL else 16  # random bits anywhere in the file ...
CUTS = 60 if FULL else 6  # ... and cut points, seeded


def _summary(path: Path, *flags: str) -> tuple[int, dict | None, str]:
    code, out, err = cli("show", path, "--json", *flags)
    return code, (json.loads(out) if out else None), err


def _exported(path: Path, directory: Path) -> tuple[int, dict[int, dict], str]:
    code, _, err = cli("export", path, "--csv", directory)
    rows = {}
    if (directory / "points.csv").exists():
        with open(directory / "points.csv", newline="") as fh:
            rows = {int(r["index"]): r for r in csv.DictReader(fh)}
    return code, rows, err


def _report_points(path: Path, directory: Path) -> tuple[int, list, str]:
    target = directory / "report.json"
    code, _, err = cli("report", path, "--json", target, "--quiet", "--fit", "none")
    points = json.loads(target.read_text())["points"] if code == 0 else []
    return code, [(p["device"], p["temperature_c"], p["q_measured"], p["q_sigma"]) for p in points], err


def _every_command(path: str, work: str) -> dict:
    """What every reading command shows of the file at `path` (run in a forked child)."""
    path_, work_ = Path(path), Path(work)
    out: dict = {}
    for key, flags in (("show", ()), ("verify", ("--verify",))):
        code, doc, err = _summary(path_, *flags)
        out[key] = {"code": code, "doc": doc, "err": err}
    code, rows, err = _exported(path_, work_ / "csv")
    out["export"] = {"code": code, "rows": rows, "err": err}
    out["fit"] = {}
    for index in (0, 1):
        code, text, err = cli("fit", path_, "--point", index)
        out["fit"][str(index)] = {"code": code, "text": text, "err": err}
    code, points, err = _report_points(path_, work_)
    out["report"] = {"code": code, "points": points, "err": err}
    return out


@pytest.fixture(scope="module")
def pristine_view(pristine_run, tmp_path_factory):
    work = tmp_path_factory.mktemp("pristine_view")
    view = isolated(_every_command, str(pristine_run), str(work))["ok"]
    assert view["show"]["code"] == 0 and view["verify"]["code"] == 0 and view["export"]["code"] == 0
    assert len(view["show"]["doc"]["points"]) == 2 and view["report"]["code"] == 0
    return view


def _assert_nothing_wrong_shown_as_ok(view: dict, pristine: dict) -> None:
    """Every value any command presents equals the intact file's; a command that cannot read says so in
    one line (exit 2), or leaves the damaged points out and says so (exit 1)."""
    good = {p["index"]: p for p in pristine["show"]["doc"]["points"]}
    for key in ("show", "verify"):
        result = view[key]
        if result["code"] == 2:
            assert one_line_error(2, result["err"]), result["err"]
            continue
        doc = result["doc"]
        assert result["code"] == (1 if doc["run"]["integrity"]["damaged"] else 0), result
        assert "Traceback" not in result["err"]
        for p in doc["points"]:
            if p["status"] == "damaged":
                continue
            assert p == good.get(p["index"]), (key, p)  # no phantom point, no changed value
    export = view["export"]
    assert export["code"] in (0, 1, 2) and "Traceback" not in export["err"], export["err"]
    for index, row in export["rows"].items():
        assert row == pristine["export"]["rows"][str(index)], row
    for index, fit in view["fit"].items():
        if fit["code"] == 0:
            assert fit["text"] == pristine["fit"][index]["text"]
        else:
            assert one_line_error(fit["code"], fit["err"]), fit["err"]
    report = view["report"]
    if report["code"] == 0:
        assert set(map(tuple, report["points"])) <= set(map(tuple, pristine["report"]["points"]))
    else:
        assert one_line_error(report["code"], report["err"]), report["err"]


def _flip(path: Path, bit: int) -> None:
    with open(path, "r+b") as fh:
        fh.seek(bit // 8)
        byte = fh.read(1)[0]
        fh.seek(bit // 8)
        fh.write(bytes([byte ^ (1 << bit % 8)]))


def _targeted_bits(path: Path) -> list[int]:
    """Bits inside what the points own: each summary row's q and status, each fit's q, the texts."""
    bits = []
    with h5py.File(path, "r") as f:
        points, fits = f["points"], f["fits"]
        row0 = points.id.get_chunk_info(0).byte_offset
        for row in range(2):
            for name in ("q", "status", "index", "fit_offset", "crc32", "summary_crc32"):
                bits.append(8 * (row0 + row * points.dtype.itemsize + points.dtype.fields[name][1]) + 3)
        fit0 = fits.id.get_chunk_info(0).byte_offset
        bits.append(8 * (fit0 + fits.dtype.fields["q"][1] + 6) + 1)
        bits.append(8 * (f["text"].id.get_chunk_info(0).byte_offset + 20) + 2)
    return bits


def test_flipped_bits_never_show_a_wrong_value_as_ok(pristine_run, pristine_view, tmp_path):
    size_bits = pristine_run.stat().st_size * 8
    rng = random.Random(15)
    bits = _targeted_bits(pristine_run) + [rng.randrange(size_bits) for _ in range(FLIPS)]
    caught = 0
    for k, bit in enumerate(bits):
        work = tmp_path / f"flip{k}"
        work.mkdir()
        damaged = work / "run.h5"
        damaged.write_bytes(pristine_run.read_bytes())
        _flip(damaged, bit)
        view = isolated(_every_command, str(damaged), str(work))
        assert "ok" in view, (bit, view)  # no crash, no exception escaping the CLI
        _assert_nothing_wrong_shown_as_ok(view["ok"], pristine_view)
        caught += view["ok"]["show"]["code"] != 0 or view["ok"]["verify"]["code"] != 0
    assert caught >= 12  # at least every targeted bit was noticed, not only harmlessly absorbed


def test_the_flip_of_the_issue_is_caught_and_the_fits_table_agrees(pristine_run, tmp_path):
    damaged = tmp_path / "run.h5"
    damaged.write_bytes(pristine_run.read_bytes())
    with h5py.File(damaged, "r") as f:
        points = f["points"]
        at = points.id.get_chunk_info(0).byte_offset + points.dtype.fields["q"][1] + 6
    _flip(damaged, 8 * at + 3)  # Q's exponent-near mantissa bits: Q changes by ~40 %, as in the audit
    code, doc, err = _summary(damaged)
    assert code == 1 and "point 0" in err and "does not match its checksum" in err
    assert [p["index"] for p in doc["points"]] == [1]  # point 0 is not shown at all, let alone as ok
    code, _, err = cli("fit", damaged, "--point", 0)
    assert one_line_error(code, err) and "damaged" in err


def test_cutting_the_last_byte_loses_nothing(pristine_run, pristine_view, tmp_path):
    cut = tmp_path / "run.h5"
    cut.write_bytes(pristine_run.read_bytes()[:-1])
    code, doc, err = _summary(cut)
    assert code == 0 and "cut short by 1 bytes" in err
    assert doc["points"] == pristine_view["show"]["doc"]["points"]  # every point recovered
    before = digest(cut)
    code, out, err = labq("run", "--resume", cut)  # every point is intact: complete, nothing touched
    assert code == 0 and "complete" in out, err
    assert digest(cut) == before and sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


def test_cut_files_show_only_what_is_intact(pristine_run, pristine_view, tmp_path, monkeypatch):
    import labq.store.runfile as runfile

    monkeypatch.setattr(runfile, "PROBE_TIMEOUT_S", 3.0)  # a cut HDF5 loops on is refused sooner
    size = pristine_run.stat().st_size
    rng = random.Random(16)
    cuts = [size - 4096, size // 2, 4096, 512] + [rng.randrange(1, size) for _ in range(CUTS)]
    for k, keep in enumerate(cuts):
        work = tmp_path / f"cut{k}"
        work.mkdir()
        cut = work / "run.h5"
        cut.write_bytes(pristine_run.read_bytes()[:keep])
        view = isolated(_every_command, str(cut), str(work))
        assert "ok" in view, (keep, view)
        _assert_nothing_wrong_shown_as_ok(view["ok"], pristine_view)


def _foreign_hdf5(path: Path) -> None:
    with h5py.File(path, "w") as f:
        f["data"] = np.arange(3)


def _labq_format_only(path: Path) -> None:
    with h5py.File(path, "w") as f:
        f.attrs["labq_format"] = "labq-run"
        f.attrs["schema_version"] = 2


FOREIGN = {
    "text": lambda p: p.write_text("index,q\n0,5000\n"),
    "empty": lambda p: p.write_bytes(b""),
    "random bytes": lambda p: p.write_bytes(random.Random(3).randbytes(70_000)),
    "HDF5 signature then junk": lambda p: p.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 40),
    "foreign HDF5": _foreign_hdf5,
    "labq attributes, nothing else": _labq_format_only,
}


@pytest.mark.parametrize("kind", list(FOREIGN))
def test_foreign_and_non_hdf5_files_through_every_command(tmp_path, kind):
    path = tmp_path / "run.h5"
    FOREIGN[kind](path)
    before = digest(path)
    commands = [
        ("show", path),
        ("show", path, "--verify", "--json"),
        ("export", path, "--csv", tmp_path / "x"),
        ("export", path, "--touchstone", tmp_path / "y"),
        ("fit", path, "--point", 0),
        ("report", path, "--quiet"),
        ("run", "--resume", path),
    ]
    for args in commands:
        result = isolated(cli, *args)
        assert "ok" in result, (args, result)
        code, _out, err = result["ok"]
        assert one_line_error(code, err), (args, err)
    assert digest(path) == before  # untouched, not renamed, nothing beside it
    assert sorted(p.name for p in tmp_path.iterdir() if p.name not in ("x", "y")) == ["run.h5"]


def _partial(pristine: Path, target: Path) -> Path:
    """A copy of the pristine run whose plan has a third point still to measure."""
    from dataclasses import replace

    from labq.store import RunWriter

    run = open_run(pristine)
    third = {**run.metadata.plan[-1], "index": 2, "temperature_c_set": 24.0}
    with RunWriter.create(target, replace(run.metadata, plan=[*run.metadata.plan, third])) as w:
        for index in (0, 1):
            w.append(run.point(index), _stored_utc=run.stored_utc(index))
    return target


def test_resume_of_a_read_only_partial_file_refuses_and_touches_nothing(pristine_run, tmp_path):
    path = _partial(pristine_run, tmp_path / "run.h5")
    path.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    before, mtime = digest(path), path.stat().st_mtime_ns
    code, _, err = labq("run", "--resume", path)
    assert one_line_error(code, err) and "read-only" in err, err
    assert digest(path) == before and path.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]  # no damaged-... copy, no new file


def test_resume_of_a_finished_run_opens_no_bench_and_adds_no_session(run_copy, monkeypatch):
    import labq.bench

    path = run_copy()
    before = digest(path)

    def no_bench(*_args, **_kwargs):
        raise AssertionError("the bench was opened")

    monkeypatch.setattr(labq.bench, "open_bench", no_bench)
    code, out, err = cli("run", "--resume", path)
    assert code == 0 and "complete" in out and "nothing to do" in out, err
    assert digest(path) == before and list(open_run(path).sessions["kind"]) == ["create"]
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.h5"]


def test_resume_after_a_repair_says_so(run_copy, monkeypatch):
    import labq.store.writer as writer

    path = run_copy()
    prepared = _partial(path, path.with_name("partial.h5"))
    real_open = writer.RunWriter._open.__func__
    calls = []

    def fail_once(cls, *args, **kwargs):  # the file cannot be reopened for writing, once
        calls.append(1)
        if len(calls) == 1:
            raise writer._ReopenFailed(str(prepared), "cannot open for writing: simulated damage")
        return real_open(cls, *args, **kwargs)

    monkeypatch.setattr(writer.RunWriter, "_open", classmethod(fail_once))
    code, _, err = cli("run", "--resume", prepared, "--quiet")
    assert code == 0, err
    assert "could not be reopened for writing" in err and "the original is kept as" in err
    kept = list(path.parent.glob("partial.damaged-*.h5"))
    assert len(kept) == 1 and str(kept[0]) in err
    assert sorted(open_run(prepared).completed) == [0, 1, 2]


def _can_mount_tmpfs(directory: Path) -> bool:
    if os.geteuid() != 0:
        return False
    return os.system(f"mount -t tmpfs -o size=64k tmpfs {directory} 2>/dev/null") == 0 and not os.system(
        f"umount {directory}"
    )


@pytest.fixture
def small_disk(tmp_path):
    """`small_disk(size)`: a directory on a tmpfs of `size` bytes, or (where this user cannot mount) a
    plain directory whose free space labq is told is `size` (the fake ENOSPC: the preflight check)."""
    mounted: list[Path] = []
    mount_point = tmp_path / "probe"
    mount_point.mkdir()
    real = _can_mount_tmpfs(mount_point) and os.environ.get("LABQ_ABUSE_FAKE_ENOSPC") != "1"
    patch = pytest.MonkeyPatch()

    def make(size: int) -> Path:
        directory = tmp_path / f"disk{len(mounted)}"
        directory.mkdir()
        if real:
            assert os.system(f"mount -t tmpfs -o size={size} tmpfs {directory}") == 0
            mounted.append(directory)
        else:
            from labq.store import image

            patch.setattr(image, "free_bytes", lambda _d: size)
        return directory

    make.real = real  # type: ignore[attr-defined]
    yield make
    patch.undo()
    for directory in mounted:
        os.system(f"umount {directory}")


@pytest.mark.parametrize("size", [4096, 64 * 1024])  # 4 KiB: HDF5 writing there itself crashed (SIGSEGV)
def test_disk_full_at_creation_leaves_nothing(small_disk, tiny_protocol, size):
    disk = small_disk(size)
    out = disk / "a.h5"
    code, _, err = (labq if small_disk.real else cli)("run", tiny_protocol, "--out", out, "--quiet")
    assert one_line_error(code, err) and "No space left on device" in err, err
    assert list(disk.iterdir()) == []  # no a.h5, no a.h5.creating, no lock


def test_disk_full_mid_run_keeps_every_committed_point_and_resumes(
    small_disk, tiny_protocol, pristine_run, tmp_path, monkeypatch
):
    from labq.store import image

    if small_disk.real:  # room for the new file (its written blocks and the writer's spare MiB), not a point more
        first_bytes = image.new_file_image(open_run(pristine_run).metadata, [None])
        disk = small_disk(image.nonzero_bytes(first_bytes) + image.SPACE_MARGIN_BYTES + 4096)  # one page
        code, _, err = labq("run", tiny_protocol, "--out", disk / "a.h5", "--quiet")
    else:
        disk = small_disk(1 << 40)
        free = iter([1 << 40])  # the new file fits (the first look), then the disk is full
        monkeypatch.setattr(image, "free_bytes", lambda _directory: next(free, 0))
        code, _, err = cli("run", tiny_protocol, "--out", disk / "a.h5", "--quiet")
        monkeypatch.undo()
    assert one_line_error(code, err) and "writing point 0 failed: No space left on device" in err, err
    assert _left_behind(disk) == ["a.h5"]
    moved = tmp_path / "moved.h5"  # space freed: the file moves to a bigger disk and is resumed
    moved.write_bytes((disk / "a.h5").read_bytes())
    assert open_run(moved).completed == frozenset()
    code, _, err = labq("run", "--resume", moved, "--quiet")
    assert code == 0, err
    assert sorted(open_run(moved).completed) == [0, 1] and open_run(moved).verify() == []


def test_disk_full_inside_hdf5_gives_the_reason_and_a_readable_file(small_disk, tmp_path):
    if not small_disk.real:
        pytest.skip("needs a real small disk (mount -t tmpfs): HDF5's own write must fail")
    disk = small_disk(2 * 1024 * 1024)
    script = tmp_path / "fill.py"
    script.write_text(f"""
import sys
sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})
from store_kill_writer import sample_metadata, sample_point
import labq.store.image as image
image.free_bytes = lambda directory: 1 << 62   # no preflight: HDF5 meets the full disk itself
from labq.errors import LabqError
from labq.store import RunWriter
n = 0
try:
    with RunWriter.create(sys.argv[1], sample_metadata()) as w:
        for i in range(50):
            w.append(sample_point(i)); n += 1
except LabqError as exc:
    print(exc, file=sys.stderr)
print(n)
""")
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(script), str(disk / "a.h5")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr  # no crash of the HDF5 library
    assert "No space left on device" in proc.stderr and "Traceback" not in proc.stderr
    committed = int(proc.stdout)
    run = open_run(disk / "a.h5")
    assert sorted(run.completed) == list(range(committed)) and run.verify() == []


def _left_behind(folder):
    """The files a run left in `folder`, but for its status file (RUN.h5.status.json, for watchers)."""
    return sorted(p.name for p in folder.iterdir() if not p.name.endswith(".status.json"))
