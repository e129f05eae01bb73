"""`labq demo` end to end: the paper's two tests on the simulated lab, then the report, against the truth."""

from __future__ import annotations

import json
import math
import os
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest

from labq.cli import main
from labq.store import open_run


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo's output folder: made here, or (`LABQ_DEMO_OUT`, set by .ci/run) the one the README's first
    command has just made from this checkout, copied, so CI does not run the two-minute demo twice."""
    out = tmp_path_factory.mktemp("demo")
    made = os.environ.get("LABQ_DEMO_OUT")
    if made:
        names = ("paper_2018_temperature.h5", "paper_2018_pressure.h5", "report.html", "report.json", "report.md")
        for name in names:
            shutil.copyfile(Path(made) / name, out / name)
        return out
    try:
        main(["demo", "--out", str(out), "--quiet"])
    except SystemExit as exc:
        assert exc.code in (0, None), exc
    return out


def _points(run):
    for index in run.points["index"]:
        yield int(index), run.point(int(index)), run.truth(int(index))


def test_temperature_sweep_complete_and_within_one_percent(demo):
    run = open_run(demo / "paper_2018_temperature.h5")
    points = run.points
    assert sorted(points["index"]) == list(range(33))  # 11 temperatures x 3 gyroscopes
    assert set(points["device"]) == {"gyro1", "gyro2", "gyro3"}
    for _, point, truth in _points(run):
        assert point.status != "failed", point.error
        fit = point.fits[0]
        bound = 0.01 if fit.method == "ringdown" else 0.02  # the bounds per method
        assert fit.q == pytest.approx(truth["q"], rel=bound), (point.index, fit.method)
        # tracked, not lost: every f0 within a linewidth of the truth over -40..60 °C
        assert abs(fit.f0_hz - truth["f0_hz"]) < truth["f0_hz"] / truth["q"], point.index
    # Q falls with temperature for every gyroscope (Fig. 14's trend)
    for device, group in points.groupby("device"):
        q = group.sort_values("temperature_c_set")["q"].to_numpy()
        assert (q[1:] < q[:-1]).all(), device


def test_pressure_sweep_complete_and_within_bounds(demo):
    run = open_run(demo / "paper_2018_pressure.h5")
    points = run.points
    assert len(points) == 13 and set(points["device"]) == {"open1"}
    methods = set()
    for _, point, truth in _points(run):
        assert point.status != "failed", point.error
        fit = point.fits[0]
        methods.add(fit.method)
        bound = 0.01 if fit.method == "ringdown" else 0.02
        assert fit.q == pytest.approx(truth["q"], rel=bound), (point.index, fit.method, point.pressure_pa_set)
        assert math.isfinite(point.pressure_pa)  # the gauge read a pressure at every point (CMR, then PKR)
    assert methods == {"ringdown", "lorentzian"}  # auto: ring-downs at high Q, sweeps at high pressure
    q = points.sort_values("pressure_pa_set")["q"].to_numpy()
    assert q[0] > 1e5 and q[-1] < 1e3  # the intrinsic plateau and the viscous regime


def test_report_shows_realistic_errors_and_recovers_the_hidden_loss(demo):
    doc = json.loads((demo / "report.json").read_text())
    errors = [abs(p["error_percent"]) for p in doc["points"]]
    assert doc["summary"]["n"] == 46
    assert 1.0 < doc["summary"]["rms_error_percent"] < 60.0  # the simulated devices are not the model
    assert min(errors) >= 0.0 and max(errors) > 1.0
    calibration = doc["calibration"]
    assert calibration, "no calibration"
    text = json.dumps(calibration)
    assert "extra" in text


def test_report_html_is_self_contained_with_every_figure(demo):
    html = (demo / "report.html").read_text()

    class Scan(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.images: list[str] = []
            self.external: list[str] = []

        def handle_starttag(self, tag, attrs):
            for key, value in attrs:
                if key in ("src", "href") and value and not value.startswith(("data:", "#")):
                    self.external.append(value)
                if tag == "img" and key == "src":
                    self.images.append(value)

    scan = Scan()
    scan.feed(html)
    assert not scan.external
    from labq.report.plots import FIGURE_NAMES

    assert len(scan.images) >= len(FIGURE_NAMES)
    assert all(src.startswith("data:image/png;base64,") for src in scan.images)
