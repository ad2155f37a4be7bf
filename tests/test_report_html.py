"""The case report in a real headless Chromium (Playwright on the Debian chromium): it loads with no error and
no outside request, and shows the overlay; and a static check that nothing in it points outside the file."""
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from browser import chromium, playwright_missing
from digibot.schemas import Case
from render import cli
from render_helpers import small_case


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    res, fit, fit_path = small_case(d / "case")
    assert cli.main([str(res.case_path), str(fit_path), "--out", str(d / "out")]) == 0
    return res, fit, d / "out"


class _Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.tags = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k in ("src", "href", "srcset", "poster", "data", "action", "background") and v is not None:
                self.refs.append((tag, k, v))


def test_report_refers_to_nothing_outside_itself(rendered):
    _, _, out = rendered
    text = (out / "report.html").read_text()
    p = _Refs()
    p.feed(text)
    assert p.refs, "the report should have images"
    assert all(v.startswith("data:") for _, _, v in p.refs), [v[:40] for _, _, v in p.refs if not v.startswith("data:")]
    assert "script" not in p.tags and "link" not in p.tags and "iframe" not in p.tags
    outside = re.sub(r"data:[^'\"]+", "", text)
    assert not re.search(r"https?:|ftp:|//[\w.-]+\.\w|@import|url\(", outside)


def test_report_lists_what_a_forensic_scientist_files(rendered):
    res, fit, out = rendered
    text = (out / "report.html").read_text()
    case = Case.load(res.case_path)
    assert case.photo.original.sha256 in text and case.skull.sha256 in text  # chain of custody
    for f in ("overlay.png", "outline.png", "fade.gif", "contact_sheet.png"):
        from digibot.schemas import sha256_file

        assert sha256_file(out / f) in text
    for r in fit.residuals:
        assert f"{r.residual_px:.2f}" in text
    assert f"RMS residual: {fit.rms_px:.2f} px" in text
    assert f"{fit.camera.focal_35mm:.1f} mm (35 mm equivalent)" in text
    assert "yaw" in text and "Fit uncertainty" in text and "Against the known truth" in text
    assert "Photograph enhancement chain" in text and "Timings" in text


@pytest.mark.skipif(playwright_missing() is not None, reason=str(playwright_missing()))
def test_report_loads_in_chromium_offline_and_shows_the_overlay(rendered):
    import cv2

    res, fit, out = rendered
    url = (out / "report.html").resolve().as_uri()
    with chromium(1200, 1600) as (_, page, rec):
        page.goto(url, wait_until="load")
        info = page.evaluate("""() => { const i = document.getElementById('overlay'); i.scrollIntoView();
            const r = i.getBoundingClientRect();
            return {w: i.naturalWidth, h: i.naturalHeight, complete: i.complete,
                    x: r.x + window.scrollX, y: r.y + window.scrollY, rw: r.width, rh: r.height,
                    broken: [...document.images].filter(im => !im.complete || im.naturalWidth === 0).length}; }""")
        shot = page.screenshot(clip={"x": info["x"], "y": info["y"], "width": info["rw"], "height": info["rh"]},
                               full_page=True)
        requests, errors = list(rec.requests), list(rec.errors)
    assert info["complete"] and (info["w"], info["h"]) == (fit.camera.width_px, fit.camera.height_px)
    assert info["broken"] == 0
    assert errors == []
    outside = [u for u in requests if not (u.startswith("data:") or u == url)]
    assert outside == [], outside
    img = cv2.imdecode(np.frombuffer(shot, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[0] > 100 and img.std() > 20, "the overlay region of the screenshot is blank"
    # the screenshot shows the overlay image itself: compare with the PNG, resized to the shown size
    png = cv2.imread(str(out / "overlay.png"))
    png = cv2.resize(png, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
    assert np.abs(img.astype(int) - png.astype(int)).mean() < 12


def test_report_shows_each_landmarks_provenance_and_whether_the_examiner_moved_it(rendered):
    """The examiner files where every landmark came from (detector, registration, import, examiner) and which
    ones they moved: the report lists it per landmark, escaped."""
    from digibot.schemas import Origin
    from render import report

    res, fit, _ = rendered
    case = Case.load(res.case_path)
    face = case.face_landmarks[0].model_copy(update={"origin": Origin(kind="detector", source="<b>dlib 19.24</b>",
                                                                      moved=True)})
    skull = case.skull_landmarks[0].model_copy(update={"origin": Origin(kind="registration", source="embedded skull")})
    case = case.model_copy(update={"face_landmarks": [face, *case.face_landmarks[1:]],
                                   "skull_landmarks": [skull, *case.skull_landmarks[1:]]})
    text = report.build_html(report.ReportInputs(case, fit))
    assert "moved by the examiner" in text and "placed by" in text
    assert "&lt;b&gt;dlib 19.24&lt;/b&gt;" in text and "<b>dlib" not in text
    row = re.search(rf"<tr><td>{face.name}</td>.*?</tr>", text).group(0)
    assert "<td>detector</td>" in row and "<td>yes</td>" in row
    row = re.search(rf"<tr><td>{skull.name}</td><td>[-\d.]+</td>.*?</tr>", text).group(0)
    assert "<td>registration</td><td>embedded skull</td><td>no</td>" in row
