"""The default tissue fit on a real CT head it was not built from (head-vtk, its own CT figures left out of the
table): it must beat the bone as it is, and the generic pairs' treatment must beat a bone-normal cone on the
factor (docs/fitting.md, "Generic pairs"). A few seeded cameras; bench/tissue.py has the full figures."""
import numpy as np
import pytest

from digibot.schemas import FocalPrior
from fitting import landmarks as lmk
from fitting import tissue
from fitting.camera import f35_to_px
from fitting.solve import solve
from fitting.synthetic import CameraDraw, place_camera
from fitting.tissue_fit import fit_tissue
from fitting.tissue_pairs import DEFAULTS, NORMAL, build_priors

W, H = 3000, 4000
RANGE = (f35_to_px(28.0, W), f35_to_px(200.0, W))


@pytest.fixture(scope="module")
def head_vtk():
    import trimesh

    head = lmk.load_head(lmk.REPO / "tests" / "data" / "head-vtk-landmarks.json")
    bone = trimesh.load(lmk.REPO / head.skull.mesh, force="mesh", process=False)
    if head.skull.transform_matrix is not None:
        bone.apply_transform(np.asarray(head.skull.transform_matrix, float))
    have = {lm.name for lm in head.skin.landmarks}
    cranial = [c for c in lmk.FACIAL_OF if c in {lm.name for lm in head.skull.landmarks} and lmk.FACIAL_OF[c] in have]
    facial = lmk.facial_names(cranial)
    table = tissue.load_table(exclude_head="head-vtk")
    pri = build_priors(bone, cranial, head.skull.points(cranial), table, facial,
                       pairs=tissue.load_pairs(exclude_head="head-vtk"))
    V = np.asarray(bone.vertices)
    menton = head.skull.points(["menton"])[0]
    return pri, head.skin.points(facial), V[V[:, 2] > menton[2]][::20], cranial


def _overlay_px(fit, cam, V):
    from fitting import uncertainty as unc

    a = unc.Camera(fit.R, fit.t, fit.focal_px, fit.cx_px, fit.cy_px).project(V)
    return float(np.linalg.norm(a - cam.project(V), axis=1).mean())


def test_the_default_fit_beats_the_bone_and_the_old_generic_treatment_on_a_held_out_ct_head(head_vtk):
    pri, skin, V, cranial = head_vtk
    assert pri.shared.max() == 0.0  # every pair is generic once head-vtk's own figures are left out
    old = pri.subset(np.arange(len(cranial)))
    old.shared = np.ones(len(cranial))
    old.angle_sd_deg = np.array([DEFAULTS.get(c, NORMAL).angle_sd_deg for c in cranial])
    rng = np.random.default_rng(11)
    err = {"none": [], "old": [], "model": []}
    zyg = float(np.linalg.norm(skin[cranial.index("zygion_l")] - skin[cranial.index("zygion_r")]))
    for _ in range(12):
        draw = CameraDraw(rng.uniform(-25, 25), rng.uniform(-15, 15), rng.uniform(-5, 5), rng.uniform(35, 135),
                          rng.uniform(400, 800), 0.0, 0.0)
        cam = place_camera(draw, skin.mean(axis=0), zyg, W, H)
        uv = cam.project(skin) + rng.normal(size=skin.shape[:1] + (2,))
        err["none"].append(_overlay_px(solve(pri.anchor_mm, uv, (W, H), focal_prior=FocalPrior()), cam, V))
        err["old"].append(_overlay_px(fit_tissue(old, uv, (W, H), RANGE), cam, V))
        err["model"].append(_overlay_px(fit_tissue(pri, uv, (W, H), RANGE), cam, V))
    med = {k: float(np.median(v)) for k, v in err.items()}
    # measured: 21.4 px against 26.3 (none) and 27.8 (old)
    assert med["model"] < 0.9 * med["none"] and med["model"] < 0.85 * med["old"], med
