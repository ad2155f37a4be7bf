"""Synthetic photographs with known truth: the embedded skull under a drawn soft-tissue layer."""
import json
from pathlib import Path

import numpy as np
import pytest

from digibot.schemas import Case
from fitting import camera as camlib
from digibot import imageio
from synth import case as synth_case
from synth import heads
from synth import photo
from synth import skin
from synth import cli as synth_cli

COARSE = dict(pitch_mm=2.5, bridge_pitch_mm=4.0, smooth_iterations=5)


@pytest.fixture(scope="module")
def head():
    return heads.embedded_head(7, skin.SkinParams(seed=7, **COARSE))


def test_skin_covers_the_skull_with_the_drawn_depths(head):
    # every bone point lies inside the closed skin
    assert head.skin.is_watertight
    sample = head.skull.vertices[:: max(1, len(head.skull.vertices) // 400)]
    assert head.skin.contains(sample).mean() > 0.995
    # over the landmarks the table has depths for, the skin is about as thick as drawn (not the mean)
    for name, drawn in head.drawn_mm.items():
        assert 0 < head.depths_mm[name] < drawn + 9.0, (name, drawn, head.depths_mm[name])
    assert np.median([abs(head.depths_mm[n] - d) for n, d in head.drawn_mm.items()]) < 4.0


def test_the_depths_are_drawn_per_seed_not_the_table_means(head):
    from fitting.tissue import load_table

    table = load_table()
    other = heads.embedded_head(8, skin.SkinParams(seed=8, **COARSE))
    # the thicknesses (bone-normal pairs) are drawn; positional relations (fixed direction, offset) are not
    thick = {n for n, t in table.items() if t.direction == "normal"}
    assert set(head.drawn_mm) == thick & set(head.depths_mm) and len(head.drawn_mm) >= 10
    assert any(abs(head.drawn_mm[n] - other.drawn_mm[n]) > 0.5 for n in head.drawn_mm)
    assert any(abs(head.drawn_mm[n] - table[n].depth_mm) > 0.5 for n in head.drawn_mm)


def test_relation_pairs_are_placed_by_their_own_definition(head):
    """Subnasale, soft zygion and the canthi are not the skin along the bone normal: subnasale and soft zygion
    are the first skin hit within 15 deg of the table's direction (forward, lateral), a canthus lies on the
    skin in front of the orbit's opening, medial of ectoconchion (the table's relation)."""
    bone = {lm.name: np.asarray(lm.xyz_mm) for lm in head.skull_landmarks}
    _, dist, _ = head.skin.nearest.on_surface(np.array(list(head.skin_points_mm.values())))
    assert dist.max() < 0.05  # every skin point lies on the skin
    for facial, cranial, axis in (("subnasale", "anterior_nasal_spine", (1, 0, 0)),
                                  ("soft_zygion_l", "zygion_l", (0, 1, 0)), ("soft_zygion_r", "zygion_r", (0, -1, 0))):
        v = head.skin_points_mm[facial] - bone[cranial]
        assert np.degrees(np.arccos(v @ axis / np.linalg.norm(v))) <= 15.0 + 1e-6, facial
        assert "first skin hit" in head.placed_by[facial]
    for side, medial in (("l", -1), ("r", 1)):
        v = head.skin_points_mm[f"ectocanthion_{side}"] - bone[f"ectoconchion_{side}"]
        assert v[0] > 2.0 and medial * v[1] > 0, (side, v)  # in front of the rim and medial of it
        assert "forward (+x) to the skin" in head.placed_by[f"ectocanthion_{side}"]
    assert "soft_nasion" not in head.placed_by  # thickness pairs stay along the normal


def _png_chunks(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    i, out = 8, []
    while i < len(data):
        n = int.from_bytes(data[i : i + 4], "big")
        out.append(data[i + 4 : i + 8].decode())
        i += 12 + n
    return out


def test_case_has_truth_visible_landmarks_and_a_photo_without_metadata(head, tmp_path):
    cam = heads.head_camera(head, 10, -5, 2, 50, 240, 320)
    res = synth_case.synthesize(tmp_path, head, cam, case_id="t", seed=7)
    case = Case.load(res.case_path)
    assert case.truth == cam and case.photo.focal.focal_35mm is None  # the fit is told only the range
    case.photo.original.verify()
    assert set(_png_chunks(res.photo_path)) <= {"IHDR", "IDAT", "IEND"}, "no EXIF or text chunks"
    img = imageio.read_rgb(res.photo_path)
    assert img.shape == (320, 240, 3)
    names = {lm.name for lm in case.face_landmarks}
    assert {"soft_nasion", "subnasale", "ectocanthion_l", "ectocanthion_r", "soft_pogonion"} <= names
    # every listed landmark is where the true camera sees its skin point, on the head, not the backdrop
    for lm in case.face_landmarks:
        np.testing.assert_allclose(lm.uv_px, camlib.project(cam, head.skin_points_mm[lm.name][None])[0], atol=1e-6)
        assert res.rendering.mask[round(lm.uv_px[1]), round(lm.uv_px[0])]
    # head on the backdrop: skin-coloured inside the silhouette, grey-blue outside
    inside, outside = img[res.rendering.mask].mean(0), img[~res.rendering.mask].mean(0)
    assert inside[0] > inside[2] + 30 and outside[2] > outside[0]


def test_landmarks_hidden_by_the_head_are_left_out(head, tmp_path):
    cam = heads.head_camera(
        head, 80, 0, 0, 50, 240, 320
    )  # near profile: the face turned to its left shows its right side
    res = synth_case.synthesize(tmp_path, head, cam, seed=7)
    names = {lm.name for lm in res.case.face_landmarks}
    assert "soft_zygion_r" in names and "soft_zygion_l" not in names
    assert "soft_zygion_l" in res.case.notes


def test_synth_cli_writes_a_case(tmp_path, capsys):
    rc = synth_cli.main(["--out", str(tmp_path / "c"), "--camera", "0,0,0,85", "--size", "120x160",
                         "--seed", "3", "--voxel-mm", "3"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    case = Case.load(out["case"])
    assert abs(case.truth.focal_35mm - 85) < 1e-9 and case.photo.width_px == 120


def test_synth_cli_rejects_a_bad_camera(capsys):
    with pytest.raises(SystemExit):
        synth_cli.main(["--out", "x", "--camera", "0,0,85"])
    assert "yaw,pitch,roll,f35" in capsys.readouterr().err


BIELEFELD = Path(__file__).parent / "data" / "head-bielefeld-landmarks.json"


@pytest.mark.skipif(not (Path(__file__).parents[2] / "shared" / "data" / "head-bielefeld").is_dir(),
                    reason="../shared/data/head-bielefeld is not here (tests that read ../shared only)")
def test_a_real_skin_photographed_with_its_landmarks(tmp_path):
    head = heads.annotated_head(BIELEFELD)
    cam = heads.head_camera(head, -15, 5, 0, 50, 180, 240)
    res = synth_case.synthesize(tmp_path, head, cam, seed=1)
    names = {lm.name for lm in res.case.face_landmarks}
    assert {"ectocanthion_l", "ectocanthion_r", "soft_nasion", "subnasale"} <= names
    for lm in res.case.face_landmarks:
        assert res.rendering.mask[round(lm.uv_px[1]), round(lm.uv_px[0])]
    # realistic tissue: a few mm at nasion, about a centimetre or more under the nose
    assert 2 < head.depths_mm["nasion"] < 12 and head.depths_mm["anterior_nasal_spine"] > 8


def test_grow_skin_rejects_bad_depths(head):
    pts = np.zeros((2, 3))
    with pytest.raises(ValueError, match="one depth per landmark"):
        skin.grow_skin(head.skull, pts, [5.0])
    with pytest.raises(ValueError, match="must be finite"):
        skin.grow_skin(head.skull, pts, [5.0, -1.0])
    with pytest.raises(ValueError, match="must be finite"):
        skin.grow_skin(head.skull, pts, [5.0, float("nan")])


def test_face_colours_paint_without_moving_anything(head):
    cam = heads.head_camera(head, 0, 0, 0, 50, 120, 160)
    col = photo.face_colours(head.skin, head.skin_points_mm)
    plain, r0 = photo.render_photo(head.skin, cam, seed=1)
    painted, r1 = photo.render_photo(head.skin, cam, seed=1, vertex_rgb=col)
    np.testing.assert_array_equal(r0.depth_mm, r1.depth_mm)
    assert np.abs(painted.astype(int) - plain).max() > 60, "lips, brows and eyes should show"
    # the pupils are dark, at the eyes (inward of the outer corners of the eyes)
    assert col.min() < 0.1 and (col.max(axis=1) < 0.1).sum() > 3
