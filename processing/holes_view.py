"""A picture of a scan's holes: the surface seen from the front, the skull's left and its right (orthographic,
PX_PER_MM), scanned faces in bone grey, filled faces in blue, each reported hole's cells in red with its
number (processing/holes.py). Drawn from the scan's own mesh only; no GL needed (points splatted through a
depth buffer), so it runs wherever the scanner runs.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageDraw

from processing.holes import Hole

PX_PER_MM = 2.0
SAMPLES_PER_MM2 = 3.0
BONE = np.array([226, 218, 196], float)
FILLED = np.array([80, 130, 235], float)
HOLE_RGB = (230, 20, 20)
# view name -> (towards the viewer, image right, image up), unit vectors of the skull frame
VIEWS = {"front": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
         "left": ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
         "right": ((0, -1, 0), (1, 0, 0), (0, 0, 1))}


def _panel(pts, nrm, col, holes, view, lo, size, seed) -> Image.Image:
    toward, right, up = (np.asarray(v, float) for v in VIEWS[view])
    u = ((pts @ right) - lo[0]) * PX_PER_MM
    v = (lo[1] + size[1] / PX_PER_MM - (pts @ up)) * PX_PER_MM
    depth = pts @ toward
    W, H = size
    img = np.full((H, W, 3), 24, np.uint8)
    iu, iv = np.floor(u).astype(int), np.floor(v).astype(int)
    inside = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
    order = np.flatnonzero(inside)[np.argsort(depth[inside])]  # far first: the near point is written last
    shade = np.clip(0.25 + 0.75 * np.abs(nrm @ toward), 0, 1)
    rgb = (col[order] * shade[order, None]).astype(np.uint8)
    zbuf = np.full((H, W), -np.inf)
    for du in (0, 1):  # a 2 × 2 splat: no background speckle between samples
        for dv in (0, 1):
            img[np.minimum(iv[order] + dv, H - 1), np.minimum(iu[order] + du, W - 1)] = rgb
            zbuf[np.minimum(iv[order] + dv, H - 1), np.minimum(iu[order] + du, W - 1)] = depth[order]
    im = Image.fromarray(img)
    d = ImageDraw.Draw(im)
    for k, h in enumerate(holes, 1):
        q = h.points_mm
        hu = ((q @ right) - lo[0]) * PX_PER_MM
        hv = (lo[1] + H / PX_PER_MM - (q @ up)) * PX_PER_MM
        hd = q @ toward
        for x, y, dep in zip(hu, hv, hd):
            i, j = int(x), int(y)
            if 0 <= i < W and 0 <= j < H and dep >= zbuf[j, i] - 2.0:  # not hidden behind surface
                d.rectangle((i - 1, j - 1, i + 2, j + 2), fill=HOLE_RGB)
        c = h.centre_mm
        if np.dot(h.normal, toward) > 0.3:
            d.text((float((c @ right - lo[0]) * PX_PER_MM) + 6, float((lo[1] + H / PX_PER_MM - c @ up) * PX_PER_MM)),
                   str(k), fill=(255, 255, 0))
    d.text((6, 4), view, fill=(255, 255, 255))
    return im


def holes_png(mesh: trimesh.Trimesh, filled: np.ndarray, holes: list[Hole], path: str | Path,
              seed: int = 0) -> Path:
    """Write the three views of `mesh` (skull frame; `filled`: (faces,) bool) with `holes` numbered as listed."""
    from digibot.imageio import write_image

    n = max(1000, int(mesh.area * SAMPLES_PER_MM2))
    pts, fi = trimesh.sample.sample_surface(mesh, n, seed=seed)
    nrm = mesh.face_normals[fi]
    col = np.where(filled[fi][:, None], FILLED, BONE)
    panels = []
    lo_all, hi_all = mesh.bounds
    for view in VIEWS:
        _, right, up = (np.asarray(v, float) for v in VIEWS[view])
        corners = np.array([[a, b, c] for a in (lo_all[0], hi_all[0]) for b in (lo_all[1], hi_all[1])
                            for c in (lo_all[2], hi_all[2])])
        r, w = corners @ right, corners @ up
        lo = (r.min() - 5, w.min() - 5)
        size = (int((r.max() - r.min() + 10) * PX_PER_MM), int((w.max() - w.min() + 10) * PX_PER_MM))
        panels.append(_panel(pts, nrm, col, holes, view, lo, size, seed))
    W = sum(p.width for p in panels)
    H = max(p.height for p in panels)
    sheet = Image.new("RGB", (W, H), (24, 24, 24))
    x = 0
    for p in panels:
        sheet.paste(p, (x, 0))
        x += p.width
    return write_image(path, np.asarray(sheet))
