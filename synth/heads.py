"""Heads with landmarks: a skull and a skin surface of one head, and the cranial landmarks with the skin
point over each, from the embedded skull (soft tissue grown from drawn depths) or an annotated real pair."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from digibot.schemas import FileRef, Landmark3D
from fitting import camera as camlib
from synth.skin import SkinParams, grow_skin_to, skin_points_over

@dataclass
class Head:
    """A skull and a skin surface of one head with the landmarks that make a case: the cranial
    landmarks (on the skull) and the skin point over each (facial names)."""

    skull: trimesh.Trimesh
    skull_ref: FileRef
    skin: trimesh.Trimesh
    skull_landmarks: list[Landmark3D]
    skin_points_mm: dict[str, np.ndarray]  # facial name -> xyz
    depths_mm: dict[str, float]  # cranial name -> tissue depth over it (as realised on the skin)
    drawn_mm: dict[str, float]  # cranial name -> the depth drawn from the table (embedded default)
    provenance: str
    seconds: float = 0.0
    placed_by: dict[str, str] = field(default_factory=dict)  # facial name -> how its skin point was placed


CONE_DEG = 15.0  # a relation's direction: uniform in this cone about the table's (the population's spec)
# Pairs whose skin point is not "the skin over the bone along its normal" but a landmark of its own: the
# table gives them a fixed direction (subnasale in front of the spine, soft zygion the most lateral cheek
# point) or a positional relation (the canthus across the orbit from ectoconchion). ACROSS: relations whose
# point lies in the opening of the orbit: the canthus is where the lids meet, on the face's surface in front.
ACROSS = ("ectoconchion_l", "ectoconchion_r")
FORWARD = np.array([1.0, 0.0, 0.0])  # the Frankfort forward axis (docs/conventions.md)


def _first_hit(skin: trimesh.Trimesh, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """The nearest point where the ray origin + s·direction (s > 0) meets the skin, or None."""
    locs, _, _ = skin.ray.intersects_location(origin[None], direction[None], multiple_hits=True)
    if not len(locs):
        return None
    s = (locs - origin) @ direction
    ok = s > 1e-6
    return locs[ok][np.argmin(s[ok])] if ok.any() else None


def place_by_definition(skin: trimesh.Trimesh, name: str, bone_mm: np.ndarray, direction: np.ndarray,
                        length_mm: float, rng: np.random.Generator) -> tuple[np.ndarray | None, str]:
    """The skin point of a pair with a fixed direction or a relation (not a thickness), and how it was placed.

    direction (3,) the table's (skull frame); the drawn direction is uniform in a CONE_DEG cone about it. A fixed
    direction: the first skin hit along it from the bone point (bone_mm (3,)). ACROSS: the relation's point
    bone + length_mm·direction (in the orbit's opening), carried forward (+x) to the skin. None: no skin there."""
    from fitting.tissue_population import cone_directions

    u = cone_directions(rng, (direction / np.linalg.norm(direction))[None], CONE_DEG)[0]
    if name in ACROSS:
        p = bone_mm + length_mm * u
        return _first_hit(skin, p, FORWARD), (
            f"{length_mm:.1f} mm from the bone along a direction {CONE_DEG:g} deg about the table's, then forward "
            f"(+x) to the skin")
    return _first_hit(skin, bone_mm, u), f"first skin hit along a direction {CONE_DEG:g} deg about the table's"


def _as_depth_dict(drawn, names) -> dict[str, float]:
    if isinstance(drawn, dict):
        return {n: float(drawn[n]) for n in names}
    arr = np.asarray(drawn, float).ravel()
    if len(arr) != len(names):
        raise ValueError(f"sample_depths gave {len(arr)} depths for {len(names)} landmarks")
    return dict(zip(names, map(float, arr)))


def embedded_head(seed: int = 0, params: SkinParams | None = None, sample_depths=None) -> Head:
    """The embedded default: the embedded skull and its annotated landmarks under a soft-tissue layer
    grown from tissue depths DRAWN (seeded) from the depth table's distribution (fitting.tissue), not its
    means, so a fit assuming the means is tested honestly. Facial landmarks: the skin over each cranial one
    along its bone normal, except the pairs the table gives a fixed direction or a relation (subnasale, soft
    zygion, the canthi): those by their own definition (place_by_definition; `Head.placed_by` says how), so the
    generator differs from the fit's prior (a cone, not its Gaussian; the skin's own depth along it)."""
    from digibot.paths import SKULL_MESH
    from fitting.landmarks import FACIAL_OF, embedded_skull_landmarks

    t0 = time.perf_counter()
    if sample_depths is None:
        from fitting.tissue import load_table, sample_depths

        # only thicknesses grow the skin: a pair with a fixed direction or an offset (ectoconchion ->
        # ectocanthion across the orbit) is a positional relation, not a depth of tissue over the bone
        in_table = {n for n, t in load_table().items() if t.direction == "normal"}
    else:
        in_table = None
    ann = embedded_skull_landmarks()
    names = [lm.name for lm in ann.landmarks]
    # landmarks the table has no depth for get the depth the skin has there, interpolated from the others
    drawn_names = [n for n in names if in_table is None or n in in_table]
    rng = np.random.default_rng(seed)
    drawn = _as_depth_dict(sample_depths(rng, drawn_names), drawn_names)
    skull = trimesh.load(SKULL_MESH, process=False)
    pts = np.array([lm.xyz_mm for lm in ann.landmarks], float)
    at = np.array([lm.xyz_mm for lm in ann.landmarks if lm.name in drawn], float)
    skin = grow_skin_to(skull, at, np.array([drawn[n] for n in names if n in drawn]), params or SkinParams(seed=seed))
    over, depth = skin_points_over(skull, skin, pts)
    placed = _relations(skin, names, pts, drawn, seed)
    for i, n in enumerate(names):
        if n in placed and placed[n][0] is not None:
            over[i], depth[i] = placed[n][0], float(np.linalg.norm(placed[n][0] - pts[i]))
    return Head(
        skull=skull,
        skull_ref=FileRef.of(SKULL_MESH, provenance="embedded skull (YahooJAPAN via Thingiverse 182365, CC BY 3.0)"),
        skin=skin,
        skull_landmarks=list(ann.landmarks),
        skin_points_mm={FACIAL_OF[n]: p for n, p in zip(names, over)},
        depths_mm=dict(zip(names, map(float, depth))),
        drawn_mm=drawn,
        provenance=f"soft-tissue layer grown over the embedded skull from tissue depths drawn with seed {seed}",
        seconds=time.perf_counter() - t0,
        placed_by={FACIAL_OF[n]: how if p is not None else "no skin hit: the skin over the bone normal"
                   for n, (p, how) in placed.items()},
    )


def _relations(skin, names, pts, drawn, seed) -> dict:
    """cranial name -> (skin point or None, how) for the table's fixed-direction and relation pairs
    (place_by_definition); its own RNG stream, so the drawn depths of a seed do not change."""
    from fitting.tissue import load_table, sample_depths

    table = load_table()
    rng = np.random.default_rng([seed, 1])
    out = {}
    for i, n in enumerate(names):
        t = table.get(n)
        if t is None or t.direction == "normal":
            continue
        length = drawn[n] if n in drawn else sample_depths(rng, [n], table)[n]
        out[n] = place_by_definition(skin, n, pts[i], np.asarray(t.direction, float), length, rng)
    return out


def _transformed(mesh: trimesh.Trimesh, matrix) -> trimesh.Trimesh:
    if matrix is not None:
        mesh = mesh.copy()
        mesh.apply_transform(np.asarray(matrix, float))
    return mesh


def annotated_head(path: str | Path) -> Head:
    """A real skull and skin pair annotated in a HeadLandmarks file (e.g. tests/data/head-bielefeld-
    landmarks.json, read from ../shared: tests and benchmarks only). Mesh paths are as the file records
    them, relative to the repository root where not absolute."""
    from digibot.paths import ROOT
    from fitting.landmarks import CRANIAL_OF, load_head

    t0 = time.perf_counter()
    hl = load_head(path)
    skull_path, skin_path = (Path(p) if Path(p).is_absolute() else ROOT / p for p in (hl.skull.mesh, hl.skin.mesh))
    from processing.mesh import load_mesh  # checked: a bad mesh file is a ValueError naming it

    skull = _transformed(load_mesh(skull_path), hl.skull.transform_matrix)
    skin = _transformed(load_mesh(skin_path), hl.skin.transform_matrix)
    skin_pts = {lm.name: np.asarray(lm.xyz_mm, float) for lm in hl.skin.landmarks}
    bone = {lm.name: np.asarray(lm.xyz_mm, float) for lm in hl.skull.landmarks}
    depths = {CRANIAL_OF[f]: float(np.linalg.norm(p - bone[CRANIAL_OF[f]])) for f, p in skin_pts.items()
              if CRANIAL_OF.get(f) in bone}
    return Head(
        skull=skull,
        skull_ref=FileRef.of(skull_path, provenance=f"{hl.credit} ({hl.licence})".strip()),
        skin=skin,
        skull_landmarks=list(hl.skull.landmarks),
        skin_points_mm=skin_pts,
        depths_mm=depths,
        drawn_mm={},
        provenance=f"skin surface {skin_path.name} of the same head ({hl.credit})",
        seconds=time.perf_counter() - t0,
    )


def head_camera(head: Head, yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0, focal_35mm=50.0, width_px=3000, height_px=4000):
    """The camera photographing `head` posed by (yaw, pitch, roll) from frontal: the head's centre on the
    optical axis, the head filling about 55 % of the image height."""
    lo, hi = head.skin.bounds
    return camlib.look_at_head(
        (lo + hi) / 2, yaw_deg, pitch_deg, roll_deg, focal_35mm, width_px, height_px, hi[2] - lo[2]
    )
