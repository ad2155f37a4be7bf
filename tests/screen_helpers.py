"""Small screening inputs from the match-statistics population (matching/population.py, synthetic.py)."""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np


@lru_cache(maxsize=None)
def persons(n: int = 3, seed: int = 0):
    """n different persons made from the embedded skull (seeded)."""
    from matching import population as P

    return tuple(P.make_population([P.load_oded()], n, seed=seed))


def photo_records(n_persons: int = 3, cameras: int = 2, seed: int = 0) -> list:
    """PhotoRecords: `cameras` seeded photographs of each person's grown face, ids "<person>/<camera>"."""
    from matching import population as P
    from matching import synthetic as Y

    out = []
    for i, p in enumerate(persons(n_persons, seed)):
        for c in range(cameras):
            rng = np.random.default_rng([seed, i, c])
            face = P.grow_face(p, rng)
            photo, _ = Y.photograph(face, p, Y.draw_camera(rng), None, 2.0, rng, f"{p.name}/{c}")
            if photo is not None:
                out.append(photo)
    return out


def write_photos(folder: Path, records) -> list[Path]:
    """Each record as <folder>/<n>.json."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, r in enumerate(records):
        p = folder / f"{k:05d}.json"
        p.write_text(r.model_dump_json())
        paths.append(p)
    return paths


def write_skulls(folder: Path, n_persons: int = 3, which=(0, 1), seed: int = 0) -> list[Path]:
    """Skull record files of the chosen persons."""
    from matching import synthetic as Y

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i in which:
        rec = Y.skull_record(persons(n_persons, seed)[i])
        p = folder / f"skull-{i}.json"
        p.write_text(json.dumps(rec.model_dump(mode="json")))
        out.append(p)
    return out
