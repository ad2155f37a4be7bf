"""The two halves of a case as the match code sees them: a skull record and a photo record.

The records are digibot/schemas.py's (SkullRecord, PhotoRecord: a case is one of each plus tissue overrides
and truth); this module re-exports them for the match code and screening, and makes them from a Case.
"""
from __future__ import annotations

from digibot.schemas import PhotoRecord, SkullRecord

__all__ = ["PhotoRecord", "SkullRecord", "photo_record_from_case", "skull_record_from_case"]


def skull_record_from_case(case, base_dir, mesh=None) -> SkullRecord:
    """The skull half of a Case (digibot.schemas.Case): its mesh checked against its digest (or `mesh`, already
    loaded and checked), the bone normal at each landmark computed on it."""
    import numpy as np

    from fitting.fit_case import load_mesh
    from fitting.tissue import bone_normals

    mesh = load_mesh(case, base_dir) if mesh is None else mesh
    pts = np.array([lm.xyz_mm for lm in case.skull_landmarks], float)
    n = bone_normals(mesh, pts)
    return SkullRecord(skull_id=case.case_id, mesh=case.skull.path, mesh_sha256=case.skull.sha256,
                       centre_mm=tuple(np.asarray(mesh.vertices, float).mean(axis=0)),
                       frame_transform=getattr(case.skull, "frame_transform", None),
                       landmarks={lm.name: tuple(p) for lm, p in zip(case.skull_landmarks, pts.tolist())},
                       normals={lm.name: tuple(v) for lm, v in zip(case.skull_landmarks, n.tolist())})


def photo_record_from_case(case) -> PhotoRecord:
    """The photo half of a Case: size, focal prior, facial landmarks (px)."""
    return PhotoRecord(photo_id=case.case_id, photo=case.photo.original.path, photo_sha256=case.photo.original.sha256,
                       width_px=case.photo.width_px, height_px=case.photo.height_px, focal=case.photo.focal,
                       landmarks={lm.name: tuple(lm.uv_px) for lm in case.face_landmarks})
