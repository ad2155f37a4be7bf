"""Small holes filled in the scan's own grid (levels × turntable positions), never a large one.

A gap is a position of a ring where no spot was found. Gaps that touch (same ring next position, or the
same turntable angle on the next level) form a hole. A hole of at most MAX_FILL_POSITIONS positions is
filled: each of its positions gets the radius (distance from the turntable axis, along its own beam) that
its scanned neighbours within FILL_REACH levels/positions give, weighted by 1 / distance in the grid, so
the filled point lies on the beam the scanner fired there. Faces of the mesh that use a filled point are
*filled faces*; a hole whose filled faces would exceed MAX_FILL_MM2 is left open. What a hole this small
hides is below the size of a landmark (a few mm²), and the filled faces are reported and drawn apart.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import trimesh
from scipy import ndimage

from processing.mesh import scan_to_mesh
from processing.scan import Scan

MAX_FILL_POSITIONS = 12  # gaps in one hole: ~4 × 3 positions at the default pitch (1 mm × 2°)
MAX_FILL_MM2 = 25.0  # the most area one filled hole may add (documented in docs/scan.md "Passes")
FILL_REACH = 3  # grid cells each side a filled position takes its neighbours from


def _grid(scan: Scan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ok (L, P) bool, radius (L, P) mm, angle (L, P) deg) of rings that share their turntable positions."""
    ok = np.stack([r.ok for r in scan.rings])
    ang = np.stack([np.asarray(r.turntable_deg, float) for r in scan.rings])
    w = -np.radians(ang)
    xyz = np.stack([r.xyz_mm for r in scan.rings])
    rad = xyz[..., 0] * np.cos(w) + xyz[..., 1] * np.sin(w)  # the point's distance along its beam's plane
    return ok, rad, ang


def _wrapped_labels(gaps: np.ndarray) -> np.ndarray:
    """(L, P) int: the connected holes of the gap grid (4-neighbours; positions wrap round the turn), 0: none."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    lab, count = ndimage.label(gaps)
    seam = gaps[:, 0] & gaps[:, -1]
    if count == 0 or not seam.any():
        return lab
    a, b = lab[seam, 0], lab[seam, -1]
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(count + 1, count + 1))
    _, comp = connected_components(g, directed=False)
    out = np.where(lab > 0, comp[lab] + 1, 0)
    return out


def filled_scan(scan: Scan) -> tuple[Scan, list[np.ndarray]]:
    """A copy of `scan` with its small holes filled, and per ring the (n,) bool of positions filled.
    Rings with different turntable positions (a masked or partial level) are left as they are."""
    n = {len(r.ok) for r in scan.rings}
    flags = [np.zeros(len(r.ok), bool) for r in scan.rings]
    if len(n) != 1 or len(scan.rings) < 3:
        return scan, flags
    ok, rad, ang = _grid(scan)
    gaps = ~ok
    lab = _wrapped_labels(gaps)
    sizes = np.bincount(lab.ravel())
    small = (sizes <= MAX_FILL_POSITIONS) & (np.arange(len(sizes)) > 0)
    # a hole touching the top or bottom ring is open to the outside, not a hole: left
    for edge in (lab[0], lab[-1]):
        small[np.unique(edge[edge > 0])] = False
    fill = small[lab]
    if not fill.any():
        return scan, flags
    li, pi = np.nonzero(fill)
    new_rad = np.full(ok.shape, np.nan)
    for a, b in zip(li, pi):
        l0, l1 = max(0, a - FILL_REACH), min(ok.shape[0], a + FILL_REACH + 1)
        cols = np.arange(b - FILL_REACH, b + FILL_REACH + 1) % ok.shape[1]
        win_ok = ok[l0:l1][:, cols]
        if not win_ok.any():
            continue
        dl, dp = np.meshgrid(np.arange(l0, l1) - a, np.arange(-FILL_REACH, FILL_REACH + 1), indexing="ij")
        wgt = 1.0 / np.hypot(dl, dp)[win_ok]
        new_rad[a, b] = float(np.sum(wgt * rad[l0:l1][:, cols][win_ok]) / wgt.sum())
    fill &= np.isfinite(new_rad)
    rings = []
    for k, r in enumerate(scan.rings):
        f = fill[k]
        flags[k] = f
        if not f.any():
            rings.append(r)
            continue
        xyz = r.xyz_mm.copy()
        w = -np.radians(ang[k, f])
        xyz[f] = np.stack([new_rad[k, f] * np.cos(w), new_rad[k, f] * np.sin(w), np.full(f.sum(), r.z_mm)], axis=1)
        rings.append(replace(r, xyz_mm=xyz, ok=r.ok | f))
    return Scan(scan.folder, rings, scan.manifest), flags


def mesh_with_fill(scan: Scan) -> tuple[trimesh.Trimesh, np.ndarray, list[np.ndarray]]:
    """The scan's ring mesh with its small holes filled, (faces,) bool: the filled faces (those using a
    filled point), holes whose filled faces would exceed MAX_FILL_MM2 left open; and per ring the (n,) bool
    of positions filled."""
    filled, flags = filled_scan(scan)
    mesh = scan_to_mesh(filled)
    vflag = np.concatenate([f[r.ok] for f, r in zip(flags, filled.rings)])
    face_filled = vflag[mesh.faces].any(axis=1)
    if face_filled.any():
        # per hole (filled faces that share vertices), the area it adds; a big one is dropped (left open)
        sub = np.flatnonzero(face_filled)
        groups = trimesh.graph.connected_components(mesh.face_adjacency[face_filled[mesh.face_adjacency].all(axis=1)],
                                                    nodes=sub, min_len=1)
        drop = np.zeros(len(mesh.faces), bool)
        for g in groups:
            if mesh.area_faces[g].sum() > MAX_FILL_MM2:
                drop[g] = True
        if drop.any():
            mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[~drop], process=False)
            face_filled = face_filled[~drop]
            # positions only dropped faces used are open again
            vkeep = np.zeros(len(vflag), bool)
            vkeep[mesh.faces.ravel()] = True
            vflag_kept = vflag & vkeep
            starts = np.cumsum([0] + [int(r.ok.sum()) for r in filled.rings])
            for k, r in enumerate(filled.rings):
                f = np.zeros(len(r.ok), bool)
                f[np.flatnonzero(r.ok)] = vflag_kept[starts[k]:starts[k + 1]]
                flags[k] = f
    return mesh, face_filled, flags
