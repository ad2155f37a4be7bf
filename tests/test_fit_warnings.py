"""Implausible fits are visible: warnings in the CLI output and FitResult; a non-converged fit exits 1;
every skull landmark is checked against the mesh; duplicate tissue overrides are refused."""
import numpy as np
import pytest
from fit_helpers import skin_case

from digibot.schemas import Case, FileRef, FitResult, Landmark2D, Landmark3D, Photo, TissueDepth
from fitting import landmarks as lmk
from fitting.cli import main
from fitting.synthetic import CameraDraw, place_camera

REPO = lmk.REPO
SKULL = REPO / "data" / "skull-oded" / "skull_mm.ply"
PHOTO = REPO / "data" / "photos" / "astronaut.png"


@pytest.fixture(scope="module")
def setup():
    """The embedded skull's 10 landmarks on the skin as the tissue model puts them, with 1 px of noise."""
    ann, names, _, uv = skin_case()
    return ann, names, uv + np.random.default_rng(0).normal(size=uv.shape)


def _case(setup, tmp_path, swap=False, move=None, keep=None, **change):
    ann, names, uv = setup
    face = []
    for f, p in zip(lmk.facial_names(names), uv):
        if keep is not None and f not in keep:
            continue
        p = np.asarray(p) + (move[1] if move and move[0] == f else 0.0)
        face.append(Landmark2D(name=lmk.side_swapped(f) if swap else f, uv_px=tuple(p)))
    c = Case(case_id="w", skull=FileRef.of(SKULL), skull_landmarks=ann.get(names),
             photo=Photo(original=FileRef.of(PHOTO), width_px=3000, height_px=4000,
                         landmarks_only=True), face_landmarks=face)  # synthetic landmarks
    c = c.model_copy(update=change)
    p = tmp_path / "case.json"
    c.save(p)
    return p


def _fit(case_path, tmp_path, *extra):
    out = tmp_path / "fit.json"
    code = main([str(case_path), "--out", str(out), *extra])
    return code, (FitResult.load(out) if out.exists() else None)


def _codes(fit):
    return [w.code for w in fit.warnings]


def test_correct_case_has_no_warning(setup, tmp_path, capsys):
    code, fit = _fit(_case(setup, tmp_path), tmp_path)
    assert code == 0 and fit.warnings == [] and "warning" not in capsys.readouterr().err


def test_left_right_swapped_landmarks_warn_that_the_skull_faces_away(setup, tmp_path, capsys):
    code, fit = _fit(_case(setup, tmp_path, swap=True), tmp_path)
    assert code == 0 and fit.converged  # it "converges": that is the trap
    assert abs(fit.head_pose_deg["yaw"]) > 90
    w = next(w for w in fit.warnings if w.code == "facing_away")
    assert w.value > 90 and w.limit == 90 and "swapped" in w.message
    assert "warning [facing_away]" in capsys.readouterr().err


def test_focal_length_on_a_bound_warns(setup, tmp_path):
    ann, names, _ = setup
    X = ann.points(names)
    cam = place_camera(CameraDraw(10.0, -5.0, 0.0, 300.0, 500.0, 0.0, 0.0), X.mean(axis=0), 139.0)  # past 200 mm
    uv = cam.project(X)
    code, fit = _fit(_case((ann, names, uv), tmp_path), tmp_path, "--no-tissue")
    assert code == 0 and fit.focal_at_bound and "focal_at_bound" in _codes(fit)
    w = fit.warnings[_codes(fit).index("focal_at_bound")]
    assert w.value == pytest.approx(200.0, rel=1e-6) and "upper bound" in w.message


def test_map_focal_length_past_the_range_warns(setup, tmp_path):
    """The tissue MAP fit (the default) flags a focal length at or past its prior's 2-SD edge, the range's
    bound: a 10 mm (35 mm-equivalent) lens close to the face pulls it below 28 mm; a 70 mm one does not. The
    pairs with a table figure, zygia and gonia included: the perspective is in the depth extent of the pairs,
    and a generic pair (prosthion) is free by 10 mm in every direction (docs/fitting.md, "Generic pairs"):
    with the 9 midface pairs alone the MAP stays at 39 mm, with the 10 of SET_10 at 35 mm."""
    import trimesh

    from fitting import tissue
    from fitting.tissue_pairs import build_priors

    ann, names, _ = setup
    wide = dict.fromkeys(names + ["zygion_l", "zygion_r", "gonion_l", "gonion_r"])
    names = [n for n in wide if n in tissue.load_table()]
    mesh = trimesh.load(SKULL, force="mesh", process=False)
    S = build_priors(mesh, names, ann.points(names), _table(names)).mean_skin()
    for f35, flagged in ((10.0, True), (70.0, False)):
        cam = place_camera(CameraDraw(25.0, -8.0, 2.0, f35, 800.0, 0.0, 0.0), S.mean(axis=0), 139.0)
        code, fit = _fit(_case((ann, names, cam.project(S)), tmp_path), tmp_path)
        assert code == 0 and fit.focal_at_bound == flagged and ("focal_at_bound" in _codes(fit)) == flagged
        if flagged:
            w = fit.warnings[_codes(fit).index("focal_at_bound")]
            assert w.value < 28.0 and "lower bound" in w.message


def _table(names):
    from fitting import tissue

    base = tissue.load_table()
    return {n: base[n] if n in base else tissue.generic_depth(n, base) for n in names}


def test_one_misplaced_pair_is_named(setup, tmp_path):
    code, fit = _fit(_case(setup, tmp_path, move=("soft_nasion", (0.0, 60.0))), tmp_path)
    assert code == 0
    out = [w for w in fit.warnings if w.code == "pair_outlier"]
    assert out and out[0].landmark == "soft_nasion" and out[0].value > out[0].limit


def test_fewer_than_six_pairs_warn(setup, tmp_path):
    keep = set(lmk.facial_names(lmk.SET_10)[:5])
    code, fit = _fit(_case(setup, tmp_path, keep=keep), tmp_path)
    assert code == 0 and "few_pairs" in _codes(fit)
    assert fit.warnings[_codes(fit).index("few_pairs")].value == 5


def test_non_converged_fit_is_written_flagged_and_exits_1(setup, tmp_path, monkeypatch, capsys):
    import fitting.exact

    monkeypatch.setattr(fitting.exact, "MAX_ITER", 0)  # no LM step: the noisy start is not a minimum
    code, fit = _fit(_case(setup, tmp_path), tmp_path, "--no-tissue")
    assert code == 1 and fit is not None and not fit.converged and "not_converged" in _codes(fit)
    assert "not converged" in capsys.readouterr().err


def test_an_unpaired_skull_landmark_off_the_mesh_is_refused(setup, tmp_path, capsys):
    ann, names, _ = setup
    extra = Landmark3D(name="gonion_l", xyz_mm=(500.0, 0.0, 0.0))  # not paired: no soft gonion given
    p = _case(setup, tmp_path, skull_landmarks=ann.get(names) + [extra])
    code, _ = _fit(p, tmp_path)
    assert code == 2 and "'gonion_l' lies" in capsys.readouterr().err


def test_duplicate_tissue_overrides_are_refused(setup, tmp_path, capsys):
    two = [TissueDepth(landmark="nasion", depth_mm=d, sd_mm=1.0) for d in (6.0, 9.0)]
    code, fit = _fit(_case(setup, tmp_path, tissue=two), tmp_path)
    err = capsys.readouterr().err
    assert code == 2 and fit is None and "'nasion'" in err and "tissue[1]" in err and len(err.strip().splitlines()) == 1


def test_the_case_path_is_printed_once(tmp_path, capsys, monkeypatch):
    p = tmp_path / "case.json"
    p.write_text("{}")
    assert main([str(p), "--out", str(tmp_path / "f.json")]) == 2
    err = capsys.readouterr().err
    assert err.count(str(p)) == 1 and len(err.strip().splitlines()) == 1
    monkeypatch.chdir(tmp_path)  # the path as typed, which the loader normalizes: still once
    assert main(["./case.json", "--out", "f.json"]) == 2
    assert capsys.readouterr().err.count("case.json") == 1
