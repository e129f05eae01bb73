"""The dependency rule of docs/architecture.md, checked on the source: who may import whom, who reads what."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# The design card keeps these folders at the top of the repository; they install as labq.drivers etc.
FOLDERS = {"labq.drivers": "drivers", "labq.sim_instruments": "sim_instruments"}


def folder_of(package: str) -> Path:
    """The source folder of a dotted package name."""
    for name, folder in FOLDERS.items():
        if package == name or package.startswith(name + "."):
            return ROOT / folder / package[len(name) + 1 :].replace(".", "/")
    return ROOT / package.replace(".", "/")


def imports_of(package: str) -> dict[str, set[str]]:
    """Every module of `package` -> the top-level-qualified names it imports (at any depth)."""
    out: dict[str, set[str]] = {}
    folder = folder_of(package)
    assert folder.is_dir(), f"{package}: no source folder {folder} (a rule over no file checks nothing)"
    for path in folder.rglob("*.py"):
        names: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module)
                names.update(f"{node.module}.{alias.name}" for alias in node.names)  # `from labq import x`
        out[str(path.relative_to(ROOT))] = names
    return out


def offenders(package: str, forbidden: tuple[str, ...]) -> list[str]:
    return [
        f"{module} imports {name}"
        for module, names in imports_of(package).items()
        for name in sorted(names)
        if name.startswith(forbidden)
    ]


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("labq.drivers", ("labq.sim_instruments",)),  # drivers and emulators meet only on the wire
        ("labq.sim_instruments", ("labq.drivers",)),
        ("labq.runner", ("labq.drivers", "labq.sim_instruments", "labq.bench.simulation")),  # roles only
        ("labq.model", ("labq.fit", "labq.store", "labq.runner", "labq.bench", "labq.drivers", "labq.sim_instruments")),
        ("labq.fit", ("labq.runner", "labq.bench", "labq.drivers", "labq.sim_instruments")),
        ("labq.store", ("labq.runner", "labq.bench", "labq.drivers", "labq.sim_instruments", "labq.fit")),
        # the report reads a run's recorded bench with the bench parser (see the test below), never opens it
        ("labq.report", ("labq.runner", "labq.drivers", "labq.sim_instruments")),
        # the watch page only reads: the run file, the runner's published status, the recorded bench text
        (
            "labq.watch",
            (
                "labq.drivers",
                "labq.sim_instruments",
                "labq.bench.live",
                "labq.bench.simulation",
                "labq.runner.engine",
                "labq.runner.session",
                "labq.store.writer",
            ),
        ),
    ],
)
def test_dependency_rule(package, forbidden):
    assert offenders(package, forbidden) == []


def importers(package: str, imported: str) -> set[str]:
    """The modules of `package` that import `imported` (or anything inside it)."""
    inside = imported + "."
    return {m for m, names in imports_of(package).items() if any(n == imported or n.startswith(inside) for n in names)}


def test_only_the_bench_simulation_module_and_sim_serve_import_the_simulated_lab():
    allowed = {"labq/bench/simulation.py", "labq/cli/sim.py"}
    assert importers("labq", "labq.sim_instruments") - allowed == set()
    assert importers("labq.drivers", "labq.sim_instruments") == set()


def test_only_the_bench_imports_the_drivers():
    """`labq.bench` alone knows which driver is behind a role (so it alone imports drivers and the lab)."""
    assert {m for m in importers("labq", "labq.drivers") if not m.startswith("labq/bench/")} == set()


# Attribute names that belong to the simulated lab or to a link, not to a role.
SIMULATION_INTERNALS = ("lab", "hidden", "emulators", "link", "faults")
ATTRIBUTE_CALLS = ("getattr", "hasattr", "setattr", "delattr")


def simulation_reach(source: str, module: str) -> list[str]:
    """Every `x.lab`-like attribute access, or `getattr(x, "lab")`-like call, in `source`."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr in SIMULATION_INTERNALS:
            found.append(f"{module}:{node.lineno}: .{node.attr}")
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in ATTRIBUTE_CALLS
            and len(node.args) >= 2
            and isinstance(node.args[1], ast.Constant)
            and node.args[1].value in SIMULATION_INTERNALS
        ):
            found.append(f"{module}:{node.lineno}: {node.func.id}(..., {node.args[1].value!r})")
    return found


def test_the_runner_touches_no_simulation_internals():
    """The runner asks the bench for `truth(dut, mode)` and `fault_count()`; it never reads the lab or links."""
    modules = sorted(folder_of("labq.runner").rglob("*.py"))
    found = [hit for path in modules for hit in simulation_reach(path.read_text(encoding="utf-8"), path.name)]
    assert found == []


# How labq/runner/engine.py read the truth and the retries before the bench offered them.
OLD_ENGINE = """
def _truth(self, point):
    lab = getattr(self.bench, "lab", None)
    if lab is None:
        return None
    hidden = lab.duts[point.dut].hidden
    return {"air_scale": float(hidden.air_scale)}

def _fault_count(self):
    return sum(len(i.link.faults) for i in self.bench.instruments.values())
"""


def test_the_simulation_reach_check_catches_the_old_engine():
    found = set(simulation_reach(OLD_ENGINE, "engine.py"))
    assert found == {
        "engine.py:3: getattr(..., 'lab')",
        "engine.py:6: .hidden",
        "engine.py:10: .link",
        "engine.py:10: .faults",
    }


def test_the_report_takes_only_the_bench_parser():
    """One reader of bench files: the report asks `labq.bench` to parse a recorded bench, nothing more."""
    taken = set()
    for path in folder_of("labq.report").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("labq.bench"):
                taken.update(f"{node.module}.{alias.name}" for alias in node.names)
            elif isinstance(node, ast.Import):
                taken.update(a.name for a in node.names if a.name.startswith("labq.bench"))
    assert taken <= {"labq.bench.parse_bench", "labq.bench.load_bench"}
