"""The fit's uncertainty drawn where the examiner looks: a 95 % band about the skull's outline and a 95 % ellipse
per landmark, over the overlay (docs/fitting.md "Uncertainty the examiner sees").

The band is fitting.uncertainty.band on the tissue MAP fit's camera posterior as the fit file records it
(FitResult.covariance over fitting.tissue_case.CAMERA_PARAMETERS, 7 × 7): 200 camera draws; at 200 points of
the skull's silhouette under the fitted camera, the 2.5–97.5 % range of where the draws' silhouettes cross
the outline's normal, its half-width × TissueModel.band_scale (frozen on the training population). The draws
are parametrized about a reference point of the face; the fit file keeps the fitted skin points' centroid
(FitResult.paper.origin_mm), a few mm from the fit's own (the prior's mean skin centroid): a rotation about one
or the other differs by a translation of |δω| × that distance, ~0.1 mm for a 1° draw — below a pixel.
The ellipses are the fit's per-landmark covariances (LandmarkResidual.ellipse_cov_px2: where the skull's
landmark with its tissue projects; placement noise not included), drawn at χ²₂ 95 % = 5.991.
Everything is computed in the ORIGINAL photograph's px and carried through the enhancement chain as points.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

BAND_RGB = (60, 200, 255)
ELLIPSE_RGB = (255, 150, 30)
CHI2_2_95 = 5.991464547107979
N_POINTS = 200
N_DRAWS = 200
SEED = 0  # the band's draws: a report renders the same band every time
SMOOTH_POINTS = 9  # the band's edges drawn as a running median over this many outline points (smooth_band)
SILHOUETTE_FACES = 20000  # the skull decimated to this many faces for its silhouette (px-level outline)


def tissue_posterior(fit) -> bool:
    """The fit file has the tissue MAP fit's camera posterior (CAMERA_PARAMETERS, 7 × 7) and a reference point."""
    from fitting.tissue_case import CAMERA_PARAMETERS

    return (fit.covariance is not None and list(fit.parameters) == CAMERA_PARAMETERS and fit.paper is not None)


def camera_draws(fit, rng: np.random.Generator, k: int = N_DRAWS):
    """k cameras (fitting.uncertainty.Camera) from a FitResult's camera posterior (tissue_posterior)."""
    from fitting import uncertainty as unc
    from fitting.camera import rodrigues
    from fitting.tissue_fit import centroid_T

    cam = fit.camera
    R, t = np.asarray(cam.rotation, float), np.asarray(cam.translation_mm, float)
    c = np.asarray(fit.paper.origin_mm, float)
    T = R @ c + t
    f = cam.focal_px
    th = np.array([0.0, 0.0, 0.0, f * T[0] / T[2], f * T[1] / T[2], math.log(f / T[2]), math.log(f)])
    L = np.linalg.cholesky(np.asarray(fit.covariance, float) + 1e-18 * np.eye(7))
    out = []
    for _ in range(k):
        d = th + L @ rng.normal(size=7)
        Rd = rodrigues(d[:3]) @ R
        out.append(unc.Camera(Rd, centroid_T(d) - Rd @ c, math.exp(d[6]), cam.cx_px, cam.cy_px))
    return out


def skull_band(fit, vertices: np.ndarray, faces: np.ndarray, scale: float | None = None, seed: int = SEED):
    """(points (n, 2) px on the skull's outline under the fitted camera, outward normals (n, 2), band (n, 2) px:
    the signed 95 % range along each normal). ValueError when the fit has no tissue posterior."""
    from fitting import uncertainty as unc
    from fitting.tissue_fit import TissueModel

    if not tissue_posterior(fit):
        raise ValueError("no band: the fit has no tissue MAP posterior (fit with the tissue model)")
    scale = TissueModel().band_scale if scale is None else scale
    cam = fit.camera
    fc = unc.Camera(np.asarray(cam.rotation, float), np.asarray(cam.translation_mm, float), cam.focal_px,
                    cam.cx_px, cam.cy_px)
    V, F = np.asarray(vertices, float), np.asarray(faces)
    if len(F) > SILHOUETTE_FACES:
        import fast_simplification

        V, F = fast_simplification.simplify(V, F, target_reduction=1 - SILHOUETTE_FACES / len(F))
        V, F = np.asarray(V, float), np.asarray(F)
    uv = fc.project(V)
    lo = np.floor(uv.min(axis=0) - 20).astype(int)
    hi = np.ceil(uv.max(axis=0) + 20).astype(int)
    box = (int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    pts, nrm = unc.outline(unc.silhouette_mask(V, F, fc, box), box, N_POINTS)
    draws = camera_draws(fit, np.random.default_rng(seed))
    return pts, nrm, unc.band(V, fc, draws, pts, nrm, scale)


def ellipse_points(centre, cov2, n: int = 48) -> np.ndarray:
    """(n, 2) px on the 95 % ellipse of covariance (a, b, c) = [[a, b], [b, c]] px² about centre."""
    a, b, c = cov2
    w, U = np.linalg.eigh(np.array([[a, b], [b, c]], float))
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    unit = np.stack((np.cos(ang), np.sin(ang)), axis=1)
    return np.asarray(centre, float) + (unit * np.sqrt(np.maximum(w, 0) * CHI2_2_95)) @ U.T


def draw(img: np.ndarray, polygons: dict, opacity: float = 0.35) -> np.ndarray:
    """The band (polygons 'outer', 'inner': (n, 2) px closed) filled translucent with its edges, and each
    ellipse (polygons 'ellipses': list of (m, 2) px) outlined; img (H, W, 3) uint8 RGB; returns a copy."""
    import cv2

    out = np.ascontiguousarray(img.copy())
    s = max(out.shape[:2]) / 1000.0
    th = max(1, round(1.5 * s))
    fix = lambda p: np.round(np.asarray(p) * 16).astype(np.int32).reshape(-1, 1, 2)  # shift=4
    if "outer" in polygons:
        band = band_mask(out.shape[:2], polygons["outer"], polygons["inner"])
        out[band] = ((1 - opacity) * out[band] + opacity * np.array(BAND_RGB)).astype(np.uint8)
        edges, _ = cv2.findContours(band.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, edges, -1, BAND_RGB, th, cv2.LINE_AA)
    for e in polygons.get("ellipses", []):  # to scale, with a dot at the projected landmark
        cv2.polylines(out, [fix(e)], True, ELLIPSE_RGB, th, cv2.LINE_AA, 4)
        cv2.circle(out, tuple(fix(np.mean(e, axis=0))[0, 0]), 16, ELLIPSE_RGB, -1, cv2.LINE_AA, 4)
    return out


def band_mask(shape, outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """(H, W) bool: the union of the quadrilaterals between consecutive outline points' inner and outer edges
    (outer, inner (n, 2) px, closed). Not the outer polygon minus the inner one: where the outline turns
    sharply (a notch, a concave stretch) neighbouring normals cross, the edge polygons self-intersect, and
    an even-odd fill and their polylines drew zigzags and gaps that are not in the band."""
    import cv2

    o, i = np.asarray(outer, float), np.asarray(inner, float)
    n = len(o)
    mask = np.zeros(shape, np.uint8)
    for k in range(n):
        j = (k + 1) % n
        quad = np.round(np.array([o[k], o[j], i[j], i[k]]) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(mask, [quad], 1, cv2.LINE_8, 4)
    return mask > 0


def legend(img: np.ndarray, band_note: str, ellipse_px: float | None = None) -> np.ndarray:
    """A key in the top-left corner: the band and the ellipses (their largest extent, ellipse_px, since small
    ones hide under their own line), and why a band is missing; returns a copy."""
    import cv2

    out = np.ascontiguousarray(img.copy())
    s = max(out.shape[:2]) / 1000.0
    rows = [("skull outline, 95 % band (camera posterior)", BAND_RGB),
            ("landmark, 95 % ellipse to scale (camera + tissue)"
             + (f": at most {ellipse_px:.0f} px across" if ellipse_px is not None else ": none recorded"), ELLIPSE_RGB)]
    if band_note:
        rows.append((band_note, (255, 255, 255)))
    line, x0, y0 = round(28 * s), round(12 * s), round(12 * s)
    box = out[y0: y0 + line * len(rows) + round(10 * s), x0: x0 + round(480 * s)]
    box[:] = (0.35 * box).astype(np.uint8)
    for i, (text, rgb) in enumerate(rows):
        cy, cx = y0 + round(18 * s) + i * line, x0 + round(18 * s)
        cv2.rectangle(out, (cx - round(7 * s), cy - round(7 * s)), (cx + round(7 * s), cy + round(7 * s)), rgb, -1)
        cv2.putText(out, text, (cx + round(16 * s), cy + round(6 * s)), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * s,
                    (255, 255, 255), max(1, round(1.2 * s)), cv2.LINE_AA)
    return out


def polygons(fit, vertices, faces, chain=()) -> tuple[dict, str]:
    """The band's outer and inner edges and the landmarks' ellipses in the ORIGINAL px, carried through the
    enhancement chain when given; and a note when there is no band (empty otherwise)."""
    out, note = {}, ""
    try:
        pts, nrm, b = skull_band(fit, vertices, faces)
        b, nrm = smooth_band(b), smooth_band(nrm)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-12)[:, None]
        out["outer"], out["inner"] = pts + b[:, 1:2] * nrm, pts + b[:, 0:1] * nrm
    except ValueError as e:
        note = str(e)
    out["ellipses"] = [ellipse_points(r.projected_px, r.ellipse_cov_px2) for r in fit.residuals
                       if r.ellipse_cov_px2 is not None]
    if chain:
        from processing.enhance import to_enhanced

        move = lambda P: np.asarray(to_enhanced(chain, np.asarray(P, float)), float)
        out = {k: ([move(e) for e in v] if k == "ellipses" else move(v)) for k, v in out.items()}
    return out, note


def largest_ellipse_px(polys: dict) -> float | None:
    """The largest extent (px) of the drawn ellipses, or None without any."""
    e = polys.get("ellipses") or []
    return max(float(np.ptp(p, axis=0).max()) for p in e) if e else None


def smooth_band(b: np.ndarray, k: int = SMOOTH_POINTS) -> np.ndarray:
    """Columns of b (n, 2) — the band's edges, px, or the outline's normals — each a running median over k
    neighbouring points of the closed outline: for display only (each point's rim vertex is picked on its own
    and its normal comes from the pixel contour, so raw edges jitter from point to point)."""
    n = len(b)
    idx = (np.arange(n)[:, None] + np.arange(k)[None, :] - k // 2) % n
    return np.median(b[idx], axis=1)


def landmark_intervals(fit) -> list[list]:
    """Per landmark: name, projected (u, v) px, and the 95 % interval of u and of v (± 1.96 SD) px, from
    its ellipse; '—' where the fit has none."""
    rows = []
    for r in fit.residuals:
        u, v = r.projected_px
        if r.ellipse_cov_px2 is None:
            rows.append([r.name, f"{u:.1f}", f"{v:.1f}", "—", "—"])
            continue
        a, _, c = r.ellipse_cov_px2
        su, sv = 1.959963984540054 * math.sqrt(max(a, 0)), 1.959963984540054 * math.sqrt(max(c, 0))
        rows.append([r.name, f"{u:.1f}", f"{v:.1f}", f"{u - su:.1f} – {u + su:.1f}", f"{v - sv:.1f} – {v + sv:.1f}"])
    return rows


def model_ids(case, loss: str | None) -> dict[str, str]:
    """The model_id this digibot's tissue MAP fit gives this case with the outline off and on (as
    fitting.tissue_case.fit_tissue_case computes it), to say which model a fit file used."""
    from fitting import outline as ol
    from fitting import tissue
    from fitting.fit_case import pairs_of
    from fitting.tissue_case import model_for
    from fitting.tissue_pairs import model_id

    base = tissue.load_table()
    table = tissue.with_overrides(base, case.tissue)
    cranial = [p.cranial for p in pairs_of(case)]
    table_all = {**table, **{c: tissue.generic_depth(c, base) for c in cranial if c not in table}}
    pairs = tissue.load_pairs()
    model = model_for(None if loss in (None, "none") else loss)
    return {mode: model_id(table_all, model, ol.model_settings(mode), pairs=pairs) for mode in ol.OUTLINE_MODES}


def model_rows(case, fit) -> list[list]:
    """The model a result used, so it can be reproduced: table, directions, priors, outline, model_id, version."""
    import digibot
    from fitting import outline as ol
    from fitting import tissue
    from fitting.tissue_case import model_for

    rows = []
    table = [f for f in fit.opened_files if Path(f.path).name == Path(tissue.TABLE).name]
    rows.append(["tissue table", f"{tissue.TABLE.name}" + (f" (SHA-256 {table[0].sha256})" if table else "")])
    rows.append(["case overrides", ", ".join(f"{t.landmark} {t.depth_mm:g} ± {t.sd_mm:g} mm" for t in case.tissue)
                 or "none"])
    pairs = tissue.load_pairs()
    rows.append(["directions", "; ".join(f"{r.name}: {pairs[r.name].direction.model}" for r in fit.residuals
                                         if r.name in pairs) or "—"])
    loss = None if fit.loss in (None, "none") else fit.loss
    try:
        m = model_for(loss)
        rows.append(["priors", ", ".join(f"{k} {v:g}" for k, v in m.as_dict().items())])
    except ValueError:
        rows.append(["priors", f"— (loss {fit.loss}: not the tissue MAP fit)"])
    if fit.model_id is None:
        rows.append(["outline", "— (no tissue MAP fit)"])
    else:
        try:
            ids = model_ids(case, loss)
            mode = next((k for k, v in ids.items() if v == fit.model_id), None)
        except ValueError as e:
            mode, ids = None, {"error": str(e)}
        settings = ", ".join(f"{k} {v:g}" for k, v in ol.OutlineSettings().as_dict().items())
        said = {"off": "off", "on": f"on ({settings})",
                None: "NOT REPRODUCED: this digibot's table, directions and priors give another model_id"}
        rows.append(["outline", said[mode]])
    rows.append(["model_id", fit.model_id or "—"])
    rows.append(["digibot version", digibot.__version__])
    return rows
