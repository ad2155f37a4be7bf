"""Outline agreement: the skull's projected outline grown by the tissue prior against the face's outline.

Lilium's soft-tissue containment test, as a score: under the fitted camera, the skull's outline grown by the
prior's tissue should run along the face's outline (jaw line, cheeks, forehead), neither inside it nor
beyond it by more than the tissue's spread.

- The skull side is a point cloud (`outline_cloud`: OUTLINE_POINTS mesh vertices with outward normals,
  carried by the skull record, so a comparison needs no mesh) moved out along its normals by a depth field:
  the depths at the cranial landmarks (the prior's means, or a face's own) spread over the cloud by
  Gaussian-weighted averaging (DEPTH_KERNEL_MM) — the nearest landmarks' depths, smoothly.
- Its outline in the image is the convex hull of the projected cloud (a face outline is convex where it
  meets the background: jaw, cheeks, forehead), restricted to the part below FOREHEAD_MM above the
  supraorbital rims (hair covers the vault).
- `outline_score`: −½ mean over the face's outline points of (d / s)², d the distance (px) of each point to
  the grown outline, s = √(σ_px² + (m·σ_tissue)²) with m the magnification (px/mm) at the cloud's depth and
  σ_tissue the prior's median depth SD. A wrong skull misses the face's outline by its shape difference.

For the generated population the face's outline is the projected silhouette of its skin: the same cloud moved
out by that face's own landmark depths (`face_outline`). That skin is a smooth offset of the bone, with none
of the cheeks' fat or the lips' shape, so the score's strength here is an upper bound (docs/matching.md).
"""
from __future__ import annotations

import numpy as np

OUTLINE_POINTS = 3000
DEPTH_KERNEL_MM = 25.0
FOREHEAD_MM = 30.0


def outline_cloud(vertices, faces, rng: np.random.Generator, n: int = OUTLINE_POINTS):
    """(points (n, 3) mm, outward unit normals (n, 3)) sampled from a mesh's vertices (V, 3) and faces (F, 3);
    a normal pointing towards the mesh's centre is flipped (a mesh wound inside-out, or not closed)."""
    import trimesh

    m = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
    idx = rng.choice(len(m.vertices), min(n, len(m.vertices)), replace=False)
    P = np.asarray(m.vertices)[idx]
    N = np.asarray(m.vertex_normals)[idx]
    c = np.asarray(m.vertices).mean(axis=0)
    N = np.where((np.einsum("ij,ij->i", N, P - c) < 0)[:, None], -N, N)
    return P, N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)


def depth_field(points, landmarks, depths_mm) -> np.ndarray:
    """(n,) depth mm at each cloud point (n, 3): Gaussian-weighted mean of depths_mm (k,) at landmarks (k, 3)."""
    P, L = np.asarray(points, float), np.asarray(landmarks, float)
    d2 = (P * P).sum(axis=1)[:, None] + (L * L).sum(axis=1)[None, :] - 2.0 * P @ L.T
    w = np.exp(-0.5 * (d2 - d2.min(axis=1, keepdims=True)) / DEPTH_KERNEL_MM ** 2)  # shifted: no underflow
    return (w @ np.asarray(depths_mm, float)) / w.sum(axis=1)


def _project(X, R, t, f, cx, cy):
    Y = X @ np.asarray(R).T + np.asarray(t)
    return np.column_stack([f * Y[:, 0] / Y[:, 2] + cx, f * Y[:, 1] / Y[:, 2] + cy]), Y[:, 2]


def hull_outline(X, R, t, f, cx, cy, z_max_mm: float):
    """(hull polygon (h, 2) px in order, the hull points kept (k, 2) px): the convex hull of the cloud X (n, 3)
    projected; kept = its vertices whose skull-frame z is below z_max_mm."""
    from scipy.spatial import ConvexHull

    uv, _ = _project(X, R, t, f, cx, cy)
    h = ConvexHull(uv).vertices
    keep = h[X[h, 2] < z_max_mm]
    return uv[h], uv[keep]


def face_outline(points, normals, landmarks, depths_mm, cam, z_max_mm: float, rng, sigma_px: float) -> np.ndarray:
    """(k, 2) px: the face's outline points of a generated person through camera `cam` (fitting.synthetic's
    placement: R, t, focal_px, cx_px, cy_px), its skin the cloud moved out by its own landmark depths."""
    S = points + depth_field(points, landmarks, depths_mm)[:, None] * normals
    _, kept = hull_outline(S, cam.R, cam.t, cam.focal_px, cam.cx_px, cam.cy_px, z_max_mm)
    return kept + rng.normal(0, sigma_px, kept.shape)


def _dist_to_polygon(p, poly) -> np.ndarray:
    """(k,) distance px of points p (k, 2) to the closed polygon poly (h, 2)'s boundary."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(axis=2) / np.maximum((ab * ab).sum(axis=1), 1e-12), 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return np.sqrt(((p[:, None, :] - q) ** 2).sum(axis=2)).min(axis=1)


def outline_score(points, normals, landmarks, depths_mm, sd_mm, outline_px, fit, placement_sd_px: float,
                  z_max_mm: float) -> float:
    """The outline score (module docstring) of a skull cloud (points, normals (n, 3)) grown by the prior's
    depths_mm (k,) at its landmarks (k, 3), against the face's outline points outline_px (m, 2) under `fit`
    (fitting.solve.Fit); NaN with fewer than 5 outline points."""
    o = np.asarray(outline_px, float).reshape(-1, 2)
    if len(o) < 5:
        return float("nan")
    X = points + depth_field(points, landmarks, depths_mm)[:, None] * normals
    poly, _ = hull_outline(X, fit.R, fit.t, fit.focal_px, fit.cx_px, fit.cy_px, z_max_mm)
    _, z = _project(X, fit.R, fit.t, fit.focal_px, fit.cx_px, fit.cy_px)
    m = fit.focal_px / float(np.median(z))
    s2 = placement_sd_px ** 2 + (m * float(np.median(sd_mm))) ** 2
    d = _dist_to_polygon(o, poly)
    return -0.5 * float(np.mean(d * d)) / s2


def z_max(landmarks: dict) -> float:
    """Skull-frame z (mm) above which the outline is hair, not face: FOREHEAD_MM above the supraorbital rims
    (their mean; the landmarks' top without them)."""
    sor = [landmarks[k][2] for k in ("supraorbitale_l", "supraorbitale_r") if k in landmarks]
    return float(np.mean(sor) if sor else max(v[2] for v in landmarks.values())) + FOREHEAD_MM
