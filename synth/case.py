"""A synthetic case: a head photographed through a known camera, written as photo.png, head.ply, case.json.

The facial landmarks are the head's skin points (synth.heads: over the cranial landmarks along the outward
bone normal, or by their own definition for the table's fixed-direction and relation pairs), projected through
the true camera and kept only where the depth buffer shows them (not hidden by the
head itself); the true camera goes into the case's `truth`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from digibot.schemas import Case, FileRef, FocalPrior, Landmark2D, Landmark3D, Photo, PinholeCamera
from fitting import camera as camlib
from render import gl
from digibot.imageio import write_image as write_png
from synth.heads import Head
from synth.photo import face_colours, render_photo, visible

@dataclass
class SynthResult:
    """What make_case wrote and rendered: the case, its files, the head and the rendering (depth buffer)."""

    case: Case
    case_path: Path
    photo_path: Path
    head: trimesh.Trimesh
    rendering: gl.Rendering
    skin_points_mm: dict[str, np.ndarray]
    seconds: float


def make_case(
    out_dir: str | Path,
    head: trimesh.Trimesh,
    skull_ref: FileRef,
    skull_landmarks: list[Landmark3D],
    skin_points_mm: dict[str, np.ndarray],
    cam: PinholeCamera,
    case_id: str = "synthetic",
    seed: int = 0,
    focal: FocalPrior | None = None,
    notes: str = "",
    vertex_rgb: np.ndarray | None = None,
) -> SynthResult:
    """Render `head` through `cam`, write photo.png and case.json into `out_dir`. `skin_points_mm` maps
    facial landmark names to their 3-D skin points ((3,) mm, skull frame); those the camera sees become the face
    landmarks. `vertex_rgb`: (n_vertices, 3) colours of `head` (synth.photo.face_colours)."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    img, rendering = render_photo(head, cam, seed=seed, vertex_rgb=vertex_rgb)
    photo_path = write_png(out_dir / "photo.png", img)
    names = list(skin_points_mm)
    pts = np.array([skin_points_mm[n] for n in names], float).reshape(-1, 3)
    seen = visible(cam, rendering, pts) if len(names) else np.zeros(0, bool)
    uv = camlib.project(cam, pts) if len(names) else np.zeros((0, 2))
    face = [Landmark2D(name=n, uv_px=(float(u), float(v))) for n, (u, v), s in zip(names, uv, seen) if s]
    hidden = [n for n, s in zip(names, seen) if not s]
    note = notes + (f" Hidden from the camera (not listed): {hidden}." if hidden else "")
    case = Case(
        case_id=case_id,
        skull=skull_ref,
        skull_landmarks=skull_landmarks,
        photo=Photo(
            original=FileRef.of(
                photo_path.resolve(), provenance=f"synthetic photograph rendered by synth.case (seed {seed})"
            ),
            width_px=cam.width_px,
            height_px=cam.height_px,
            focal=focal or FocalPrior(),
        ),
        face_landmarks=face,
        truth=cam,
        notes=note.strip(),
    )
    case_path = out_dir / "case.json"
    case.save(case_path)
    return SynthResult(case, case_path, photo_path, head, rendering, dict(zip(names, pts)), time.perf_counter() - t0)


CASE_FILES = ("photo.png", "head.ply", "case.json")  # what synthesize writes into its folder


def synthesize(
    out_dir: str | Path, head: Head, cam: PinholeCamera, case_id: str = "synthetic", seed: int = 0
) -> SynthResult:
    """Photograph `head` through `cam` into a case in `out_dir` (photo.png, head.ply, case.json)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    head_path = out_dir / "head.ply"
    head.skin.export(head_path)
    depths = ", ".join(f"{n} {d:.1f}" for n, d in head.depths_mm.items())
    notes = (f"Synthetic case: {head.provenance}; photographed head {head_path.name}; true camera in 'truth'. "
             f"Tissue depths (mm) realised over the cranial landmarks: {depths}.")
    return make_case(out_dir, head.skin, head.skull_ref, head.skull_landmarks, head.skin_points_mm, cam,
                     case_id=case_id, seed=seed, notes=notes, vertex_rgb=face_colours(head.skin, head.skin_points_mm))
