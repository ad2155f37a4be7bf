"""A synthetic scan folder, for processing's tests and benchmarks only (not part of the processing product).

Not the instrument's simulator (that is `sim/`, behind the real protocol): this casts the
same rays directly, so processing can be tested on meshes with a known surface (a sphere,
a cylinder, the embedded skull) without the scanner. The geometry (L, R, the sensor's angle
range, the turntable's steps a turn) is the instrument description's (`config/instrument.json`).

Geometry (docs/conventions.md): in the instrument frame the laser sits at (L, 0, z) and
aims along −x, the sensor at (L, R, z). With the turntable at ω the skull frame is the
instrument frame turned by Rz(−ω), so in the skull frame the laser is at Rz(−ω)(L, 0, z).
A point is a gap when the beam misses, when the sensor cannot see the spot (another part
of the object is in the way) or when the sensor angle A = atan(D/R) is outside its range.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import trimesh

from digibot.schemas import LevelRecord, ScanPoint, save_json
from digibot.protocol.instrument import Geometry, InstrumentConfig


def instrument_geometry() -> Geometry:
    """The instrument's geometry as `config/instrument.json` describes it."""
    return InstrumentConfig.load().geometry


def _rz(deg: np.ndarray) -> np.ndarray:
    """Rotation matrices about +z, shape (n, 3, 3)."""
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    m = np.zeros((len(t), 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1], m[:, 2, 2] = c, -s, s, c, 1.0
    return m


def cast_level(mesh: trimesh.Trimesh, z_mm: float, steps: np.ndarray,
               geometry: Geometry | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One turn at one level, turntable at `steps` (n,) motor steps from home: (turntable_deg (n,),
    xyz_mm (n, 3) skull frame with NaN at gaps, ok (n,) bool). `geometry`: the instrument's by default."""
    g = geometry or instrument_geometry()
    laser_mm, baseline_mm = g.laser_distance_mm, g.baseline_mm
    sensor_range_deg = (g.sensor_min_deg, g.sensor_max_deg)
    deg = steps * 360.0 / g.table_steps_per_turn
    rot = _rz(-deg)  # instrument frame -> skull frame
    laser = rot @ np.array([laser_mm, 0.0, z_mm])
    beam = rot @ np.array([-1.0, 0.0, 0.0])
    sensor = rot @ np.array([laser_mm, baseline_mm, z_mm])
    n = len(steps)
    xyz = np.full((n, 3), np.nan)
    locs, idx, _ = mesh.ray.intersects_location(laser, beam, multiple_hits=False)
    if len(idx):
        xyz[idx] = locs
    ok = np.isfinite(xyz[:, 0])
    # Sensor angle range: D = R tan A along the beam.
    dist = np.linalg.norm(xyz - laser, axis=1)
    a_deg = np.degrees(np.arctan2(dist, baseline_mm))
    ok &= (a_deg >= sensor_range_deg[0]) & (a_deg <= sensor_range_deg[1])
    # Line of sight sensor -> spot: the first thing the sensor's ray meets must be the spot.
    if ok.any():
        w = np.flatnonzero(ok)
        d = xyz[w] - sensor[w]
        rng = np.linalg.norm(d, axis=1)
        d /= rng[:, None]
        hit, hidx, _ = mesh.ray.intersects_location(sensor[w], d, multiple_hits=False)
        first = np.full(len(w), np.inf)
        first[hidx] = np.linalg.norm(hit - sensor[w][hidx], axis=1)
        ok[w[first < rng - 0.05]] = False
    xyz[~ok] = np.nan
    return deg, xyz, ok


def write_scan(mesh: trimesh.Trimesh, out_dir: str | Path, *, z_mm: np.ndarray,
               positions: int = 360, geometry: Geometry | None = None) -> Path:
    """Scan `mesh` at levels `z_mm` (k,), `positions` turntable positions a turn; write a scan folder."""
    g = geometry or instrument_geometry()
    out = Path(out_dir)
    (out / "levels").mkdir(parents=True, exist_ok=True)
    if g.table_steps_per_turn % positions:
        raise ValueError(f"positions {positions} must divide table_steps_per_turn {g.table_steps_per_turn}")
    steps = np.arange(positions) * (g.table_steps_per_turn // positions)
    for level, z in enumerate(np.asarray(z_mm, float)):
        deg, xyz, ok = cast_level(mesh, float(z), steps, g)
        points = [
            ScanPoint(step=int(s), turntable_deg=float(d), status="ok" if o else "gap",
                      xyz_mm=tuple(map(float, p)) if o else None)
            for s, d, p, o in zip(steps, deg, xyz, ok)
        ]
        save_json(LevelRecord(level=level, z_mm=float(z), points=points), out / "levels" / f"level_{level:04d}.json")
    manifest = {"source": "synth.scan (ray cast, no instrument)", "levels": len(z_mm),
                "positions_per_turn": positions}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return out


def skull_scan(out_dir: str | Path, *, dz_mm: float = 2.0, positions: int = 360) -> Path:
    """The embedded skull scanned from just above the plate to just below its top."""
    from digibot.paths import SKULL_MESH

    mesh = trimesh.load(SKULL_MESH, process=False)
    top = float(mesh.bounds[1, 2])
    z = np.arange(dz_mm / 2, top, dz_mm)
    return write_scan(mesh, out_dir, z_mm=z, positions=positions)


def sphere_mesh(radius_mm: float = 40.0, centre_z_mm: float = 50.0) -> trimesh.Trimesh:
    """An icosphere of `radius_mm` centred on the turntable axis at height `centre_z_mm`."""
    m = trimesh.creation.icosphere(subdivisions=5, radius=radius_mm)
    m.apply_translation([0, 0, centre_z_mm])
    return m


def sphere_levels(radius_mm: float = 40.0, centre_z_mm: float = 50.0, n: int = 20) -> np.ndarray:
    """`n` levels (mm, shape (n,)) strictly inside the sphere's height, so every ring is a full turn."""
    return centre_z_mm + radius_mm * np.cos(np.linspace(math.pi * 0.95, math.pi * 0.05, n))


def warped_skull(seed: int = 0, mean_shift_mm: float = 5.0, wavelength_mm: float = 80.0) -> trimesh.Trimesh:
    """Another skull for the wrong-mount tests: the embedded one bent by a smooth seeded field (three sine
    waves of `wavelength_mm` along random directions, one per axis) scaled so its vertices move by
    `mean_shift_mm` on average; lowered back onto the plate (z >= 0)."""
    from digibot.paths import SKULL_MESH

    m = trimesh.load(SKULL_MESH, process=False)
    rng = np.random.default_rng([seed, 0xBE4D])
    v = np.asarray(m.vertices, float)
    k = rng.normal(size=(3, 3))
    k *= 2 * np.pi / wavelength_mm / np.linalg.norm(k, axis=1, keepdims=True)
    d = np.sin(v @ k.T + rng.uniform(0, 2 * np.pi, 3))  # (n, 3): component i from wave i
    d *= mean_shift_mm / np.linalg.norm(d, axis=1).mean()
    w = v + d
    w[:, 2] -= w[:, 2].min()
    return trimesh.Trimesh(w, m.faces, process=False)


def write_pass(root: str | Path, mesh: trimesh.Trimesh, *, pass_index: int = 1, pose_hint: str = "upright",
               dz_mm: float = 2.0, positions: int = 180, seed: int = 0) -> Path:
    """A complete scan pass of `mesh` (as it sits on the plate) as the scanner writes it (ScanManifest,
    LevelRecords) into `root` (pass 1) or `root`/pass_NN, ray cast without the instrument (noise-free):
    for tests of registration and merging that need whole passes in seconds."""
    from instrument.scan_config import ScanConfig
    from instrument.store import ScanFolder, pass_dir

    inst = InstrumentConfig.load()
    g = inst.geometry
    top = min(float(mesh.bounds[1, 2]), g.elevator_max_mm)
    cfg = ScanConfig.load("default").model_copy(update={"name": "synth", "z_start_mm": dz_mm / 2, "z_stop_mm": top,
                                                        "pitch_mm": dz_mm, "positions_per_turn": positions})
    f = ScanFolder.create(pass_dir(root, pass_index), cfg, inst, seed=seed, pass_index=pass_index,
                          pose_hint=pose_hint)
    steps = np.asarray(cfg.table_steps(g.table_steps_per_turn))
    for k, step_z in enumerate(cfg.level_steps(g.elevator_steps_per_mm)):
        z = step_z / g.elevator_steps_per_mm
        deg, xyz, ok = cast_level(mesh, z, steps, g)
        pts = [ScanPoint(step=int(s), turntable_deg=float(d), status="ok" if o else "gap",
                         xyz_mm=tuple(map(float, p)) if o else None) for s, d, p, o in zip(steps, deg, xyz, ok)]
        f.write_level(LevelRecord(level=k, z_mm=z, points=pts))
    f.manifest.state = "complete"
    f.save_manifest()
    return f.root
