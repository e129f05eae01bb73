"""`labq fit FILE`: CSV input, the --json keys, one-line errors naming the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labq.fit import FitResult
from labq.fit import synthetic as syn

JSON_KEYS = {"method", "f0_hz", "f0_sigma_hz", "q", "q_sigma", "chi2_red", "n", "flags"}


def _write(path, header, a, z):
    rows = "\n".join(f"{x:.12g},{v.real:.12g},{v.imag:.12g}" for x, v in zip(a, z, strict=True))
    path.write_text(f"{header}\n{rows}\n")
    return path


@pytest.fixture
def sweep_csv(tmp_path):
    f, z, _ = syn.sweep(q=2e4, snr=500, points=81, span_linewidths=3, feedthrough=0.2, rng=np.random.default_rng(1))
    return _write(tmp_path / "sweep.csv", "frequency_hz,x,y", f, z[0])


@pytest.fixture
def ringdown_csv(tmp_path):
    t, z, truth = syn.ringdown(q=2e4, snr=500, samples=400, residual_fraction=0.02, rng=np.random.default_rng(2))
    return _write(tmp_path / "ringdown.csv", "time_s,x,y", t, z[0]), truth


@pytest.mark.parametrize("method", ["auto", "lorentzian", "bandwidth", "phase"])
def test_sweep_json_has_the_issue_keys(run_cli, sweep_csv, method):
    code, out, err = run_cli("fit", sweep_csv, "--method", method, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc) == JSON_KEYS
    assert doc["method"] == ("lorentzian" if method == "auto" else method)
    assert doc["n"] == 81 and isinstance(doc["flags"], list)
    assert abs(doc["q"] / 2e4 - 1) < (0.15 if method == "bandwidth" else 0.02)


def test_ringdown_needs_demod_and_then_fits(run_cli, ringdown_csv):
    path, truth = ringdown_csv
    code, _, err = run_cli("fit", path)
    assert code == 2 and err.count("\n") == 1 and "--demod-hz" in err and str(path) in err
    code, out, err = run_cli("fit", path, "--demod-hz", truth.demod_hz, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["method"] == "ringdown" and abs(doc["q"] / 2e4 - 1) < 4 * doc["q_sigma"] / 2e4
    assert abs(doc["f0_hz"] - truth.f0_hz) < 4 * doc["f0_sigma_hz"]


def test_table_output(run_cli, sweep_csv):
    code, out, _ = run_cli("fit", sweep_csv)
    assert code == 0
    assert out.splitlines()[0].split() == ["method", "lorentzian"] and "±" in out and "flags" in out


def test_method_kind_mismatch_is_one_line(run_cli, ringdown_csv, sweep_csv):
    path, _ = ringdown_csv
    code, _, err = run_cli("fit", path, "--demod-hz", "4000", "--method", "phase")
    assert code == 2 and err.count("\n") == 1 and "ring-down" in err
    code, _, err = run_cli("fit", sweep_csv, "--method", "ringdown")
    assert code == 2 and err.count("\n") == 1 and "sweep" in err
    code, _, err = run_cli("fit", sweep_csv, "--method", "magic")
    assert code == 2 and "unknown method" in err


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("# only a comment\n", "empty file"),
        ("frequency_hz,x,y\n", "no data rows"),
        ("frequency_hz,x\n1,2\n", "missing column(s) y"),
        ("freq,x,y\n1,2,3\n", "no frequency_hz or time_s column"),
        ("frequency_hz,x,y\n1,2,3\n2,abc,4\n", "line 3: column x: not a number: 'abc'"),
        ("frequency_hz,x,y\n1,2,3\n2,3\n", "line 3: no value in column y"),
        ("frequency_hz,x,y\n1,2,nan\n", "not finite"),
        ("frequency_hz,x,x,y\n1,2,3,4\n", "appears twice"),
    ],
)
def test_bad_csv_is_one_line_naming_the_file(run_cli, tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    code, out, err = run_cli("fit", path)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(path) in err and message in err


def test_degenerate_data_is_one_line(run_cli, tmp_path):
    f = np.linspace(3999, 4001, 50)
    code, _, err = run_cli("fit", _write(tmp_path / "flat.csv", "frequency_hz,x,y", f, np.ones(50) + 0j))
    assert code == 2 and err.count("\n") == 1 and "flat" in err and "flat.csv" in err
    code, _, err = run_cli("fit", _write(tmp_path / "one.csv", "frequency_hz,x,y", f[:1], np.ones(1) + 0j))
    assert code == 2 and err.count("\n") == 1 and "at least" in err
    t = np.linspace(0, 1, 100)
    grow = _write(tmp_path / "grow.csv", "time_s,x,y", t, np.exp(t / 0.3) + 0j)
    code, _, err = run_cli("fit", grow, "--demod-hz", "4000")
    assert code == 2 and err.count("\n") == 1 and "does not decay" in err


def test_missing_file_and_run_file(run_cli, tmp_path):
    code, _, err = run_cli("fit", tmp_path / "nope.csv")
    assert code == 2 and "no such file" in err
    code, _, err = run_cli("fit", tmp_path / "run.h5", "--point", "0")
    assert code == 2 and "run.h5: no such file" in err


def test_bad_options_are_one_line(run_cli, sweep_csv):
    for args, message in [
        (("--demod-hz", "-3"), "--demod-hz"),
        (("--filter-order", "7"), "--filter-order"),
        (("--settle-s", "0"), "--settle-s"),
    ]:
        code, _, err = run_cli("fit", sweep_csv, *args)
        assert code == 2 and err.count("\n") == 1 and message in err


def test_settle_option_flags_a_fast_sweep(run_cli, sweep_csv):
    code, out, _ = run_cli("fit", sweep_csv, "--settle-s", "0.1", "--json")  # τ = 1.6 s
    assert code == 0 and "swept_too_fast" in json.loads(out)["flags"]


def test_result_is_frozen_and_serialises_non_finite_as_null():
    r = FitResult("lorentzian", 4000.0, 0.1, 1e4, float("inf"), float("nan"), 10, ("low_snr",), {"a": 1})
    doc = json.loads(r.to_json())
    assert doc["q_sigma"] is None and doc["chi2_red"] is None and doc["flags"] == ["low_snr"]
    assert not r.trusted
    with pytest.raises(AttributeError):
        r.q = 2.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        r.extra["a"] = 2.0  # type: ignore[index]


def test_fit_auto_picks_by_kind():
    from labq.fit import fit_auto
    from labq.roles import FrequencyResponse, Ringdown

    f, z, _ = syn.sweep(q=1e4, snr=300, points=81, span_linewidths=3, rng=np.random.default_rng(3))
    t, e, truth = syn.ringdown(q=1e4, snr=300, samples=300, rng=np.random.default_rng(4))
    sweep = FrequencyResponse(frequency_hz=f, response=z[0], time_s=np.arange(f.size) * 5.0)
    decay = Ringdown(
        time_s=t, envelope=e[0], demod_hz=truth.demod_hz, time_constant_s=None, filter_order=None, drive_off_time_s=0.0
    )
    assert fit_auto(sweep).method == "lorentzian"
    assert fit_auto(decay).method == "ringdown"
    assert fit_auto(f, z[0]).q == pytest.approx(fit_auto(sweep).q)
    assert fit_auto(t, e[0], demod_hz=truth.demod_hz).q == pytest.approx(fit_auto(decay).q)
    fast = FrequencyResponse(frequency_hz=f, response=z[0], time_s=np.arange(f.size) * 0.1)  # τ = 0.8 s
    assert "swept_too_fast" in fit_auto(fast).flags


def test_fit_a_point_of_a_run_file(run_cli, tmp_path):
    """A stored trace is re-fitted from the run file itself: the ring-down of point 0, the sweep of point 1."""
    import numpy as np

    from labq.fit import synthetic as syn
    from labq.roles import FrequencyResponse, Ringdown
    from labq.store import RunWriter
    from labq.store.records import PointRecord, RunMetadata

    rng = np.random.default_rng(1)
    t, z, truth = syn.ringdown(q=3e4, snr=1000, samples=800, rng=rng)
    ring = Ringdown(t, z[0], truth.demod_hz, None, None, 0.0)
    f, zs, _ = syn.sweep(q=500, snr=500, points=41, span_linewidths=3, feedthrough=0.1, rng=rng)
    sweep = FrequencyResponse(f, zs[0], np.zeros_like(f))
    path = tmp_path / "run.h5"
    with RunWriter.create(path, RunMetadata(protocol_name="t")) as writer:
        writer.append(PointRecord(index=0, device="d", mode="drive", ringdown=ring))
        writer.append(PointRecord(index=1, device="d", mode="drive", frequency_response=sweep))
    code, out, err = run_cli("fit", path, "--point", 0, "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["method"] == "ringdown" and abs(result["q"] / truth.q - 1) < 5 * result["q_sigma"] / truth.q
    code, out, err = run_cli("fit", path, "--point", 1, "--json")
    assert code == 0, err
    assert json.loads(out)["method"] == "lorentzian"
    code, _, err = run_cli("fit", path, "--point", 1, "--method", "ringdown")
    assert code == 2 and "no ring-down" in err
    code, _, err = run_cli("fit", path)
    assert code == 2 and "--point" in err
