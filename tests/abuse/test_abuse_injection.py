"""Injection through every string that reaches a report (DUT names, modes, sweep labels, file names, device
names) and `labq show`: the HTML and the Markdown carry them as text, never as markup."""

from __future__ import annotations

import re

from abuse_support import REPO, cli
from store_kill_writer import sample_metadata, sample_point

from labq.store import RunWriter

HOSTILE = "<script>alert(1)</script><img src=x onerror=alert(2)>[click](javascript:alert(3))![i](http://e/x)|`#"
DEVICE = REPO / "data/devices/mcvg_2018.toml"


def _hostile_run(tmp_path):
    from dataclasses import replace

    path = tmp_path / "a<b>[c](d)|e.h5"  # the file name reaches the report's sources
    meta = replace(sample_metadata(), operator_note="\x1b[2J\x1b]0;owned\x07 note", bench_text="")
    with RunWriter.create(path, meta) as w:
        for i in range(3):
            point = sample_point(i, fr_points=101, rd_samples=300)
            w.append(replace(point, device=HOSTILE[:64], mode="drive", status="ok", temperature_c=20.0 + i))
    return path


def _hostile_csv(tmp_path):
    path = tmp_path / "measured.csv"
    name, sweep = HOSTILE.replace(",", ";"), "</td><script>x</script>"
    path.write_text(
        "device,temperature_c,pressure_pa,package,q,sweep\n"
        f"{name},20,10,sealed,40000,{sweep}\n{name},30,10,sealed,39000,{sweep}\n"
    )
    return path


def test_hostile_strings_are_text_in_the_html_and_the_markdown(tmp_path):
    run, csv = _hostile_run(tmp_path), _hostile_csv(tmp_path)
    device = tmp_path / "device.toml"  # the device file's own name reaches the report's header
    named = re.sub(r'^name = ".*"', 'name = "' + HOSTILE + '"', DEVICE.read_text(), count=1, flags=re.M)
    device.write_text(named)
    html, markdown = tmp_path / "r.html", tmp_path / "r.md"
    code, _, err = cli(
        "report",
        run,
        "--measured",
        csv,
        "--device",
        device,
        "--out",
        html,
        "--markdown",
        markdown,
        "--quiet",
        "--fit",
        "none",
    )
    assert code == 0, err
    page = html.read_text()
    for raw in ("<script>", "<img src=x", "</td><script>", "javascript:alert(3)</"):  # (figures are <img src=data)
        assert raw not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    text = markdown.read_text()
    assert r"&lt;script&gt;alert(1)&lt;/script&gt;" in text and r"\[click\](javascript:alert(3))" in text  # as text
    assert "<" not in text and ">" not in text.replace("&gt;", "")  # no raw HTML at all
    assert "](" not in re.sub(r"\\\]\(", "", text)  # every link/image opener escaped: \[click\](...)
    columns = None  # every table row keeps its header's column count: no injected cell
    for line in text.splitlines():
        cells = len(re.split(r"(?<!\\)\|", line))
        if not line.startswith("|"):
            columns = None
        elif columns is None:
            columns = cells
        elif not line.startswith("|---"):
            assert cells == columns, line
        assert not re.match(r"^\s*-\s+#", line)  # no heading smuggled into a note


def test_show_prints_terminal_escapes_as_visible_text(tmp_path):
    run = _hostile_run(tmp_path)
    code, out, err = cli("show", run)
    assert code == 0, err
    assert "\x1b" not in out and "\x07" not in out and "\\x{1b}" in out
