"""The HTML report in a real browser: headless Chromium over its DevTools pipe.

Checks that the page loads with no console error, exception, failed load or network request,
that every figure rendered (each inline SVG has a size, each image a natural width), that the
expected sections are there, and that on a phone's width the page does not scroll sideways
(wide tables scroll inside their own box).  One screenshot per study is kept: under the test's
temporary folder and, when ``DYNSURF_ARTEFACTS`` names a folder, there too.

Skipped where no Chromium is installed (Debian: ``apt-get install chromium``; ``.ci/run``
installs it).  A negative control first shows that the same checks catch a console error and
a broken image, so a pass means something.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from chromium_cdp import Browser, find_chromium
from report_fixtures import quick_reproduce

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get install "
                             "chromium; or set DYNSURF_CHROMIUM to its executable)")

#: Sections every reproduce report has (``data-section`` of its ``<section>`` elements).
EXPECTED = ["study-chen2016", "chen2016-tables", "chen2016-claims", "chen2016-figures",
            "chen2016-parameters", "study-liu2016", "liu2016-tables", "liu2016-figures",
            "liu2016-parameters", "provenance"]

#: What the page reports about itself.
PROBE = """(() => {
  const svgs = [...document.querySelectorAll('figure svg')];
  const imgs = [...document.querySelectorAll('img')];
  return {
    sections: [...document.querySelectorAll('section[data-section]')].map(s => s.dataset.section),
    figures: document.querySelectorAll('figure').length,
    svgs: svgs.length,
    emptySvgs: svgs.filter(s => { const r = s.getBoundingClientRect();
                                  return !(r.width > 0 && r.height > 0)
                                         || s.querySelectorAll('path, use').length === 0; }
                          ).length,
    imgs: imgs.length,
    brokenImgs: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).length,
    overflow: document.documentElement.scrollWidth - window.innerWidth,
  };
})()"""


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("chromium")
    b = Browser(str(CHROMIUM), tmp / "profile", tmp / "chromium.log")
    try:
        yield b
    finally:
        b.close()


def _laptop(b: Browser, sid: str) -> None:
    b.send("Emulation.setDeviceMetricsOverride", {"width": 1280, "height": 900,
                                                  "deviceScaleFactor": 1, "mobile": False},
           session=sid)


def _artefact(path: Path) -> None:
    dest = os.environ.get("DYNSURF_ARTEFACTS")
    if dest:
        Path(dest).mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, Path(dest) / path.name)


def test_the_checks_catch_console_errors_and_broken_images(browser, tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><figure><img src='missing.png'></figure>"
                   "<script>console.error('boom')</script></body></html>")
    sid = browser.open_page()
    _laptop(browser, sid)
    browser.load(sid, bad.as_uri())
    probe = browser.evaluate(sid, PROBE)
    problems = browser.problems(sid)
    assert probe["brokenImgs"] == 1
    assert any("boom" in p for p in problems), problems
    assert any("missing.png" in p or "load failed" in p for p in problems), problems


def test_report_renders_without_errors_and_every_figure_loads(browser, tmp_path_factory,
                                                              tmp_path):
    out = quick_reproduce(tmp_path_factory)
    sid = browser.open_page()
    _laptop(browser, sid)
    browser.load(sid, (out / "report.html").as_uri())
    probe = browser.evaluate(sid, PROBE)
    problems = browser.problems(sid)
    assert problems == [], problems
    missing = [s for s in EXPECTED if s not in probe["sections"]]
    assert not missing, (missing, probe["sections"])
    assert probe["svgs"] >= 20, probe
    assert probe["figures"] == probe["svgs"] + probe["imgs"], probe
    assert probe["emptySvgs"] == 0 and probe["brokenImgs"] == 0, probe
    assert probe["overflow"] <= 0, probe  # laptop: nothing wider than the window
    shots = []
    for study in ("chen2016", "liu2016"):
        shot = browser.screenshot(sid, f"#study-{study}", tmp_path / f"report-{study}.png")
        assert shot.stat().st_size > 10_000  # a rendered page, not an empty image
        _artefact(shot)
        shots.append(shot)
    # a phone: the page must not scroll sideways (tables scroll in their own box)
    browser.send("Emulation.setDeviceMetricsOverride", {"width": 390, "height": 844,
                                                        "deviceScaleFactor": 2,
                                                        "mobile": True}, session=sid)
    browser.load(sid, (out / "report.html").as_uri())
    phone = browser.evaluate(sid, PROBE)
    assert phone["overflow"] <= 0, json.dumps(phone)
    assert phone["emptySvgs"] == 0, phone
    assert browser.problems(sid) == []
    shot = browser.screenshot(sid, "main", tmp_path / "report-phone.png", max_height=2500)
    _artefact(shot)


def test_sweep_report_images_load(browser, tmp_path_factory):
    pytest.importorskip("pyarrow")
    from dynsurf.reports import write_report
    from report_fixtures import small_sweep

    page = write_report(small_sweep(tmp_path_factory), "dynsurf report")[0]
    sid = browser.open_page()
    _laptop(browser, sid)
    browser.load(sid, page.as_uri())
    probe = browser.evaluate(sid, PROBE)
    assert browser.problems(sid) == []
    assert probe["imgs"] >= 1 and probe["brokenImgs"] == 0, probe
    assert {"sweep", "sweep-summary", "provenance"} <= set(probe["sections"]), probe
