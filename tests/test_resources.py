"""Built-in files by name, the one resolver of file names, `labq init` and `labq --version`."""

from __future__ import annotations

from pathlib import Path

import pytest

from labq.bench import load_bench
from labq.errors import InputError
from labq.protocol import load_protocol
from labq.resources import builtin, builtin_names, locate

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """Work from an empty folder, where no repository-relative path exists."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_built_in_names_are_the_repositorys_files():
    folders = {
        "device": "data/devices",
        "bench": "data/benches",
        "protocol": "protocols",
        "reference": "data/reference",
    }
    for kind, folder in folders.items():
        on_disk = sorted(p.stem for p in (REPO / folder).iterdir() if p.suffix in (".toml", ".csv"))
        assert builtin_names(kind) == on_disk and on_disk, kind


@pytest.mark.parametrize("name", ["sim", "sim.toml", "data/benches/sim.toml"])
def test_a_built_in_bench_is_found_by_any_of_its_names_from_anywhere(elsewhere, name):
    assert locate(name, "bench").read_bytes() == (REPO / "data/benches/sim.toml").read_bytes()
    assert load_bench(name).instruments["chamber"].driver == "watlow_f4"


@pytest.mark.parametrize(
    ("name", "kind"),
    [("data/devices/mcvg_2018.toml", "bench"), ("../sim", "bench"), ("sim", None), ("protocols/sim.toml", "bench")],
)
def test_a_name_is_built_in_only_in_its_own_kind_and_folder(elsewhere, name, kind):
    assert locate(name, kind) == Path(name)  # not found: reading it says so
    assert kind is None or builtin(kind, name) is None


def test_a_path_that_exists_wins_over_the_built_in_of_that_name(elsewhere):
    mine = elsewhere / "protocols" / "quick_demo.toml"
    mine.parent.mkdir()
    text = (REPO / "protocols/quick_demo.toml").read_text(encoding="utf-8")
    mine.write_text(text.replace('name = "quick_demo"', 'name = "my_quick_demo"', 1), encoding="utf-8")
    assert 'name = "quick_demo"' in text
    assert load_protocol("protocols/quick_demo.toml").name == "my_quick_demo"
    assert load_protocol("quick_demo").name == "quick_demo"  # a bare name is no path here: the built-in


@pytest.mark.parametrize(
    ("args", "kind"),
    [
        (["run", "no_such_protocol", "--dry-run"], "protocol"),
        (["run", "quick_demo", "--bench", "no_such_bench", "--dry-run"], "bench"),
        (["bench", "check", "no_such_bench"], "bench"),
        (["model", "budget", "--device", "no_such_device", "--pressure", "10"], "device"),
        (["report", "--measured", "no_such_table"], "reference"),
    ],
)
def test_an_unknown_name_is_one_line_listing_the_built_in_ones(elsewhere, run_cli, args, kind):
    code, _out, err = run_cli(*args)
    assert code == 2
    assert err.count("\n") == 1 and "no such file" in err, err
    assert f"built-in {kind} (built-in: {', '.join(builtin_names(kind))})" in err


def test_built_in_names_work_on_the_command_line(elsewhere, run_cli):
    code, out, err = run_cli("model", "budget", "--device", "mcvg_2018", "--temperature", 20, "--pressure", 10)
    assert code == 0 and "241000" in out, err
    code, out, err = run_cli("run", "paper_2018_pressure", "--bench", "sim", "--dry-run")
    assert code == 0 and "on sim" in out, err


def test_a_bench_finds_its_device_files_beside_it_first(tmp_path, monkeypatch):
    lab = tmp_path / "lab"
    lab.mkdir()
    device = (REPO / "data/devices/mcvg_2018.toml").read_text(encoding="utf-8")
    (lab / "mcvg_2018.toml").write_text(device.replace("density_kg_m3 = 2329.0", "density_kg_m3 = -1.0"))
    text = (REPO / "data/benches/sim.toml").read_text(encoding="utf-8")
    (lab / "sim.toml").write_text(text.replace('"data/devices/mcvg_2018.toml"', '"mcvg_2018.toml"'))
    monkeypatch.chdir(tmp_path)  # the working directory has no mcvg_2018.toml, and the built-in would be good
    with pytest.raises(InputError, match=r"lab/mcvg_2018.toml: material.density_kg_m3: must be > 0"):
        load_bench("lab/sim.toml")


def test_init_writes_a_lab_that_checks_and_never_overwrites(tmp_path, run_cli):
    folder = tmp_path / "my lab"
    code, out, err = run_cli("init", folder)
    assert code == 0, err
    written = sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
    protocols = [f"protocols/{n}.toml" for n in builtin_names("protocol")]
    assert written == sorted(["lab.toml", "sim.toml", "devices/mcvg_2018.toml", *protocols])
    example = (REPO / "data/benches/example_lab.toml").read_text(encoding="utf-8")
    assert (folder / "lab.toml").read_text() == example.replace('"data/devices/', '"devices/')
    assert load_bench(folder / "sim.toml").duts["gyro1"].device_file == folder / "devices/mcvg_2018.toml"

    code, out, err = run_cli("bench", "check", folder / "sim.toml")
    assert code == 0, out + err
    code, out, err = run_cli("run", folder / "protocols/quick_demo.toml", "--bench", folder / "sim.toml", "--dry-run")
    assert code == 0, err

    (folder / "protocols/quick_demo.toml").unlink()
    (folder / "lab.toml").write_text("# mine\n")
    code, out, err = run_cli("init", folder)
    assert code == 2 and err.count("\n") == 1 and "exists already" in err, err
    assert not (folder / "protocols/quick_demo.toml").exists()  # nothing written, not even a missing file
    assert (folder / "lab.toml").read_text() == "# mine\n"


def test_version_is_the_distributions(run_cli):
    from importlib.metadata import version

    import labq

    code, out, _err = run_cli("--version")
    assert code == 0 and out == f"labq {labq.__version__}\n"
    assert version("labq") == labq.__version__
