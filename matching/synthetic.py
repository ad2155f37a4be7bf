"""Synthetic comparisons: records from generated persons, photographs as landmark projections.

A photograph is the projection of the face's landmarks through a random camera (fitting/synthetic.py's
placement; ranges of the soft-tissue issue's bench: yaw ±40°, pitch ±20°, roll ±8°, f35 28–200 mm on
the width, 3000 × 4000 px, face width soft zygion to soft zygion 600–900 px), with Gaussian placement
noise σ px. A landmark is visible when its bone normal faces the camera (no skin mesh exists for a
generated person to ray-cast; a self-occlusion-free approximation) and it falls inside the image.
"""
from __future__ import annotations

import numpy as np

from fitting import landmarks as lmk
from fitting.synthetic import CameraDraw, place_camera
from matching.population import Skull
from matching.records import PhotoRecord, SkullRecord

POSE_DEG = (40.0, 20.0, 8.0)
F35_MM = (28.0, 200.0)
FACE_PX = (600.0, 900.0)


def skull_record(s: Skull, scale: float = 1.0, about: np.ndarray | None = None) -> SkullRecord:
    """The skull's record; `scale` about `about` (default its landmarks' centroid) resizes it (the
    size-normalised mismatch: a different skull brought to the true skull's centroid size)."""
    P = {k: np.asarray(v, float) for k, v in s.landmarks.items()}
    c = np.mean(list(P.values()), axis=0) if about is None else about
    cloud = {}
    if s.cloud is not None:
        cloud = dict(outline_mm=[tuple(c + scale * (v - c)) for v in s.cloud[0]],
                     outline_normals=[tuple(n) for n in s.cloud[1]])
    return SkullRecord(skull_id=s.name, centre_mm=tuple(c + scale * (s.vertices.mean(axis=0) - c)), **cloud,
                       landmarks={k: tuple(c + scale * (v - c)) for k, v in P.items()},
                       normals={k: tuple(np.asarray(n, float)) for k, n in s.normals.items()})


def centroid_size(s: Skull, names) -> float:
    """√(Σ |x − centroid|²) over the named landmarks (mm)."""
    P = np.array([s.landmarks[k] for k in names], float)
    return float(np.sqrt(((P - P.mean(axis=0)) ** 2).sum()))


def draw_camera(rng: np.random.Generator) -> CameraDraw:
    """One camera draw in the ranges of the module docstring."""
    y, p, r = POSE_DEG
    return CameraDraw(rng.uniform(-y, y), rng.uniform(-p, p), rng.uniform(-r, r), rng.uniform(*F35_MM),
                      rng.uniform(*FACE_PX), rng.uniform(-1, 1), rng.uniform(-1, 1))


def placement_noise(rng: np.random.Generator, n: int, sigma_px: float, model: str = "gauss") -> np.ndarray:
    """(n, 2) px placement errors of SD sigma_px: 'gauss' independent N(0, σ²); 't3' Student t with 3 degrees
    of freedom scaled to the same SD (heavy tails: the occasional landmark placed far off); 'biased' half the
    variance a shared shift of the whole set (one examiner's habit) and half independent."""
    if model == "gauss":
        return rng.normal(0, sigma_px, (n, 2))
    if model == "t3":
        return rng.standard_t(3, (n, 2)) * sigma_px / np.sqrt(3.0)
    if model == "biased":
        return (rng.normal(0, 1, (1, 2)) + rng.normal(0, 1, (n, 2))) * sigma_px / np.sqrt(2.0)
    raise ValueError(f"placement noise model '{model}': choose gauss, t3 or biased")


def photograph(face: dict, skull: Skull, draw: CameraDraw, cranial_set, sigma_px: float,
               rng: np.random.Generator, photo_id: str, noise: str = "gauss"):
    """PhotoRecord of `face` (facial name -> (3,)) through the drawn camera: the facial counterparts of
    `cranial_set` (None: all) that are visible, with placement noise of SD σ px (`placement_noise`'s model);
    also the true camera. None when fewer than 4 landmarks are visible."""
    names = [n for n in (cranial_set or skull.landmarks) if n in lmk.FACIAL_OF and lmk.FACIAL_OF[n] in face]
    width = np.linalg.norm(face["soft_zygion_l"] - face["soft_zygion_r"])
    centre = np.mean([face[lmk.FACIAL_OF[n]] for n in names], axis=0)
    cam = place_camera(draw, centre, float(width))
    C = -cam.R.T @ cam.t
    X = np.array([face[lmk.FACIAL_OF[n]] for n in names])
    N = np.array([skull.normals[n] for n in names])
    uv = cam.project(X) + placement_noise(rng, len(names), sigma_px, noise)
    seen = (np.einsum("ij,ij->i", N, C - X) > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width_px) \
        & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height_px)
    if seen.sum() < 4:
        return None, cam
    lm = {lmk.FACIAL_OF[n]: tuple(uv[i]) for i, n in enumerate(names) if seen[i]}
    outline = []
    if skull.cloud is not None:
        from matching import outline as O

        grown = [n for n in skull.landmarks if n in lmk.FACIAL_OF and lmk.FACIAL_OF[n] in face]
        L = np.array([skull.landmarks[n] for n in grown])
        depths = np.linalg.norm(np.array([face[lmk.FACIAL_OF[n]] for n in grown]) - L, axis=1)
        outline = O.face_outline(*skull.cloud, L, depths, cam, O.z_max(skull.landmarks), rng, sigma_px)
        inside = (outline[:, 0] >= 0) & (outline[:, 0] < cam.width_px) & (outline[:, 1] >= 0) \
            & (outline[:, 1] < cam.height_px)
        outline = [tuple(p) for p in outline[inside]]
    return PhotoRecord(photo_id=photo_id, width_px=cam.width_px, height_px=cam.height_px, landmarks=lm,
                       placement_sd_px=max(sigma_px, 0.5), outline_px=outline), cam

