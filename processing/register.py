"""Register a later scan pass to the first: coarse from the technician's pose hint, then point-to-plane ICP.

The pass's points are in its own turntable frame (the skull re-mounted); the first pass's mesh is the skull
frame. Nothing here knows the true placement. Steps:

1. **coarse**: the hint's rotation undone (digibot/poses.py) and the centroids matched, then the same start
   turned by ±COARSE_TURN_DEG about each axis — 7 starts, since a hand misses the hinted pose by several
   degrees; each start runs the ICP schedule on a subsample, the one with the lowest trimmed residual wins;
2. **ICP** (point-to-plane, Gauss-Newton on the 6 rigid parameters, nearest target vertex and its normal by
   cKDTree), correspondences farther than a shrinking gate (SCHEDULE_MM) dropped: the pass sees much
   the first did not (that is why it was scanned), so only the overlap may pull;
3. **verdict**: on the final placement, `rms_mm` = RMS of the distance from each pass point to the first
   pass's surface (exact closest point) over the overlap (points within OVERLAP_MM), `overlap` = the share
   of pass points in it. A pass whose rms or overlap is far from what one skull scanned twice gives (another
   skull, or a pose hint that is wrong) is refused: `accepted` False and `message` says which figure.

Why our own ICP and not Open3D (docs/scan.md "Passes"): on these scans both reach the noise floor; this one
needs only scipy (already installed), Open3D is a ~400 MB wheel every CI run would install.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from digibot.poses import axis_rotation

SCHEDULE_MM = (20.0, 10.0, 5.0, 3.0, 2.0, 1.0, 0.6)  # correspondence gate per ICP stage
COARSE_STAGES = 3  # stages of SCHEDULE_MM each coarse start runs
ITERATIONS_PER_STAGE = 6
COARSE_TURN_DEG = 10.0
COARSE_POINTS = 3000
FINE_POINTS = 20000
VERDICT_POINTS = 6000  # exact distances to the surface for the verdict (the costly query)
OVERLAP_MM = 1.0  # a pass point this close to the first pass's surface is in the overlap
MAX_RMS_MM = 0.3  # one skull scanned twice: ~0.15 mm (noise and the chords of the meshes); another: ~0.5
MIN_OVERLAP = 0.5  # the share of pass points on the first surface: ~0.83 for the same skull, <0.4 another


@dataclass
class Registration:
    """A pass's placement in the skull frame: x_skull = rotation @ x_pass + translation_mm."""

    rotation: np.ndarray  # (3, 3)
    translation_mm: np.ndarray  # (3,)
    rms_mm: float
    overlap: float
    points: int
    accepted: bool
    message: str = ""
    starts: list[float] = field(default_factory=list)  # trimmed residual (mm) of each coarse start

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous form."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.translation_mm
        return T

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """(n, 3) pass-frame points into the skull frame."""
        return np.asarray(xyz, float) @ self.rotation.T + self.translation_mm


def _subsample(xyz: np.ndarray, n: int, seed: int) -> np.ndarray:
    if len(xyz) <= n:
        return xyz
    return xyz[np.random.default_rng(seed).choice(len(xyz), n, replace=False)]


def _icp(src: np.ndarray, tree: cKDTree, tgt_v: np.ndarray, tgt_n: np.ndarray, R: np.ndarray, t: np.ndarray,
         gates) -> tuple[np.ndarray, np.ndarray, float]:
    """Point-to-plane ICP from (R, t) through the gates; returns (R, t, trimmed rms of the last step, mm)."""
    rms = np.inf
    for gate in gates:
        for _ in range(ITERATIONS_PER_STAGE):
            p = src @ R.T + t
            d, j = tree.query(p, distance_upper_bound=gate)
            ok = np.isfinite(d)
            if ok.sum() < 6:
                return R, t, np.inf
            p, q, n = p[ok], tgt_v[j[ok]], tgt_n[j[ok]]
            r = np.einsum("ij,ij->i", p - q, n)
            rms = float(np.sqrt(np.mean(r ** 2)))
            J = np.hstack([np.cross(p, n), n])
            dx = np.linalg.solve(J.T @ J + 1e-9 * np.eye(6), -J.T @ r)
            w, dt = dx[:3], dx[3:]
            ang = float(np.linalg.norm(w))
            dR = axis_rotation(w, np.degrees(ang)) if ang > 1e-12 else np.eye(3)
            R, t = dR @ R, dR @ t + dt
            if ang < 1e-6 and np.linalg.norm(dt) < 1e-5:
                break
    return R, t, rms


def register_pass(points_xyz: np.ndarray, target: trimesh.Trimesh, hint_rotation: np.ndarray,
                  seed: int = 0) -> Registration:
    """Place a later pass's points ((n, 3) mm, its turntable frame) on the first pass's mesh (skull frame);
    `hint_rotation`: (3, 3) of the pose the technician named (skull frame -> that pass's turntable frame)."""
    src_all = np.asarray(points_xyz, float)
    if len(src_all) < 100:
        raise ValueError(f"the pass has {len(src_all)} points: too few to register (at least 100)")
    tgt_v = np.asarray(target.vertices, float)
    tgt_n = np.asarray(target.vertex_normals, float)
    tree = cKDTree(tgt_v)
    R0 = np.asarray(hint_rotation, float).T
    t0 = tgt_v.mean(axis=0) - (src_all @ R0.T).mean(axis=0)
    coarse = _subsample(src_all, COARSE_POINTS, seed)
    best, starts = None, []
    turns = [np.eye(3)] + [axis_rotation(ax, s * COARSE_TURN_DEG) for ax in "xyz" for s in (-1, 1)]
    for turn in turns:
        R = turn @ R0
        c = (coarse @ R0.T + t0).mean(axis=0)  # turned about the centre, not the plate
        t = turn @ (t0 - c) + c
        R, t, rms = _icp(coarse, tree, tgt_v, tgt_n, R, t, SCHEDULE_MM[:COARSE_STAGES])
        starts.append(round(rms, 4))
        if best is None or rms < best[2]:
            best = (R, t, rms)
    fine = _subsample(src_all, FINE_POINTS, seed + 1)
    R, t, _ = _icp(fine, tree, tgt_v, tgt_n, best[0], best[1], SCHEDULE_MM[COARSE_STAGES - 1:])
    placed = _subsample(fine, VERDICT_POINTS, seed + 2) @ R.T + t
    _, d, _ = trimesh.proximity.closest_point(target, placed)
    near = d <= OVERLAP_MM
    overlap = float(near.mean())
    rms = float(np.sqrt(np.mean(d[near] ** 2))) if near.any() else float("inf")
    why = []
    if rms > MAX_RMS_MM:
        why.append(f"registration rms {rms:.2f} mm > {MAX_RMS_MM} mm")
    if overlap < MIN_OVERLAP:
        why.append(f"only {overlap:.0%} of its points lie within {OVERLAP_MM} mm of pass 1 (< {MIN_OVERLAP:.0%})")
    msg = ("; ".join(why) + ": not the skull of pass 1 (or not mounted as hinted)") if why else ""
    return Registration(R, t, rms, overlap, len(src_all), not why, msg, starts)
