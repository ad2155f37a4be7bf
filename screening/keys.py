"""What names a comparison: the records' content, the model, the options — never a file or record name.

A skull's key is the SHA-256 of its record's canonical JSON without `skull_id` and `mesh` (the path as
recorded); a photo's without `photo_id` and `photo`. So a landmark edit makes a new comparison and a
rename does not. The model is keyed by its `model_id` (the tissue fit carries one); a model without one
by the SHA-256 of its class, settings and depth table.
"""
from __future__ import annotations

import hashlib
import json

from matching.records import PhotoRecord, SkullRecord


def canonical_sha256(obj) -> str:
    """SHA-256 of a JSON value's canonical text (sorted keys, no whitespace)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def skull_key(rec: SkullRecord) -> str:
    """The skull's content key (its id and mesh path left out)."""
    return canonical_sha256(rec.model_dump(mode="json", exclude={"skull_id", "mesh"}))


def photo_key(rec: PhotoRecord) -> str:
    """The photo record's content key (its id and photo path left out)."""
    return canonical_sha256(rec.model_dump(mode="json", exclude={"photo_id", "photo"}))


def model_id_of(model) -> str:
    """The model's `model_id` when it has one (a method of the landmark names is asked for the model's own
    table: no names), else the SHA-256 of its class, fit settings and depth table."""
    mid = getattr(model, "model_id", None)
    if callable(mid):
        mid = mid([])
    if isinstance(mid, str) and mid:
        return mid
    table = {k: v.model_dump(mode="json") for k, v in sorted((getattr(model, "table", None) or {}).items())}
    return canonical_sha256({"class": type(model).__name__, "robust": getattr(model, "robust", None),
                             "focal": getattr(model, "focal", None), "table": table})


def options_of(model) -> dict:
    """The options of a comparison that are not the tissue model: the calibration (its SHA-256)."""
    from matching.calibration import canonical_sha256 as cal_sha

    cal = getattr(model, "calibration", None)
    return {"calibration_sha256": cal_sha(cal) if cal is not None else None}


def comparison_key(skull: str, photo: str, model_id: str, options: str) -> str:
    """The unique key of one comparison: SHA-256 over the four keys."""
    return hashlib.sha256(f"{skull}:{photo}:{model_id}:{options}".encode()).hexdigest()
