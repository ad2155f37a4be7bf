"""digibot compare: one skull against candidate photographs, ranked; bad input exits 2 naming the file."""
import json

import numpy as np
import pytest
import trimesh

from digibot.cli import main as digibot
from digibot.schemas import Case, FileRef, Landmark2D, Photo
from fitting import landmarks as lmk
from fitting import tissue
from fitting.synthetic import CameraDraw, place_camera

REPO = lmk.REPO
SKULL = REPO / "data" / "skull-oded" / "skull_mm.ply"


def _case(tmp_path, name, uv, names, ann):
    face = [Landmark2D(name=f, uv_px=tuple(p)) for f, p in zip(lmk.facial_names(names), uv)]
    c = Case(case_id=name, skull=FileRef.of(SKULL), skull_landmarks=ann.get(names),
             photo=Photo(original=FileRef.of(REPO / "data" / "photos" / "astronaut.png"), width_px=3000,
                         height_px=4000),
             face_landmarks=face)
    p = tmp_path / f"{name}.json"
    c.save(p)
    return p


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compare")
    ann = lmk.embedded_skull_landmarks()
    names = [n for n in lmk.FACIAL_OF if n in ann.as_dict()]
    mesh = trimesh.load(SKULL, force="mesh", process=False)
    table = tissue.load_table()
    model = {n: table[n] if n in table else tissue.generic_depth(n, table) for n in names}
    skin = tissue.offset_landmarks(mesh, {n: ann.points([n])[0] for n in names}, model)
    X = np.array([skin[n] for n in names])
    cam = place_camera(CameraDraw(10.0, -5.0, 2.0, 70.0, 700.0, 0.0, 0.0), X.mean(axis=0), 139.0)
    own = cam.project(X) + np.random.default_rng(0).normal(0, 2.0, (len(X), 2))
    # another face: the same skin stretched 12 % across and squeezed 8 % down
    Y = X.copy()
    c = X.mean(axis=0)
    Y[:, 1] = c[1] + 1.12 * (Y[:, 1] - c[1])
    Y[:, 2] = c[2] + 0.92 * (Y[:, 2] - c[2])
    other = cam.project(Y) + np.random.default_rng(1).normal(0, 2.0, (len(X), 2))
    return (_case(tmp, "skull", own, names, ann), _case(tmp, "own", own, names, ann),
            _case(tmp, "other", other, names, ann), tmp)


def test_compare_ranks_the_skulls_own_face_first(cases, capsys):
    skull, own, other, tmp = cases
    out = tmp / "cmp.json"
    assert digibot(["compare", str(skull), str(other), str(own), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if ln[:2] in ("1.", "2.")]
    assert lines[0].startswith(f"1. {own}") and "not an identification" in text
    res = json.loads(out.read_text())
    assert len(res) == 2 and {r["photo_id"] for r in res} == {"own", "other"}


def test_compare_bad_input_exits_2_naming_the_file(cases, tmp_path, capsys):
    skull, own, _, _ = cases
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**json.loads(own.read_text()), "photo": {"width_px": 3000}}))
    assert digibot(["compare", str(skull), str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "photo" in err and "Traceback" not in err
    assert digibot(["compare", str(skull), str(tmp_path / "missing.json")]) == 2


def test_compare_refuses_a_calibration_fitted_on_another_models_scores(cases, capsys):
    skull, own, _, _ = cases
    assert digibot(["compare", str(skull), str(own), "--model", "previous", "--fit", "free"]) == 2
    err = capsys.readouterr().err
    assert "'map' model" in err and "--model previous" in err and "Traceback" not in err
