"""digibot fit writes the match evidence (scores, LR with interval and verbal scale, caveat) into FitResult, and
the report shows it; a fit with an evidence-integrity warning gets "not assessable" with the reason."""
import numpy as np
import pytest
from fit_helpers import skin_case

from digibot.schemas import Case, FileRef, FitResult, Landmark2D, MatchEvidence, Photo
from fitting import landmarks as lmk
from fitting.cli import main as fit_main
from render.report import match_section

REPO = lmk.REPO
SKULL = REPO / "data" / "skull-oded" / "skull_mm.ply"


@pytest.fixture(scope="module")
def setup():
    return skin_case(lmk.SET_10)


def _fit(setup, tmp_path, uv=None, names_map=None):
    ann, names, cam, uv0 = setup
    uv = uv0 if uv is None else uv
    facial = lmk.facial_names(names)
    if names_map:
        facial = [names_map.get(f, f) for f in facial]
    face = [Landmark2D(name=f, uv_px=tuple(p)) for f, p in zip(facial, uv)]
    c = Case(case_id="m", skull=FileRef.of(SKULL), skull_landmarks=ann.get(names), face_landmarks=face,
             photo=Photo(original=FileRef.of(REPO / "data" / "photos" / "astronaut.png"), width_px=3000,
                         height_px=4000, landmarks_only=True))
    p, out = tmp_path / "case.json", tmp_path / "fit.json"
    c.save(p)
    code = fit_main([str(p), "--out", str(out)])
    return code, FitResult.load(out)


def test_fit_writes_a_bounded_lr_with_interval_verbal_scale_and_caveat(setup, tmp_path, capsys):
    from matching.calibration import CalibrationModel

    code, fit = _fit(setup, tmp_path / "own")
    m = fit.match
    assert code == 0 and m is not None and m.assessable and not m.reasons
    cal = CalibrationModel.load()
    assert cal.elub_log10[0] <= m.log10_lr <= cal.elub_log10[1]
    assert m.log10_lr_ci95[0] <= m.log10_lr <= m.log10_lr_ci95[1]
    assert m.verbal_enfsi and m.verbal_meprocs and len(m.calibration_sha256) == 64
    assert set(cal.features) <= {k for k, v in m.scores.items() if v is not None}
    assert "not an identification" in m.caveat and cal.provenance.population in m.caveat
    assert "log10 LR" in capsys.readouterr().out
    html = match_section(m)
    assert f"{m.log10_lr:+.2f}" in html and m.verbal_enfsi in html and "not an identification" in html


def test_another_face_scores_lower_than_the_skulls_own(setup, tmp_path):
    _, own = _fit(setup, tmp_path / "own")
    ann, names, cam, uv = setup
    c = uv.mean(axis=0)
    other = c + (uv - c) * np.array([1.12, 0.92])  # a face 12 % wider and 8 % shorter in the image
    _, oth = _fit(setup, tmp_path / "other", uv=other + np.random.default_rng(0).normal(0, 2.0, uv.shape))
    assert oth.match.log10_lr < own.match.log10_lr


def test_integrity_warning_gives_not_assessable_with_the_reason(setup, tmp_path):
    swap = {f: (f[:-1] + ("r" if f.endswith("_l") else "l")) for f in lmk.facial_names(setup[1]) if f[-2:] in
            ("_l", "_r")}
    code, fit = _fit(setup, tmp_path, names_map=swap)
    codes = {w.code for w in fit.warnings}
    assert codes & {"facing_away", "focal_at_bound", "not_converged"}
    m = fit.match
    assert not m.assessable and m.log10_lr is None and m.reasons
    assert m.verbal_meprocs == "not assessable"
    html = match_section(m)
    assert "Not assessable" in html and m.reasons[0][:40] in html and "LR +" not in html


def test_section_of_a_fit_without_match_evidence_says_so():
    assert "Not computed" in match_section(None)
    html = match_section(MatchEvidence(assessable=True, scores={"tissue": -1.0}))
    assert "not a likelihood ratio" in html
