"""The per-subject HTML report: valid HTML5, figures and tables there, plain-language lines."""

from __future__ import annotations

import base64
import shutil
import subprocess

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.inference.sampling import Summary
from bayesmuscle.population.report import (
    DeviceValue,
    FatigueCurve,
    HistoryPoint,
    SiteChange,
    SiteReport,
    SubjectReport,
    describe_change,
    render_report,
    write_report,
    write_report_xlsx,
)

html5lib = pytest.importorskip("html5lib")
NS = "{http://www.w3.org/1999/xhtml}"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _report(with_fatigue=True):
    hist = {
        "F_hz": [
            HistoryPoint("2026-03-03", 14.1, 13.8, 14.4),
            HistoryPoint("2026-03-10T09:30:00", 15.2, 14.9, 15.5),
            HistoryPoint("2026-03-17", 16.0, 15.6, 16.4),
        ],
        "S_n_per_m": [
            HistoryPoint("2026-03-03", 280.0, 270.0, 290.0),
            HistoryPoint("2026-03-17", 300.0, 291.0, 309.0),
        ],
    }
    changes = [
        SiteChange("F_hz", "2026-03-03", "2026-03-17", Summary(1.9, 0.35, 1.2, 2.6), 0.9, 0.999),
        SiteChange("S_n_per_m", "2026-03-03", "2026-03-17", Summary(20.0, 7.0, 6.0, 34.0), 35.0),
    ]
    device = {
        "F_hz": DeviceValue(16.0, 0.3, 1.9, Summary(16.0, 0.1, 15.8, 16.2)),
        "D": DeviceValue(1.10, 0.05, 4.5),
    }
    fatigue = None
    if with_fatigue:
        t = np.linspace(0, 1800, 50)
        curve = 2.0 * np.exp(-t / 600)
        fatigue = FatigueCurve(
            "Pi_T",
            t,
            curve,
            curve - 0.2,
            curve + 0.2,
            [0, 600, 1200],
            [2.0, 0.8, 0.3],
            [0.1, 0.1, 0.1],
            {"tau_F_s": Summary(610.0, 40.0, 530.0, 690.0)},
        )
    sites = [
        SiteReport(
            "Lumbar fascia L2-3 <prone>", "L", hist, changes, device, "2026-03-17", fatigue
        ),
        SiteReport("Plantar fascia", None, {"D": [HistoryPoint("2026-03-03", 1.2, 1.1, 1.3)]}),
    ]
    return SubjectReport(
        "S01 & co", sites, notes=["Between-session variance: stated prior."], source="store.db"
    )


def _parse(text):
    return html5lib.HTMLParser(strict=True).parse(text)


def test_plain_language_lines():
    c = SiteChange("F_hz", "2026-03-03", "2026-03-17", Summary(1.94, 0.3, 1.2, 2.6), 0.9)
    assert describe_change(c) == (
        "F rose 1.9 Hz since 3 March 2026, above its MDC of 0.9 Hz (95 % HDI 1.2 Hz to 2.6 Hz)."
    )
    c = SiteChange("D", "2026-03-03", "2026-03-17", Summary(-0.03, 0.02, -0.07, 0.01), 0.10, 0.1)
    assert describe_change(c) == (
        "D fell 0.03 since 3 March 2026, within its MDC of 0.10: not evidence of a change "
        "(95 % HDI -0.07 to 0.01); P(increase) 0.10."
    )
    c = SiteChange("S_n_per_m", "2026-03-03T08:00:00", "2026-03-17", Summary(12, 5, 2, 22))
    assert describe_change(c).endswith("no MDC is known for this site.")
    assert describe_change(c).startswith("S rose 12 N/m since 3 March 2026")


def test_report_is_strict_html5_with_figures_and_tables(tmp_path):
    out = write_report(_report(), tmp_path / "r" / "report.html")
    text = out.read_text(encoding="utf-8")
    doc = _parse(text)  # raises on any parse error
    imgs = doc.findall(f".//{NS}img")
    assert len(imgs) == 3  # site 1 history + fatigue, site 2 history
    for img in imgs:
        src = img.get("src")
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == PNG_MAGIC
        assert img.get("alt")
    tables = doc.findall(f".//{NS}table")
    captions = ["".join(t.find(f"{NS}caption").itertext()) for t in tables]
    assert "Latest changes" in captions
    assert "Device parameters of the latest session (17 March 2026)" in captions
    assert "Fatigue-curve parameters" in captions
    assert "History of F [Hz]" in captions
    # no external resources, no scripts
    assert doc.findall(f".//{NS}script") == []
    assert not [e for e in doc.iter() if e.get("href")]
    body = "".join(doc.find(f"{NS}body").itertext())
    assert "F rose 1.9 Hz since 3 March 2026, above its MDC of 0.9 Hz" in body
    assert "Lumbar fascia L2-3 <prone> (L)" in body  # escaped, shown as text
    assert "Subject S01 & co" in body


def test_report_without_changes_and_bad_input(tmp_path):
    rep = SubjectReport(
        "S02", [SiteReport("Site", "R", {"F_hz": [HistoryPoint("2026-03-03", 14.0, 13.5, 14.5)]})]
    )
    doc = _parse(render_report(rep))
    assert "No changes to report yet." in "".join(doc.itertext())
    with pytest.raises(InputError, match="no sites"):
        render_report(SubjectReport("S03", []))
    bad = SubjectReport(
        "S04", [SiteReport("Site", None, {"F_hz": [HistoryPoint("3/3/2026", 14.0, 13.5, 14.5)]})]
    )
    with pytest.raises(InputError, match="not ISO 8601"):
        render_report(bad)
    with pytest.raises(InputError, match="is a directory"):
        write_report(rep, tmp_path)  # a folder, not a file


def test_xlsx_tables(tmp_path):
    openpyxl = pytest.importorskip("openpyxl")
    path = write_report_xlsx(_report(with_fatigue=False), tmp_path / "report.xlsx")
    wb = openpyxl.load_workbook(path)
    assert wb.sheetnames == ["history", "changes", "device"]
    assert wb["history"].max_row == 1 + 5 + 1
    header = [c.value for c in wb["changes"][1]]
    assert "sentence" in header and "above_mdc" in header


def _browser():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.mark.skipif(_browser() is None, reason="no headless Chromium on this machine")
def test_report_renders_in_a_headless_browser(tmp_path):
    out = write_report(_report(), tmp_path / "report.html")
    dom = subprocess.run(
        [_browser(), "--headless", "--disable-gpu", "--no-sandbox", "--dump-dom", out.as_uri()],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert dom.count("<img") == 3 and dom.count("<table") >= 4
