"""Model-form findings on synthetic data with a known truth: no false alarms without a deviation, the right
kind with each deviation alone, honest ambiguity where the data cannot tell mechanisms apart."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from labq.model import load_device
from labq.report.calibrate import calibrate
from labq.report.compare import compare
from labq.report.findings import CALIBRATION_KINDS, KINDS, diagnose
from labq.report.scoring import confusion_table, findings_of, named_kinds, score
from labq.report.synthetic import (
    DEVIATIONS,
    EXPECTED_KIND,
    SEALED_ONLY_DESIGN,
    diagnose_synthetic,
    synthetic_table,
)
from labq.report.trends import TrendModel, f_test_p

DEVICE = "data/devices/mcvg_2018.toml"
MODEL_FORM_KINDS = [k for k in KINDS if k not in CALIBRATION_KINDS]


@pytest.fixture(scope="module")
def device():
    return load_device(DEVICE)


def _run(device, deviation, seed, **kwargs):
    table, _ = synthetic_table(device, deviation=deviation, seed=seed, **kwargs)
    models = {"": device}
    cmp = compare(table, models)
    return diagnose(cmp, calibrate(cmp, models), models)


@pytest.mark.slow
def test_without_a_deviation_model_form_kinds_are_named_no_more_often_than_chance(device):
    # 150 synthetic devices (hidden extra loss, gas scale, gauge error; 1 % noise; the paper's two tests, an
    # open temperature sweep on the plateau, two drive levels). At p < 0.01 each kind should be named ~1.5
    # times; 7 or more has probability < 0.1 % under a calibrated test.
    counts = collections.Counter()
    tested = collections.Counter()
    for seed in range(150):
        findings, tests = _run(device, None, seed)
        counts.update(named_kinds(findings))
        tested.update(t.kind for t in tests if t.p_value is not None)
    for kind in MODEL_FORM_KINDS:
        assert counts[kind] <= 6, (kind, counts)
    assert counts["extra_loss"] > 140  # what the calibration should find: every device has one
    assert min(tested[k] for k in ("temperature", "gas_density", "pressure_shape", "amplitude_dependence")) == 150


@pytest.mark.slow
@pytest.mark.parametrize("deviation", [d for d in DEVIATIONS if d is not None])
def test_each_deviation_alone_is_named_by_its_kind(device, deviation):
    expected = EXPECTED_KIND[deviation]
    wrong = collections.Counter()
    hits = 0
    for seed in range(20):
        s = score(diagnose_synthetic(device, deviation, 500 + seed), expected)
        hits += s.hit
        wrong.update(s.wrong)
    assert hits >= 19, (deviation, hits)
    assert all(n <= 2 for n in wrong.values()), (deviation, wrong)


@pytest.mark.slow
@pytest.mark.parametrize("deviation", ["squeeze_film", "temperature_trend", "gas_density"])
def test_at_the_simulated_labs_noise_a_film_or_a_loss_is_not_taken_for_a_gas_density(device, deviation):
    # 0.1 % noise, as the simulated lab's ring-downs: an added squeeze film changes the sealed gas damping's
    # T-law by ~1.5 % over −40..60 °C, which a null without the gas damping's own T-law named gas_density
    # in 10 of 10 seeds; an activated loss (40 % of a plateau point's loss) in ln Q is not linear in 1/Q
    expected = EXPECTED_KIND[deviation]
    wrong = collections.Counter()
    hits = 0
    for seed in range(10):
        findings = diagnose_synthetic(device, deviation, 700 + seed, noise=0.001)
        s = score(findings, expected)
        hits += s.hit
        wrong.update(s.wrong)
    assert hits == 10 and not wrong, (deviation, hits, wrong)
    if deviation == "gas_density":
        (density,) = [f for f in findings if f.kind == "gas_density"]
        assert "outside what any gas film or face at a fixed density gives" in density.detail


def test_a_sealed_sweep_alone_cannot_tell_gas_density_from_a_temperature_trend(device):
    for seed in range(3):
        findings, _ = _run(device, "gas_density", seed, design=SEALED_ONLY_DESIGN)
        kinds = named_kinds(findings)
        assert "temperature_trend" in kinds and "gas_density" not in kinds
        (trend,) = [f for f in findings if f.kind == "temperature_trend"]
        assert "cannot tell" in trend.detail and "open package" in trend.detail


def test_findings_name_evidence_and_mechanism(device):
    findings, _ = _run(device, "pressure_shape", 7)
    (shape,) = [f for f in findings if f.kind == "pressure_shape"]
    assert shape.p_value < 1e-6
    assert "the gas damping that fits each pressure is × " in shape.detail and "(transition, Kn" in shape.detail
    assert "evidence:" in shape.detail
    assert "likely causes" in shape.detail
    d = shape.as_dict()
    assert set(d) == {"device", "mode", "kind", "detail", "p_value"} and d["kind"] in KINDS
    findings, _ = _run(device, "amplitude_dependence", 7)
    (amp,) = [f for f in findings if f.kind == "amplitude_dependence"]
    assert "per doubling of the drive" in amp.detail and "Duffing" in amp.detail and "0.25, 1 V" in amp.detail


def test_without_drive_levels_or_pressures_those_tests_are_not_run(device):
    findings, tests = _run(device, "amplitude_dependence", 1, design=SEALED_ONLY_DESIGN, drive_levels_v=(0.5,))
    assert {t.kind for t in tests} == {"temperature"}
    assert "amplitude_dependence" not in named_kinds(findings)


def test_scoring_and_confusion_table():
    findings = [
        {"device": "g1", "mode": "drive", "kind": "extra_loss", "detail": "", "p_value": 1e-5},
        {"device": "g1", "mode": "drive", "kind": "pressure_shape", "detail": "", "p_value": 1e-4},
        {"device": "g1", "mode": "drive", "kind": "gas_density", "detail": "", "p_value": 0.02},
        {"device": "g2", "mode": "drive", "kind": "temperature_trend", "detail": "", "p_value": None},
    ]
    assert named_kinds(findings) == {"extra_loss", "pressure_shape"}
    assert named_kinds(findings, alpha=0.05, device="g1") == {"extra_loss", "pressure_shape", "gas_density"}
    assert score(findings, "pressure_shape").hit is True and score(findings, "pressure_shape").wrong == ()
    s = score(findings, "gas_density")
    assert s.hit is False and s.wrong == ("pressure_shape",)
    assert score(findings, None).hit is None
    table = confusion_table({"pressure_shape": [{"pressure_shape"}, {"pressure_shape", "gas_scale"}], None: [set()]})
    assert "| pressure_shape | 2 | 0 | 1 | 0 | 2 | 0 | 0 |" in table and "| none | 1 |" in table


def test_partial_f_test_is_the_textbook_one():
    # y = 2x + noise against a constant: the partial F of x equals the t² of its slope
    rng = np.random.default_rng(0)
    x = np.linspace(-1, 1, 30)
    y = 0.3 * x + rng.normal(0, 0.5, 30)
    model = TrendModel(y, np.ones(30), {"const": np.ones(30), "x": x})
    test = model.partial(["x"], ["const", "x"])
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    se = math.sqrt(np.sum(resid**2) / 28 / np.sum((x - x.mean()) ** 2))
    from scipy.stats import t as student

    assert test.p_value == pytest.approx(2 * student.sf(abs(slope / se), 28), rel=1e-9)
    assert (test.df_num, test.df_den) == (1, 28)
    # a prior pins a nuisance: with a tight prior on x, x cannot absorb the slope
    pinned = TrendModel(y, np.ones(30), {"const": np.ones(30), "x": x, "x2": x}, {"x": (0.0, 1e-6)})
    assert pinned.fit(["const", "x"]).coefficients["x"] == pytest.approx(0.0, abs=1e-4)
    assert f_test_p(10.0, 10.0, 1, 5) == 1.0 and f_test_p(10.0, 0.0, 1, 5) == 0.0


def test_a_run_with_two_drive_levels_is_tested_for_amplitude_dependence(device, tmp_path):
    from labq.report.inputs import read_run
    from labq.results import FitResult
    from labq.store import PointRecord, RunMetadata, RunWriter

    table, _ = synthetic_table(device, deviation="amplitude_dependence", seed=3, design=SEALED_ONLY_DESIGN)
    text = device.source_text
    bench = '[instruments.l]\ndriver = "sr830"\nresource = "GPIB0::8::INSTR"\n'
    bench += (
        '[duts.synthetic]\ndevice = "data/devices/mcvg_2018.toml"\nprobe = "l"\npackage = "sealed"\n'
        "sealing_pressure_pa = 10.0\n"
    )
    meta = RunMetadata(protocol_name="t", bench_text=bench, device_texts={"synthetic": text}, simulation=True)
    path = tmp_path / "amp.h5"
    with RunWriter.create(path, meta) as w:
        for i in range(len(table)):
            fit = FitResult(
                method="ringdown",
                f0_hz=float(table.f0_hz[i]),
                f0_sigma_hz=2e-3,
                q=float(table.q[i]),
                q_sigma=float(table.q_sigma[i]),
                chi2_red=1.0,
                n=200,
            )
            w.append(
                PointRecord(
                    index=i,
                    device="synthetic",
                    mode="drive",
                    temperature_c_set=float(table.temperature_c_set[i]),
                    temperature_c=float(table.temperature_c[i]),
                    package="sealed",
                    drive_v=float(table.drive_v[i]),
                    fits=(fit,),
                )
            )
    run = read_run(path)
    assert np.array_equal(run.table.drive_v, table.drive_v) and np.allclose(run.table.f0_hz, table.f0_hz)
    assert "amplitude_dependence" in named_kinds(findings_of([path]), device="synthetic")
    cmp = compare(run.table, run.models)
    findings, tests = diagnose(cmp, calibrate(cmp, run.models), run.models)
    assert "amplitude_dependence" in named_kinds(findings)
    assert {"amplitude_dependence", "amplitude_f0"} <= {t.kind for t in tests}


def test_each_calibration_finding_quotes_its_own_diagnosis(device):
    # The extra-loss line mentions "gas damping" ("no point free of gas damping"): the gas-scale finding
    # must still quote the gas-damping line, not the extra-loss one.
    for seed in (6, 8):  # seeds whose sealed devices show both
        findings, _ = _run(device, None, seed, design=SEALED_ONLY_DESIGN)
        assert {"gas_scale", "extra_loss"} <= {f.kind for f in findings}
        for f in findings:
            if f.kind == "gas_scale":
                assert f.detail.startswith("gas damping"), f.detail
            if f.kind == "extra_loss":
                assert f.detail.startswith(("unmodelled", "the model's loss")), f.detail
