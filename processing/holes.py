"""The holes a scan left, from its own mesh (never from the simulator's truth), and what to do about them.

A hole is a closed loop of boundary edges (edges of one face only) of the scanned surface. Its area is the
loop's vector area (the area of the flat patch it spans), its facing the patch's normal turned away from
the turntable axis. The first and last rings are the surface's open ends, not holes: loops that touch them
are left out. Holes at most MIN_REPORT_MM2 (what processing/fill.py fills) are not reported.

`recommend_pose` picks the pose (digibot/poses.py) that turns the hole area most towards the beam: the beam
is horizontal, so a surface facing up or down is seen at grazing incidence or not at all; a pose gains
what it makes more vertical, |n_z| - |n'_z| per mm² of hole.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from digibot import poses
from processing.fill import MAX_FILL_MM2

MIN_REPORT_MM2 = MAX_FILL_MM2


@dataclass
class Hole:
    """One hole: its loop ((k, 3) mm, skull frame), centre (3,), facing normal (3,), area (mm²)."""

    loop_mm: np.ndarray
    centre_mm: np.ndarray
    normal: np.ndarray
    area_mm2: float

    def where(self) -> str:
        """Where it is, in words of the skull frame (docs/conventions.md)."""
        x, y, z = self.centre_mm
        side = "face" if x > 20 else ("back" if x < -20 else "side")
        lr = "the skull's left" if y > 10 else ("the skull's right" if y < -10 else "midline")
        n = self.normal
        facing = "down" if n[2] < -0.5 else ("up" if n[2] > 0.5 else "sideways")
        return f"{side}, {lr}, z {z:.0f} mm, facing {facing}"


def boundary_loops(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """Closed loops of boundary edges (edges of one face only), each a (k,) array of vertex indices in walking
    order. At a vertex where loops touch, the walk takes the edge that turns least, so touching holes
    come out as separate loops."""
    e = mesh.edges_sorted
    u, cnt = np.unique(e, axis=0, return_counts=True)
    b = u[cnt == 1]
    nb: dict[int, list[int]] = {}
    for i, (p, q) in enumerate(b):
        nb.setdefault(int(p), []).append(i)
        nb.setdefault(int(q), []).append(i)
    used = np.zeros(len(b), bool)
    loops = []
    for i0 in range(len(b)):
        if used[i0]:
            continue
        used[i0] = True
        start, cur = int(b[i0, 0]), int(b[i0, 1])
        path = [start]
        while cur != start and len(path) <= len(b):
            path.append(cur)
            free = [j for j in nb[cur] if not used[j]]
            if not free:
                break
            j = free[0]
            used[j] = True
            cur = int(b[j, 1] if b[j, 0] == cur else b[j, 0])
        if cur == start and len(path) >= 3:
            loops.append(np.array(path))
    return loops


def find_holes(mesh: trimesh.Trimesh, min_area_mm2: float = MIN_REPORT_MM2) -> list[Hole]:
    """The holes of `mesh` (skull frame) larger than `min_area_mm2`, largest first."""
    if len(mesh.faces) == 0:
        return []
    zlo, zhi = mesh.vertices[:, 2].min(), mesh.vertices[:, 2].max()
    out = []
    for g in boundary_loops(mesh):
        p = mesh.vertices[g]
        if p[:, 2].min() <= zlo + 1.5 or p[:, 2].max() >= zhi - 1.5:
            continue  # the open ends of the scan
        q = p
        c = q.mean(axis=0)
        va = 0.5 * np.cross(q - c, np.roll(q, -1, axis=0) - c).sum(axis=0)
        area = float(np.linalg.norm(va))
        if area <= min_area_mm2:
            continue
        n = va / area
        if np.dot(n[:2], c[:2]) < 0:  # away from the turntable axis
            n = -n
        out.append(Hole(q, c, n, area))
    return sorted(out, key=lambda h: -h.area_mm2)


def recommend_pose(holes: list[Hole], done: list[str]) -> tuple[str, float]:
    """(pose name, mm² of hole it turns towards the beam) among the poses not in `done`."""
    best = ("upside-down", 0.0)
    for name in poses.names():
        if name in done or name == poses.FIRST_POSE:
            continue
        R = poses.rotation(name)
        gain = sum(h.area_mm2 * max(0.0, abs(h.normal[2]) - abs((R @ h.normal)[2])) for h in holes)
        if gain > best[1]:
            best = (name, gain)
    return best


def guidance_lines(holes: list[Hole], pose: str, gain_mm2: float, folder: str, png: str) -> list[str]:
    """What the technician reads after a pass: the open holes and how to re-mount for the next pass."""
    face = [h for h in holes if h.centre_mm[0] > 20]
    total = sum(h.area_mm2 for h in holes)
    lines = [f"holes: {len(holes)} larger than {MIN_REPORT_MM2:g} mm² ({total:.0f} mm²), {len(face)} on the face "
             f"(picture: {png})"]
    for k, h in enumerate(holes[:8], 1):
        lines.append(f"  {k}. {h.area_mm2:6.0f} mm²  {h.where()}")
    if not holes:
        lines.append("no hole larger than a filled one: no further pass needed")
        return lines
    lines.append(f"next pass: re-mount the skull {poses.POSES[pose][2]} (pose {pose}: turns {gain_mm2:.0f} mm² "
                 f"of hole towards the beam), then:")
    lines.append(f"  digibot scan --resume {folder} --next-pass --pose-hint {pose}")
    return lines
