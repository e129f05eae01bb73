"""The abuse suite: what a careless or hostile user does to labq, and what must be left behind.

Every test here is marked `abuse` (run in CI by default; `-m "not abuse"` leaves them out). The cases
that sample (bit flips, cut points, kill times, signal phases) are seeded; `LABQ_ABUSE_FULL=1` runs
every sample instead of the CI subset. docs/reliability.md has the table of cases and results.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from abuse_support import REPO, TINY_PROTOCOL


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.abuse)


@pytest.fixture(scope="session")
def tiny_protocol(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("protocol") / "tiny.toml"
    path.write_text(TINY_PROTOCOL)
    return path


@pytest.fixture(scope="session")
def pristine_run(tmp_path_factory: pytest.TempPathFactory, tiny_protocol: Path) -> Path:
    """A finished two-point run of the tiny protocol (made once; copy it with `run_copy`)."""
    from labq.protocol import load_protocol
    from labq.runner import execute, prepare

    out = tmp_path_factory.mktemp("pristine") / "run.h5"
    summary = execute(
        prepare(load_protocol(tiny_protocol), REPO / "data/benches/sim.toml", seed=5), out, handle_signals=False
    )
    assert summary.completed == 2 and not summary.stopped
    return out


@pytest.fixture
def run_copy(pristine_run: Path, tmp_path: Path) -> Callable[[str], Path]:
    """`run_copy("name.h5")`: a fresh copy of the pristine run in this test's directory."""

    def copy(name: str = "run.h5") -> Path:
        target = tmp_path / name
        shutil.copyfile(pristine_run, target)
        return target

    return copy
