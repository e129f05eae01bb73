"""The distribution: `python -m build` makes an sdist and a wheel; the wheel holds the package, its
built-in files and nothing else; an installed labq claims no top-level name but `labq` and the pyvisa
shim, and finds its built-in files even zipped.

Building needs the `build` package and setuptools (the dev extras), no network. The installed and the
zipped copies run in fresh interpreters started with `-S`, so the editable install of this checkout
(a path hook set up by a .pth file) cannot answer for them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# repository folder -> where its files are in the wheel (setup.py)
LAYOUT = {
    "labq": "labq",
    "drivers": "labq/drivers",
    "sim_instruments": "labq/sim_instruments",
    "data": "labq/data",
    "protocols": "labq/protocols",
}
SHIPPED = ("*.py", "*.toml", "*.csv")


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(REPO)],
        check=True,
        capture_output=True,
        text=True,
    )
    return out


@pytest.fixture(scope="module")
def wheel(dist) -> Path:
    (whl,) = dist.glob("labq-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel installed (without its dependencies) into a folder of its own."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
        text=True,
    )
    return target


def fresh_python(code: str, path: list[Path], cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """Run `code` in a new interpreter that imports only from `path`, then the environment's own
    site-packages (for numpy and the rest) without its .pth files."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([*map(str, path), sysconfig.get_paths()["purelib"]])}
    cmd = [sys.executable, "-S", "-c", code, *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_build_makes_an_sdist_and_a_wheel(dist):
    assert sorted(p.suffix for p in dist.iterdir()) == [".gz", ".whl"]


def test_the_wheel_holds_every_shipped_file_and_no_test_or_benchmark(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {
        f"{LAYOUT[folder]}/{p.relative_to(REPO / folder).as_posix()}"
        for folder in LAYOUT
        for pattern in SHIPPED
        for p in (REPO / folder).rglob(pattern)
        if "__pycache__" not in p.parts
    }
    assert {"labq/data/benches/sim.toml", "labq/protocols/quick_demo.toml", "labq/drivers/srs_sr830.py"} <= expected
    assert expected - names == set()
    info = {n for n in names if n.split("/")[0].endswith(".dist-info")}
    assert names - expected - info == {"pyvisa_labq.py"}
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/")) or "/test_" in n or "conftest" in n]


def test_an_installed_labq_claims_no_other_top_level_name(installed, tmp_path):
    code = """if True:
        import json, importlib.metadata as md
        import labq, labq.resources
        dist = md.distribution("labq")
        files = [f for f in dist.files if not f.parts[0].endswith(".dist-info") and f.parts[0] not in ("..", "bin")]
        # the importable name of each: a package folder, a module, or a module's __pycache__/NAME.TAG.pyc
        names = {f.parts[1].split(".")[0] if f.parts[0] == "__pycache__" else f.parts[0].removesuffix(".py")
                 for f in files}
        print(json.dumps({
            "labq": labq.__file__,
            "sim": str(labq.resources.builtin("bench", "sim")),
            "top_level": dist.read_text("top_level.txt").split(),
            "from_record": sorted(names),
        }))
    """
    result = fresh_python(code, [installed], tmp_path)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout)
    assert found["labq"].startswith(str(installed)) and found["sim"].startswith(str(installed))
    assert found["top_level"] == found["from_record"] == ["labq", "pyvisa_labq"]


@pytest.fixture(scope="module")
def zipped(installed, tmp_path_factory) -> Path:
    """The installed package and the shim, zipped, as a zipapp or an embedded Python would carry them."""
    archive = tmp_path_factory.mktemp("zip") / "labq.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for p in sorted(installed.rglob("*")):
            top = p.relative_to(installed).parts[0]
            if p.is_file() and (top in ("labq", "pyvisa_labq.py")) and "__pycache__" not in p.parts:
                z.write(p, p.relative_to(installed).as_posix())
    return archive


RUN_CLI = """if True:
    import sys, zipfile, labq.resources
    file = labq.resources.builtin("bench", "sim")
    assert isinstance(file, zipfile.Path), file   # read out of the zip, not from a folder on disk
    from labq.cli import main
    main(sys.argv[1:])
"""


@pytest.mark.parametrize(
    "args",
    [
        ["bench", "check", "sim"],  # a built-in bench, its device references, the "@labq" pyvisa shim
        ["run", "protocols/quick_demo.toml", "--bench", "data/benches/sim.toml", "--dry-run"],
        ["model", "budget", "--device", "mcvg_2018", "--pressure", "10", "--json"],
        ["init", "lab"],
    ],
)
def test_a_zipped_install_finds_its_built_in_files(zipped, tmp_path, args):
    result = fresh_python(RUN_CLI, [zipped], tmp_path, *args)
    assert result.returncode == 0, result.stdout + result.stderr
    if args[0] == "init":
        result = fresh_python(RUN_CLI, [zipped], tmp_path, "bench", "check", "lab/sim.toml")
        assert result.returncode == 0, result.stdout + result.stderr
