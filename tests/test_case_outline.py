"""The face outline in the case (Photo.outline): schema, validation, import (cases/outline_io.py, docs/case.md)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cases import landmark_io, outline_io
from digibot import paths
from digibot.schemas import Case, OutlinePolyline
from test_badinput_common import assert_user_error, cli

SCHEMAS = Path(__file__).parent / "data" / "schemas"
PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "photos"
PORTRAIT, DLIB, MEDIAPIPE = (PHOTOS / "astronaut.png", PHOTOS / "astronaut_dlib_68.csv",
                             PHOTOS / "astronaut_mediapipe_facemesh.csv")
needs_photos = pytest.mark.skipif(not DLIB.is_file(), reason="the shared test portrait is not here")


def _case(outline) -> dict:
    d = json.loads((SCHEMAS / "Case-v4.json").read_text())
    d["photo"]["outline"] = outline
    return d


def _line(points, sd=2.0, label="jaw"):
    return {"label": label, "points_px": points, "sd_px": sd, "source": "examiner"}


def test_a_version_3_case_loads_with_no_outline():
    case = Case.load(SCHEMAS / "Case-v3.json")
    assert case.photo.outline == []


def test_the_stored_version_4_case_keeps_its_outline():
    case = Case.load(SCHEMAS / "Case-v4.json")
    assert [o.label for o in case.photo.outline] == ["jaw", "cheek_l"]
    assert case.photo.outline[1].sds() == [4.0, 3.5]
    assert case.photo.outline[0].sds() == [3.0] * 5


@pytest.mark.parametrize("outline, field", [
    ([_line([[10, 10], [3100, 20]])], "photo.outline[0] (jaw).points_px[1] at (3100.0, 20.0) px lies outside"),
    ([_line([[10, 10], [20, 20]]), _line([[5, -3], [6, 6]], label="forehead")],
     "photo.outline[1] (forehead).points_px[0]"),
    ([_line([[10, 10], [20, 20]], sd=0.0)], "sd_px[0] is 0.0: a placement SD must be > 0 px"),
    ([_line([[10, 10], [20, 20]], sd=[1.0, -2.0])], "sd_px[1] is -2.0"),
    ([_line([[10, 10], [20, 20], [30, 30]], sd=[1.0, 2.0])], "sd_px: 2 SDs for 3 points"),
    ([_line([[10, 10]])], "points_px"),
    ([{**_line([[10, 10], [20, 20]]), "label": "chin"}], "label"),
])
def test_a_bad_outline_is_refused_naming_the_field(tmp_path, outline, field):
    p = tmp_path / "c.json"
    p.write_text(json.dumps(_case(outline)))
    with pytest.raises(ValueError) as e:
        Case.load(p)
    assert field in str(e.value)
    assert "Traceback" not in str(e.value)


def test_the_fit_cli_refuses_an_outline_outside_the_image_in_one_line(tmp_path, capsys):
    p = tmp_path / "c.json"
    p.write_text(json.dumps(_case([_line([[10, 10], [10, 4200]])])))
    rc, _, err = cli(capsys, "fit", p, "--out", tmp_path / "fit.json")
    assert_user_error(rc, err, "photo.outline[0] (jaw).points_px[1]")


def test_ibug_jaw_points_become_the_subjects_cheeks_and_jaw():
    # a U-shaped contour as dlib draws it: point 0 at the image-left ear, 8 at the chin, 16 at the right ear
    t = np.linspace(np.pi, 0, 17)
    xy = np.zeros((68, 2))
    xy[:17] = np.stack((500 + 200 * np.cos(t), 400 + 300 * np.sin(t)), axis=1)
    lines = {o.label: np.asarray(o.points_px) for o in outline_io.from_detector(xy, "test")}
    assert set(lines) == {"cheek_r", "jaw", "cheek_l"}
    assert lines["cheek_r"][:, 0].mean() < 500 < lines["cheek_l"][:, 0].mean()  # image-left is the subject's right
    assert lines["jaw"][:, 1].max() == pytest.approx(700.0)  # the chin point is on the jaw line
    assert all(o.source == "detector" and o.sds() == [outline_io.DETECTOR_SD_PX] * len(o.points_px)
               for o in outline_io.from_detector(xy))


def test_a_mask_outline_is_cut_into_labelled_ordered_stretches():
    h, w = 400, 300
    v, u = np.mgrid[:h, :w]
    mask = ((u - 150) / 100.0) ** 2 + ((v - 200) / 150.0) ** 2 <= 1.0  # a face-like ellipse
    lines = outline_io.from_mask(mask, "ellipse")
    got = {o.label: np.asarray(o.points_px) for o in lines}
    assert set(got) == {"jaw", "cheek_l", "cheek_r", "forehead"}
    assert got["jaw"][:, 1].min() > 200 and got["forehead"][:, 1].max() < 200
    assert got["cheek_l"][:, 0].min() > 150 > got["cheek_r"][:, 0].max()
    for p in got.values():  # ordered: consecutive points are neighbours on the contour
        assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() < 3 * outline_io.MASK_STEP_PX
        pts = np.asarray(p)
        r = ((pts[:, 0] - 150) / 100.0) ** 2 + ((pts[:, 1] - 200) / 150.0) ** 2
        assert np.all(np.abs(r - 1) < 0.05)


def test_an_empty_mask_is_a_clear_error():
    with pytest.raises(ValueError, match="no face pixels"):
        outline_io.from_mask(np.zeros((50, 50), bool))


@needs_photos
def test_case_new_imports_the_detectors_face_contour(tmp_path, capsys):
    out = tmp_path / "case"
    rc, so, err = cli(capsys, "case", "new", "--photo", PORTRAIT, "--skull", paths.SKULL_MESH,
                      "--face-landmarks", DLIB, "--out", out)
    assert rc == 0, err
    case = Case.load(out / "case.json")
    jaw = [o for o in case.photo.outline if o.label == "jaw"]
    assert len(jaw) == 1 and jaw[0].source == "detector"
    raw = landmark_io.read_2d(DLIB).raw_xy
    assert jaw[0].points_px[4] == pytest.approx(raw[8])  # iBUG 8, the chin, is the jaw line's middle
    assert "face outline: cheek_r (5 points, detector)" in so


@needs_photos
def test_case_new_imports_mediapipes_face_oval(tmp_path, capsys):
    out = tmp_path / "case"
    rc, _, err = cli(capsys, "case", "new", "--photo", PORTRAIT, "--skull", paths.SKULL_MESH,
                     "--face-landmarks", MEDIAPIPE, "--out", out)
    assert rc == 0, err
    labels = [o.label for o in Case.load(out / "case.json").photo.outline]
    assert labels == ["forehead", "cheek_l", "jaw", "cheek_r"]


@needs_photos
def test_case_new_takes_a_face_mask_and_refuses_one_of_another_size(tmp_path, capsys):
    from digibot.imageio import image_size, write_image

    w, h = image_size(PORTRAIT)
    v, u = np.mgrid[:h, :w]
    mask = ((((u - w / 2) / (w / 4)) ** 2 + ((v - h / 2) / (h / 3)) ** 2) <= 1).astype(np.uint8) * 255
    write_image(tmp_path / "mask.png", np.repeat(mask[..., None], 3, axis=2))
    out = tmp_path / "case"
    rc, _, err = cli(capsys, "case", "new", "--photo", PORTRAIT, "--skull", paths.SKULL_MESH,
                     "--face-mask", tmp_path / "mask.png", "--out", out)
    assert rc == 0, err
    seg = [o for o in Case.load(out / "case.json").photo.outline if o.source == "segmentation"]
    assert {o.label for o in seg} == {"jaw", "cheek_l", "cheek_r", "forehead"}
    write_image(tmp_path / "small.png", np.repeat(mask[:-10, :, None], 3, axis=2))
    rc, _, err = cli(capsys, "case", "new", "--photo", PORTRAIT, "--skull", paths.SKULL_MESH,
                     "--face-mask", tmp_path / "small.png", "--out", tmp_path / "case2")
    assert_user_error(rc, err, "small.png", "the mask is")
    assert not (tmp_path / "case2").exists()


def test_an_outline_polyline_is_a_plain_model():
    o = OutlinePolyline(label="forehead", points_px=[(1, 2), (3, 4)], sd_px=[1.0, 2.0], source="segmentation")
    assert o.sds() == [1.0, 2.0] and o.detail == ""
