"""The fit against the known truth on the embedded default: heads grown over the embedded skull from
tissue depths drawn with several seeds, photographed through random cameras, fitted with the tissue model
and only the focal range (no EXIF), as the demo does it (fitting.fit_case; landmarks the depth table lacks
given its generic prior, said so), robust loss as fit_case (Huber).

    .venv/bin/python bench/synth_fit.py [--json] [--seeds 3] [--cameras 8]

Cameras: yaw ±30°, pitch ±15°, roll ±8° from frontal, f35 35–135 mm, 3000 × 4000 px; facial landmarks =
the head's skin points (over the cranial ones along the bone normal, or by their own definition for the table's
fixed-direction and relation pairs: synth.heads.place_by_definition) that the depth buffer shows, 1 px of noise.
Prints a table and,
last with --json, one JSON object {"cases": N, "overlay_error_pct": {median, p90, max}, "rotation_error_deg":
{...}, "focal_error_pct": {...}, "focal_at_bound_frac", "per_case": [...]}; overlay error relative to the
inter-ectocanthion distance of the true projections. Seeds differ from the demo's (config/demo.json).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np

from digibot.schemas import Case, FileRef, Landmark2D, Photo
from fitting.fit_case import fit_case
from fitting import camera as camlib
from render import gl, report
from synth import heads
from synth import photo
from digibot.demo import no_depth_overrides

W, H = 3000, 4000


def stats(v):
    v = np.asarray(v, float)
    return {
        "median": round(float(np.median(v)), 3),
        "p90": round(float(np.percentile(v, 90)), 3),
        "max": round(float(v.max()), 3),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--cameras", type=int, default=8)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(2026)
    rows = []
    print(
        f"{'seed':>5} {'yaw':>6} {'pitch':>6} {'roll':>5} {'f35':>5} {'pairs':>5} "
        f"{'err %':>6} {'rot °':>6} {'f err %':>8}"
    )
    t0 = time.perf_counter()
    for seed in range(101, 101 + args.seeds):
        head = heads.embedded_head(seed)
        names = list(head.skin_points_mm)
        pts = np.array([head.skin_points_mm[n] for n in names])
        for _ in range(args.cameras):
            yaw, pitch, roll = rng.uniform(-30, 30), rng.uniform(-15, 15), rng.uniform(-8, 8)
            f35 = rng.uniform(35, 135)
            cam = heads.head_camera(head, yaw, pitch, roll, f35, W, H)
            seen = photo.visible(cam, gl.render(head.skin, cam, photo.photo_lighting()), pts)
            uv_true = camlib.project(cam, pts)
            uv = uv_true + rng.normal(0.0, 1.0, uv_true.shape)
            face = [Landmark2D(name=n, uv_px=tuple(u)) for n, u, s in zip(names, uv, seen) if s]
            case = Case(case_id=f"bench-{seed}", skull=head.skull_ref, skull_landmarks=head.skull_landmarks,
                        photo=Photo(original=FileRef(path="(not written)"), width_px=W, height_px=H),
                        face_landmarks=face, truth=cam)
            case.tissue = no_depth_overrides(case)
            fit = fit_case(case, mesh=head.skull)
            iec = float(np.linalg.norm(uv_true[names.index("ectocanthion_l")] - uv_true[names.index("ectocanthion_r")]))
            e = report.overlay_error(case, fit, head.skull.vertices, iec)
            rows.append(
                dict(
                    seed=seed,
                    yaw=round(yaw, 1),
                    pitch=round(pitch, 1),
                    roll=round(roll, 1),
                    f35=round(f35, 1),
                    pairs=len(fit.residuals),
                    overlay_error_pct=round(e["overlay_error_pct"], 3),
                    rotation_error_deg=round(e["rotation_error_deg"], 3),
                    focal_error_pct=round(e["focal_error_pct"], 2),
                    focal_at_bound=fit.focal_at_bound,
                )
            )
            r = rows[-1]
            print(
                f"{seed:5d} {yaw:6.1f} {pitch:6.1f} {roll:5.1f} {f35:5.0f} {r['pairs']:5d} "
                f"{r['overlay_error_pct']:6.2f} "
                f"{r['rotation_error_deg']:6.2f} {r['focal_error_pct']:8.1f}"
            )
    out = {"cases": len(rows), "overlay_error_pct": stats([r["overlay_error_pct"] for r in rows]),
           "rotation_error_deg": stats([r["rotation_error_deg"] for r in rows]),
           "focal_error_pct": stats([abs(r["focal_error_pct"]) for r in rows]),
           "focal_at_bound_frac": round(float(np.mean([r["focal_at_bound"] for r in rows])), 3),
           "seconds": round(time.perf_counter() - t0, 1), "per_case": rows}
    print(
        f"overlay error: median {out['overlay_error_pct']['median']:.2f} %, "
        f"p90 {out['overlay_error_pct']['p90']:.2f} % "
        f"of the inter-ectocanthion distance over {len(rows)} cases"
    )
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
