"""The HTML report in a real headless browser (Debian `chromium`), offline, from a file:// URL.

No Playwright: Chromium's own `--dump-dom` and `--screenshot`. The checks that need
JavaScript run on a copy of the page with a checker script put first in <head> (and the
page's Content-Security-Policy, which forbids every script, taken out); the page itself
needs no script and is also loaded untouched, with Chromium's console log on stderr.

The result folder (the real outputs of the shipped campaign, with stated intervals and two
poorly determined parameters) has a campaign name and run labels that carry
``<script>alert(1)</script>``: the page must show them as text and never run them. The
warnings box and the flags beside the parameters must be on screen.
"""

from __future__ import annotations

import html
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import FLAGGED_REASONS, SHIPPED_OUTPUTS_GROUP, XSS
from mill_ident.report.figures import NEW_FIGURE_LABEL

pytestmark = pytest.mark.xdist_group(SHIPPED_OUTPUTS_GROUP)  # its result folder is conftest's shipped_outputs

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
                  "--hide-scrollbars", "--mute-audio"]

CHECKER = """<script>
window.__errors = []; window.__alerts = [];
window.addEventListener('error', function (e) {
  var t = e.target;
  window.__errors.push(String(e.message || (t && (t.src || t.href || t.tagName)) || 'error').slice(0, 200));
}, true);
window.alert = window.confirm = window.prompt = function (m) { window.__alerts.push(String(m)); };
console.error = function () { window.__errors.push('console.error: ' + Array.from(arguments).join(' ')); };
window.addEventListener('load', function () {
  var imgs = Array.from(document.images);
  var out = {errors: window.__errors, alerts: window.__alerts,
             images: imgs.map(function (i) { return [i.complete, i.naturalWidth, i.naturalHeight, i.clientWidth]; }),
             scripts: document.scripts.length, title: document.title,
             h1: document.querySelector('h1').textContent,
             firstRun: document.querySelector('#table-campaign tbody tr td').textContent,
             tables: document.querySelectorAll('table').length,
             height: document.documentElement.scrollHeight};
  var box = document.querySelector('#warnings');
  out.warnings = box ? {items: Array.from(box.querySelectorAll('li')).map(function (l) { return l.textContent; }),
                        top: box.getBoundingClientRect().top, height: box.getBoundingClientRect().height,
                        summaryTop: document.querySelector('#summary').getBoundingClientRect().top,
                        background: getComputedStyle(box).backgroundColor} : null;
  out.flagged = Array.from(document.querySelectorAll('tr.flagged')).map(function (r) {
    var icon = r.querySelector('.flag-icon'), note = r.nextElementSibling;
    return {name: r.dataset.flag, icon: icon ? [icon.textContent, icon.getBoundingClientRect().width,
                                                 icon.title] : null,
            note: note && note.className === 'flag-note' ? note.textContent.trim() : null,
            noteHeight: note ? note.getBoundingClientRect().height : 0};
  });
  var pre = document.createElement('pre'); pre.id = 'checker-result'; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def chromium(tmp_path: Path, name: str, *args: str) -> subprocess.CompletedProcess:
    """Run headless Chromium with a fresh profile under ``tmp_path``."""
    profile = tmp_path / f"profile-{name}"
    profile.mkdir()
    cmd = ["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def report(flagged_report):
    """The report of a copy of the real fit + validate outputs (with flags), with markup in the names
    (conftest's `flagged_report`, also read by test_report's flags tests)."""
    return flagged_report


@pytest.fixture(scope="module")
def checked(report, tmp_path_factory) -> dict:
    """The checker's findings on a copy of the page, loaded from a file:// URL."""
    work = tmp_path_factory.mktemp("checked")
    page = report.html_path.read_text(encoding="utf-8")
    page = re.sub(r'<meta http-equiv="Content-Security-Policy"[^>]*>', "", page, count=1)
    page = page.replace("<head>", "<head>\n" + CHECKER, 1)
    copy = work / "checked.html"
    copy.write_text(page, encoding="utf-8")
    out = chromium(work, "dom", "--run-all-compositor-stages-before-draw", "--virtual-time-budget=5000",
                   "--dump-dom", copy.as_uri())
    assert out.returncode == 0, out.stderr[-2000:]
    found = re.search(r'<pre id="checker-result">(.*?)</pre>', out.stdout, re.S)
    assert found, out.stdout[-2000:]
    return json.loads(html.unescape(found.group(1)))


def test_loads_with_no_errors_and_every_image_decodes(report, checked):
    assert checked["errors"] == []
    assert checked["title"] == f"Identification report: X axis {XSS}"
    assert len(checked["images"]) == len(report.figures)
    assert len([label for label in report.figures if label != NEW_FIGURE_LABEL]) == 12
    # the presliding run, the bootstrap distribution, the residual correlations, the frf run's Bode plot
    assert report.figures.count(NEW_FIGURE_LABEL) == 4
    for complete, width, height, shown in checked["images"]:
        assert complete and width > 0 and height > 0
        assert width >= 900 and shown > 300  # decoded at full resolution, laid out at a readable size
    assert checked["tables"] >= 6


def test_warnings_box_and_flags_are_on_screen(checked):
    """The box is the first thing under the header, tinted, listing each flag; each flagged
    parameter's row shows the icon (its reason as tooltip) and the reason in the row below."""
    box = checked["warnings"]
    assert box is not None
    assert box["items"] == [f"{name}: poorly determined: {reason}" for name, reason in FLAGGED_REASONS.items()]
    assert 0 < box["top"] < box["summaryTop"] and box["height"] > 40
    assert box["background"] not in ("rgba(0, 0, 0, 0)", "rgb(255, 255, 255)")
    assert [row["name"] for row in checked["flagged"]] == [q.split(".")[1] for q in FLAGGED_REASONS]
    for row, (qualified, reason) in zip(checked["flagged"], FLAGGED_REASONS.items()):
        text, width, title = row["icon"]
        assert text == "⚠" and width > 4 and title == f"poorly determined: {reason}"
        assert row["note"] == f"⚠ {row['name']} poorly determined: {reason}" and row["noteHeight"] > 10


def test_names_with_markup_render_as_text_and_never_run(checked):
    assert checked["alerts"] == []
    assert checked["scripts"] == 1  # the checker itself: nothing from the report's data became a script
    assert checked["h1"] == f"X axis {XSS}"
    assert checked["firstRun"] == XSS


def test_untouched_page_logs_nothing_to_the_console(report, tmp_path):
    """The page as written (its CSP in force): Chromium's console log must stay empty."""
    out = chromium(tmp_path, "console", "--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000",
                   "--dump-dom", report.html_path.as_uri())
    assert out.returncode == 0
    assert "campaign-name" in out.stdout
    console = [line for line in out.stderr.splitlines() if ":CONSOLE" in line]
    assert console == []


def test_screenshot_is_not_blank(report, tmp_path):
    from PIL import Image

    shot = tmp_path / "shot.png"
    out = chromium(tmp_path, "shot", f"--screenshot={shot}", "--window-size=1200,3000", report.html_path.as_uri())
    assert out.returncode == 0 and shot.is_file(), out.stderr[-2000:]
    image = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert image.shape == (3000, 1200, 3)
    grey = image.mean(axis=2)
    body = grey[:, 150:1050]  # the page column
    assert np.mean(body < 250) > 0.05  # text, tables and borders cover the column
    assert np.mean(body < 100) > 0.005  # dark text
    colours = len(np.unique(image[::4, ::4].reshape(-1, 3), axis=0))
    assert colours > 50  # more than a flat fill
