"""Per skull: the ranked candidate list (CSV, JSON) and the full FitResult of the top K.

Ranked by log10 LR when the comparisons carry one; without a calibration by the fit's RMS residual,
which the match-statistics bench found no better than chance, and every output says so (NO_LR).
Not assessable and failed comparisons follow, in that order.
"""
from __future__ import annotations

import csv
import io
import json
import re
from types import SimpleNamespace
from typing import Optional

from pydantic import BaseModel, ConfigDict

from screening import db

NO_LR = ("no better than chance (AUC ≈ 0.5): ranked by the fit's residual alone, no likelihood ratio "
         "(no calibration)")
CAVEAT = ("decision support, not an identification: the LR is calibrated on a generated population of "
          "different persons, not on real casework")


class Candidate(BaseModel):
    """One row of a ranked list."""

    model_config = ConfigDict(extra="forbid")
    rank: int
    photo_id: str
    photo_key: str
    status: str
    log10_lr: Optional[float] = None
    log10_lr_ci95: Optional[tuple[float, float]] = None
    verbal: Optional[dict] = None
    rms_px: Optional[float] = None
    scores: Optional[dict] = None
    camera: dict
    n_pairs: Optional[int] = None
    warnings: list[str] = []
    error: Optional[str] = None
    time_ms: Optional[float] = None


class RankedList(BaseModel):
    """A skull's ranked candidates (ranked.json)."""

    model_config = ConfigDict(extra="forbid")
    skull_id: str
    skull_key: str
    model_id: str
    options_key: str
    ranked_by: str  # "log10_lr" or NO_LR
    caveat: str
    counts: dict[str, int]
    candidates: list[Candidate]


def _key(r: dict):
    if r["status"] == "ok":
        return (0, -r["log10_lr"]) if r["log10_lr"] is not None else (1, r["rms_px"])
    return (2 if r["status"] == "not_assessable" else 3, r["photo_id"])


def ranked(skull_id: str, skull_key: str, model_id: str, options_key: str, rows: list[dict]) -> RankedList:
    """The ranked list of one skull's stored rows (screening.db.comparison_rows)."""
    rows = sorted(rows, key=_key)
    lr = any(r["status"] == "ok" for r in rows) and all(r["log10_lr"] is not None for r in rows
                                                        if r["status"] == "ok")
    counts: dict[str, int] = {}
    cands = []
    for i, r in enumerate(rows, 1):
        counts[r["status"]] = counts.get(r["status"], 0) + 1
        ci = (r["log10_lr_lo"], r["log10_lr_hi"]) if r["log10_lr_lo"] is not None else None
        cands.append(Candidate(rank=i, photo_id=r["photo_id"], photo_key=r["photo_key"], status=r["status"],
                               log10_lr=r["log10_lr"], log10_lr_ci95=ci, verbal=r["verbal"], rms_px=r["rms_px"],
                               scores=r["scores"], camera={c: r[c] for c in db.CAMERA}, n_pairs=r["n_pairs"],
                               warnings=r["warnings"] or [], error=r["error"], time_ms=r["time_ms"]))
    return RankedList(skull_id=skull_id, skull_key=skull_key, model_id=model_id, options_key=options_key,
                      ranked_by="log10_lr" if lr else NO_LR, caveat=CAVEAT, counts=counts, candidates=cands)


def to_csv(rl: RankedList) -> str:
    """The ranked list as CSV; its first line names what it is ranked by."""
    buf = io.StringIO()
    buf.write(f"# ranked by: {rl.ranked_by}; {rl.caveat}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["rank", "photo_id", "status", "log10_lr", "log10_lr_lo", "log10_lr_hi", "verbal_enfsi", "rms_px",
                *[f"score_{k}" for k in _score_names(rl)], *db.CAMERA, "n_pairs", "warnings", "error"])
    for c in rl.candidates:
        lo, hi = c.log10_lr_ci95 or (None, None)
        w.writerow([c.rank, c.photo_id, c.status, c.log10_lr, lo, hi, (c.verbal or {}).get("enfsi"), c.rms_px,
                    *[(c.scores or {}).get(k) for k in _score_names(rl)], *[c.camera[k] for k in db.CAMERA],
                    c.n_pairs, "; ".join(c.warnings), c.error])
    return buf.getvalue()


def _score_names(rl: RankedList) -> list[str]:
    return sorted({k for c in rl.candidates for k in (c.scores or {})})


def folder_name(skull_id: str, skull_key: str) -> str:
    """A skull's output folder: its id made file-safe, and the start of its key (two skulls may share an id)."""
    return f"{re.sub(r'[^A-Za-z0-9._-]+', '_', skull_id)[:60]}-{skull_key[:8]}"


def full_fit(skull, photo, model, row: dict):
    """The FitResult (digibot.schemas) of one stored comparison, refitted by compare_pair itself; None if the
    refit does not reproduce the stored scores (the stored row then stands alone)."""
    import numpy as np

    from fitting.fit_case import to_result
    from matching.compare import compare_pair, pairs_of
    from screening.engine import Recording, fit_of

    rec = Recording(model)
    res = compare_pair(skull, photo, rec)
    if rec.last is None or json.loads(json.dumps(res.scores)) != row["scores"]:
        return None
    f, args = rec.last
    fit = fit_of(rec.last)
    if len(args) == 3:  # fit(pair priors, uv, photo) -> (Fit, TissueFit or None): the fitted skin points
        pri, uv, _ = args
        tf = f[1] if isinstance(f, tuple) else None
        X, depths = (tf.skin_mm if tf is not None else pri.mean_skin()), list(pri.depth_mm)
    else:  # fit(B, normals, names, uv, size, focal): the table depth along the bone normal
        B, N, names, uv = args[:4]
        mu, _ = model.prior(names)
        X, depths = np.asarray(B, float) + np.asarray(mu)[:, None] * np.asarray(N, float), list(mu)
    facial = [f for _, f in pairs_of(skull, photo)]
    out = to_result(skull.skull_id, fit, [SimpleNamespace(facial=f) for f in facial], np.asarray(uv), X, depths)
    out.model_id = getattr(res, "model_id", None) or row["model_id"]
    return out
