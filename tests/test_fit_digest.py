"""The case digest: a fit records what it read; render refuses a fit of other inputs, naming the field;
notes and the enhancement chain do not invalidate a fit; an old fit without a digest still renders.
Also: fit and render resolve a case's relative paths by one rule when the case file is a symlink."""
import hashlib
import json
import shutil
from pathlib import Path
from typing import NamedTuple

import imageio.v3 as iio
import numpy as np
import pytest

from digibot.paths import SKULL_MESH
from digibot.schemas import FIT_SCHEMA_VERSION, Case, EnhanceStep, FileRef, FitResult, Landmark2D, Photo
from fitting import camera as camlib
from fitting import digest
from fitting import landmarks as lmk
from fitting.cli import main as fit_main
from render import cli as render_cli


class Made(NamedTuple):
    case_path: Path
    photo_path: Path


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A small case (120 × 160 px, a plain grey photograph) on the embedded skull, its face landmarks the
    bone landmarks' projections, and its fit by `digibot fit --no-tissue`."""
    d = tmp_path_factory.mktemp("digest")
    ann = lmk.embedded_skull_landmarks()
    X = ann.points(lmk.SET_10)
    cam = camlib.look_at_head(X.mean(axis=0), 15, -5, 2, 60, 120, 160, span_mm=140.0, fill=0.6)
    photo = d / "photo.png"
    iio.imwrite(photo, np.full((160, 120, 3), 128, np.uint8))
    face = [Landmark2D(name=f, uv_px=tuple(map(float, q)))
            for f, q in zip(lmk.facial_names(lmk.SET_10), camlib.project(cam, X))]
    case = Case(case_id="digest", skull=FileRef.of(SKULL_MESH), skull_landmarks=ann.get(lmk.SET_10),
                photo=Photo(original=FileRef.of(photo), width_px=120, height_px=160), face_landmarks=face)
    case_path = d / "case.json"
    case.save(case_path)
    fit_path = d / "fit.json"
    assert fit_main([str(case_path), "--out", str(fit_path), "--no-tissue"]) == 0
    return Made(case_path, photo), FitResult.load(fit_path), fit_path


def _edited(case: Case, **change) -> Case:
    return case.model_copy(update=change)


def test_the_fit_records_the_digest_of_what_it_read(made):
    res, fit, _ = made
    case = Case.load(res.case_path)
    assert fit.schema_version == FIT_SCHEMA_VERSION == 3 and fit.loss == "none"
    fields = digest.case_fields(case, digest.skull_file_sha256(case, res.case_path.parent))
    # the documented recipe, recomputed independently: canonical JSON (sorted keys, no whitespace), SHA-256
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    assert fit.case_digest == hashlib.sha256(text.encode()).hexdigest()
    assert set(fit.case_inputs) == set(digest.FIELDS)
    opened = {f.path: f.sha256 for f in fit.opened_files}
    skull = str(case.skull.resolve(res.case_path.parent))
    assert opened[skull] == fields["skull"]["file_sha256"] and any(p.endswith("tissue_depths.json") for p in opened)


def test_notes_and_the_enhancement_chain_do_not_invalidate_a_fit(made):
    res, fit, _ = made
    case = Case.load(res.case_path)
    photo = case.photo.model_copy(update={"chain": [EnhanceStep(op="median", params={"ksize": 3})],
                                          "enhanced": FileRef(path="enhanced.png")})
    edited = _edited(case, notes="re-read by a second examiner", photo=photo)
    assert digest.mismatch(edited, fit, res.case_path.parent) is None


@pytest.mark.parametrize("field", ["face_landmarks", "skull_landmarks", "tissue", "photo", "focal"])
def test_an_edit_of_what_the_fit_read_is_named(made, field):
    from digibot.schemas import TissueDepth

    res, fit, _ = made
    case = Case.load(res.case_path)
    if field == "face_landmarks":
        lm = case.face_landmarks[0]
        edited = _edited(case, face_landmarks=[Landmark2D(name=lm.name, uv_px=(lm.uv_px[0] + 1.0, lm.uv_px[1]))]
                         + case.face_landmarks[1:])
    elif field == "skull_landmarks":
        edited = _edited(case, skull_landmarks=case.skull_landmarks[:-1])
    elif field == "tissue":
        edited = _edited(case, tissue=[TissueDepth(landmark="nasion", depth_mm=6.0, sd_mm=1.0)])
    elif field == "photo":
        edited = _edited(case, photo=case.photo.model_copy(update={"width_px": 121}))
    else:
        edited = _edited(case, photo=case.photo.model_copy(update={"focal": case.photo.focal.model_copy(
            update={"max_35mm": 150.0})}))
    why = digest.mismatch(edited, fit, res.case_path.parent)
    assert why is not None and f"'{field}' changed" in why


def test_render_refuses_a_fit_of_an_edited_case(made, tmp_path, capsys):
    res, _, fit_path = made
    case = Case.load(res.case_path)
    lm = case.face_landmarks[1]
    moved = [lm.model_copy(update={"uv_px": (lm.uv_px[0], lm.uv_px[1] + 2.0)}) if x is lm else x
             for x in case.face_landmarks]
    p = res.case_path.parent / "edited.json"  # beside the original: the same relative paths
    _edited(case, face_landmarks=moved).save(p)
    assert render_cli.main([str(p), str(fit_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'face_landmarks' changed" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_fit_without_a_digest_still_renders_and_the_report_says_so(made, tmp_path, capsys):
    res, _, fit_path = made
    raw = json.loads(fit_path.read_text())
    for k in ("loss", "warnings", "case_digest", "case_inputs", "opened_files"):
        raw.pop(k)
    raw["schema_version"] = 1
    old = tmp_path / "fit-v1.json"
    old.write_text(json.dumps(raw))
    assert render_cli.main([str(res.case_path), str(old), "--out", str(tmp_path / "o")]) == 0
    assert "no case digest recorded" in (tmp_path / "o" / "report.html").read_text()


def test_fit_and_render_resolve_paths_beside_a_symlinked_case_file(made, tmp_path, capsys):
    """The case file lives in `real/` but is used through a symlink in `work/`, where its relative paths
    (skull.ply, photo.png) are: both commands look beside the link (digibot.paths.case_dir)."""
    res, _, _ = made
    case = Case.load(res.case_path)
    real, work = tmp_path / "real", tmp_path / "work"
    real.mkdir()
    work.mkdir()
    shutil.copy(case.skull.resolve(res.case_path.parent), work / "skull.ply")
    shutil.copy(res.photo_path, work / "photo.png")
    rel = case.model_copy(update={
        "skull": case.skull.model_copy(update={"path": "skull.ply"}),
        "photo": case.photo.model_copy(update={
            "original": case.photo.original.model_copy(update={"path": "photo.png"})})})
    rel.save(real / "case.json")
    (work / "case.json").symlink_to(real / "case.json")
    # through its real path: nothing beside it
    assert fit_main([str(real / "case.json"), "--out", str(tmp_path / "f0.json"), "--no-tissue"]) == 2
    err = capsys.readouterr().err  # the photograph is checked first, then the mesh: either is missing beside real/
    assert "does not exist" in err and ("photo.png" in err or "skull.ply" in err)
    link = work / "case.json"
    assert fit_main([str(link), "--out", str(tmp_path / "fit.json"), "--no-tissue"]) == 0
    assert render_cli.main([str(link), str(tmp_path / "fit.json"), "--out", str(tmp_path / "o")]) == 0
    html = (tmp_path / "o" / "report.html").read_text()
    assert "the fit was made from this case" in html and "missing" not in html


def test_the_report_shows_the_fit_warnings_first_and_the_digest_status(made):
    from digibot.schemas import FitWarning
    from render import report

    res, fit, _ = made
    case = Case.load(res.case_path)
    w = FitWarning(code="facing_away", message="the skull faces away", value=170.0, limit=90.0)
    warned = fit.model_copy(update={"warnings": [w]})
    html = report.build_html(report.ReportInputs(case, warned, res.case_path))
    box = html.index("id='fit-warnings'")
    assert box < html.index("<h2>") and "facing_away" in html[box:html.index("</div>", box)]
    assert "the fit was made from this case" in html
    assert "id='fit-warnings'" not in report.build_html(report.ReportInputs(case, fit, res.case_path))
