"""Suggested landmarks: ghosts the examiner accepts or moves, never placed silently.

Facial: the landmark files in the case's `inputs/` (a CSV the examiner imported, a detector's 68 dlib or
468 MediaPipe points, read by cases/landmark_io.py), in px of the original photograph. Cranial: the 3-D
landmark files in `inputs/` carried into the case's frame by `skull.frame_transform`, then the embedded
skull's 23 annotated landmarks carried onto this skull by registration (cases/frame.py): exactly when the
skull IS the embedded one, a similarity on the landmarks already placed (4+ shared), else rigid ICP on the
surfaces. Registered points are snapped onto the case's mesh.
"""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from cases import frame, landmark_io
from digibot.schemas import Case, Origin

FACE_SUFFIXES = (".csv", ".txt")
SKULL_SUFFIXES = (".mrk.json", ".pp", ".json")
INPUTS = "inputs"


class Suggestion(NamedTuple):
    """One ghost: side 'face' (at = (u, v) px of the original) or 'skull' (at = (x, y, z) mm, case frame)."""

    side: str
    name: str
    at: tuple[float, ...]
    origin: Origin


def _inputs(root: Path, suffixes: tuple[str, ...], skip: set[str]) -> list[Path]:
    d = root / INPUTS
    if not d.is_dir():
        return []
    files = [p for p in d.iterdir() if p.is_file() and not p.is_symlink() and p.name.lower().endswith(suffixes)]
    # later files win a name: the one the examiner imported last is the one they mean
    return sorted((p for p in files if f"{INPUTS}/{p.name}" not in skip), key=lambda p: (p.stat().st_mtime, p.name))


def facial(case: Case, root: Path) -> dict[str, Suggestion]:
    """name -> facial suggestion from every readable 2-D landmark file in inputs/ (unreadable ones are skipped)."""
    from cases.new import _to_stored

    cam = case.photo.camera
    w, h = case.photo.width_px, case.photo.height_px
    out: dict[str, Suggestion] = {}
    for p in _inputs(root, FACE_SUFFIXES, set()):
        try:
            got = landmark_io.read_2d(p)
        except ValueError:
            continue
        pts = got.points
        if got.upright and cam is not None and cam.orientation != 1:
            pts = [_to_stored(q, cam.orientation, w, h) for q in pts]
        kind = "import" if got.convention == "csv" else "detector"
        src = f"{INPUTS}/{p.name}" + ("" if kind == "import" else f" ({got.convention} points, cases/face_maps.py)")
        for q in pts:
            if -0.5 <= q.u <= w - 0.5 and -0.5 <= q.v <= h - 0.5:
                out[q.name] = Suggestion("face", q.name, (q.u, q.v), Origin(kind=kind, source=src))
    return out


def cranial_files(case: Case, root: Path) -> dict[str, Suggestion]:
    """name -> cranial suggestion from the 3-D landmark files in inputs/, in the case's frame."""
    m = np.asarray(case.skull.frame_transform, float) if case.skull.frame_transform else np.eye(4)
    skip = {case.skull.as_given.path} if case.skull.as_given else set()
    out: dict[str, Suggestion] = {}
    for p in _inputs(root, SKULL_SUFFIXES, skip):
        try:
            pts = landmark_io.read_3d(p)
        except (ValueError, KeyError):
            continue
        xyz = frame.apply(m, np.array([q.xyz for q in pts], float).reshape(-1, 3))
        for q, x in zip(pts, xyz):
            out[q.name] = Suggestion("skull", q.name, tuple(map(float, x)),
                                     Origin(kind="import", source=f"{INPUTS}/{p.name}"))
    return out


def _embedded_in_frame() -> tuple[dict[str, np.ndarray], str, np.ndarray]:
    """The embedded skull's annotation in the anatomical frame, its mesh's SHA-256, and that frame's (4, 4)."""
    from fitting.landmarks import embedded_skull_landmarks

    ann = embedded_skull_landmarks()
    ref = {lm.name: np.asarray(lm.xyz_mm, float) for lm in ann.landmarks}
    m = frame.frankfort(ref).matrix if {"porion_l", "porion_r", "orbitale_l"} <= set(ref) else np.eye(4)
    return {n: frame.apply(m, x[None])[0] for n, x in ref.items()}, ann.mesh_sha256, m


def registered(case: Case, mesh) -> tuple[dict[str, Suggestion], str]:
    """name -> cranial suggestion by registration of the embedded skull to this one (see the module doc), and how."""
    ref, digest, ref_frame = _embedded_in_frame()
    names = list(ref)
    src = np.array([ref[n] for n in names])
    placed = {lm.name: np.asarray(lm.xyz_mm, float) for lm in case.skull_landmarks if lm.name in ref}
    if case.skull.as_given is not None and case.skull.as_given.sha256 == digest and case.skull.frame_transform:
        # the embedded mesh itself: its annotation, through the transform case new recorded
        pts, how = src, "the embedded skull's own annotation (same mesh)"
        pts = frame.apply(np.asarray(case.skull.frame_transform, float) @ np.linalg.inv(ref_frame), pts)
    elif len(placed) >= frame.MIN_REG_POINTS:
        a = np.array([ref[n] for n in placed])
        b = np.array(list(placed.values()))
        m, k = frame.kabsch(a, b, scale=True)
        r = m[:3, :3]
        pts = k * src @ r.T + (b.mean(0) - k * r @ a.mean(0))
        how = f"similarity registration of the embedded skull on {len(placed)} placed landmarks"
    else:
        from digibot import paths
        from processing.mesh import load_mesh

        ref_v = frame.apply(ref_frame, load_mesh(paths.SKULL_MESH).vertices)
        fr = frame.register_mesh(ref_v, mesh.vertices)
        pts, how = frame.apply(fr.matrix, src), f"rigid ICP of the embedded skull (mean {fr.rms_mm:.1f} mm)"
    # the embedded skull's own points lie on its mesh already; registered ones are put onto this one
    snapped = pts if how.startswith("the embedded") else mesh.nearest.on_surface(pts)[0]
    origin = Origin(kind="registration", source=how)
    return {n: Suggestion("skull", n, tuple(map(float, x)), origin) for n, x in zip(names, snapped)}, how
