"""Passes merged into one surface: the first pass's mesh, then from each later pass (registered) only what
the surface so far does not have.

Per-pass meshes with overlap removal (chosen by measurement over a reconstruction, docs/scan.md
"Passes"): every face is one the scanner measured (or a small filled hole, processing/fill.py), so the
merged surface is as close to the bone as the scans are. A later pass's face is dropped when all three of
its vertices lie within OVERLAP_MM of scanned faces already kept; a filled face of either is dropped where
the other pass scanned that spot (scanned beats filled). The seams keep a sliver of both (under OVERLAP_MM
apart), so no gap opens between passes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

OVERLAP_MM = 0.5  # a later pass's face this close to the surface so far adds nothing
LATERAL_MM = 4.0  # a point farther than this from every vertex is off the surface (vertices ≤ 3.5 mm apart)


@dataclass
class Surface:
    """A surface in the skull frame and what each face is: filled (faces,) bool, source pass (faces,) int."""

    mesh: trimesh.Trimesh
    filled: np.ndarray
    source: np.ndarray

    @property
    def filled_area_mm2(self) -> float:
        """Area of the filled faces (mm²)."""
        return float(self.mesh.area_faces[self.filled].sum())

    def scanned(self) -> trimesh.Trimesh:
        """The mesh of the scanned faces only (filled faces left out)."""
        return submesh(self.mesh, ~self.filled)


def submesh(mesh: trimesh.Trimesh, keep: np.ndarray) -> trimesh.Trimesh:
    """The faces `keep` ((faces,) bool) of `mesh`, unused vertices dropped."""
    f = mesh.faces[keep]
    used, inv = np.unique(f, return_inverse=True)
    return trimesh.Trimesh(mesh.vertices[used], inv.reshape(-1, 3), process=False)


def longest_edge_mm(mesh: trimesh.Trimesh) -> np.ndarray:
    """(faces,) the longest edge of each face (mm)."""
    v = mesh.vertices[mesh.faces]
    return np.linalg.norm(v - np.roll(v, 1, axis=1), axis=2).max(axis=1)


def _dist(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    """(n,) distance (mm) from each point to `mesh`, as the overlap test needs it: to the tangent plane of the
    nearest vertex when that vertex is within LATERAL_MM (the mesh's spacing), else infinite; exact (closest
    point) where the nearest vertex is on the mesh's boundary, since beyond a hole's edge the tangent plane
    runs on over surface that is not there. A tenth of the cost of closest points everywhere."""
    if len(mesh.faces) == 0 or len(pts) == 0:
        return np.full(len(pts), np.inf)
    from scipy.spatial import cKDTree

    d, j = cKDTree(mesh.vertices).query(pts, distance_upper_bound=LATERAL_MM)
    out = np.full(len(pts), np.inf)
    ok = np.isfinite(d)
    n = mesh.vertex_normals[j[ok]]
    out[ok] = np.abs(np.einsum("ij,ij->i", pts[ok] - mesh.vertices[j[ok]], n))
    u, cnt = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    edge = np.zeros(len(mesh.vertices), bool)
    edge[u[cnt == 1].ravel()] = True
    check = np.flatnonzero(ok & (out <= OVERLAP_MM))
    check = check[edge[j[check]]]
    if len(check):
        out[check] = trimesh.proximity.closest_point(mesh, pts[check])[1]
    return out


def merge(first: Surface, later: list[Surface]) -> Surface:
    """`first` (pass 1, skull frame) with each of `later` (already registered into the skull frame) added."""
    cur = first
    for s in later:
        have = cur.scanned()
        dv = _dist(have, s.mesh.vertices)
        new = ~(dv[s.mesh.faces] <= OVERLAP_MM).all(axis=1)
        # a filled face of the new pass over scanned surface is not needed; one of the old pass under the new
        # pass's scanned faces gives way to them
        new &= ~(s.filled & (dv[s.mesh.faces].min(axis=1) <= OVERLAP_MM))
        theirs = submesh(s.mesh, ~s.filled)
        old_keep = np.ones(len(cur.mesh.faces), bool)
        if cur.filled.any():
            c = cur.mesh.triangles_center[cur.filled]
            old_keep[np.flatnonzero(cur.filled)[_dist(theirs, c) <= OVERLAP_MM]] = False
        v = np.vstack([cur.mesh.vertices, s.mesh.vertices])
        f = np.vstack([cur.mesh.faces[old_keep], s.mesh.faces[new] + len(cur.mesh.vertices)])
        mesh = trimesh.Trimesh(v, f, process=False)
        mesh.remove_unreferenced_vertices()
        cur = Surface(mesh, np.concatenate([cur.filled[old_keep], s.filled[new]]),
                      np.concatenate([cur.source[old_keep], s.source[new]]))
    return cur
