"""Small holes are filled on their own beams, large ones left open and reported as holes; a later pass's
surface over a hole closes it."""
from pathlib import Path

import numpy as np
import pytest
import trimesh

from processing import fill, holes
from processing.scan import Ring, Scan

R_MM, LEVELS, POSITIONS = 40.0, 24, 90


def cylinder_scan(gaps: list[tuple[int, int]]) -> Scan:
    """A cylinder of radius R_MM on the turntable axis, levels 1 mm apart, with gaps at (level, position)."""
    rings = []
    deg = np.arange(POSITIONS) * 360.0 / POSITIONS
    w = -np.radians(deg)
    for k in range(LEVELS):
        z = 10.0 + k
        xyz = np.stack([R_MM * np.cos(w), R_MM * np.sin(w), np.full(POSITIONS, z)], axis=1)
        ok = np.ones(POSITIONS, bool)
        for lv, p in gaps:
            if lv == k:
                ok[p] = False
        xyz[~ok] = np.nan
        rings.append(Ring(k, z, np.arange(POSITIONS) * 10, deg, xyz, ok, Path("x")))
    return Scan(Path("x"), rings, {"config": {"positions_per_turn": POSITIONS},
                                   "instrument": {"geometry": {"laser_distance_mm": 250.0}}})


SMALL = [(5, 10), (5, 11), (6, 10), (6, 11)]
BIG = [(lv, p) for lv in range(10, 17) for p in range(40, 47)]  # 49 positions, ~150 mm²


def test_a_small_hole_is_filled_on_its_beams_a_large_one_left_open():
    scan = cylinder_scan(SMALL + BIG)
    filled, flags = fill.filled_scan(scan)
    for lv, p in SMALL:
        assert flags[lv][p]
        q = filled.rings[lv].xyz_mm[p]
        assert np.hypot(q[0], q[1]) == pytest.approx(R_MM, abs=1e-6)  # the radius its neighbours give
        assert np.degrees(np.arctan2(q[1], q[0])) % 360 == pytest.approx(-scan.rings[lv].turntable_deg[p] % 360)
    assert not any(flags[lv][p] for lv, p in BIG)
    mesh, face_filled, _ = fill.mesh_with_fill(scan)
    area = mesh.area_faces[face_filled].sum()
    assert 0 < area <= fill.MAX_FILL_MM2


def test_the_large_hole_is_reported_facing_out_and_closed_by_a_later_pass():
    scan = cylinder_scan(SMALL + BIG)
    _, _, flags = fill.mesh_with_fill(scan)
    found = holes.find_holes(scan, flags, [])
    assert len(found) == 1
    h = found[0]
    cell = 1.0 * R_MM * np.radians(360.0 / POSITIONS)
    assert h.area_mm2 == pytest.approx(len(BIG) * cell, rel=0.02)
    radial = h.centre_mm[:2] / np.linalg.norm(h.centre_mm[:2])
    assert np.dot(h.normal[:2], radial) > 0.95  # facing away from the axis
    cover = trimesh.creation.cylinder(radius=R_MM, height=40.0, sections=256)
    cover.apply_translation((0, 0, 20.0))
    assert holes.find_holes(scan, flags, [cover]) == []
    assert "facing sideways" in h.where()
