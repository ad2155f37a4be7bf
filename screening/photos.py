"""Reading the inputs of a screen: photo records (a folder) and skull records, each checked once.

A photo file is a photo record (matching.records.PhotoRecord JSON) or a case file (its photo half);
a skull is a case file (its skull half: the mesh is read and checked against its digest, bone normals
computed) or a skull record (matching.records.SkullRecord JSON). A photo that fails its check (not
JSON, a schema error, fewer landmarks than a fit needs) is kept as a failed row with a one-line error
naming the file and field, so the screen records its comparisons as failed and goes on.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from matching.records import PhotoRecord, SkullRecord
from screening import keys


def _validation(e) -> str:
    from digibot.errors import validation_message

    return validation_message(e)


def read_photo(path: Path) -> dict:
    """The `photos` row of one file: status ok with its record, or failed with its error (never raises)."""
    from pydantic import ValidationError

    from matching.compare import MIN_PAIRS

    data = path.read_bytes()
    failed = {"photo_key": "file:" + hashlib.sha256(data).hexdigest(), "photo_id": path.stem,
              "source": str(path), "status": "failed", "record": None}
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        return {**failed, "error": f"{path.name}: not JSON ({e})"}
    try:
        if isinstance(doc, dict) and "case_id" in doc:
            from digibot.schemas import Case
            from matching.records import photo_record_from_case

            rec = photo_record_from_case(Case.model_validate(_upgrade_case(doc)))
        else:
            rec = PhotoRecord.model_validate(doc)
    except ValidationError as e:
        return {**failed, "error": f"{path.name}: {_validation(e)}"}
    except ValueError as e:
        return {**failed, "error": f"{path.name}: {e}"}
    if len(rec.landmarks) < MIN_PAIRS:
        return {**failed, "photo_id": rec.photo_id,
                "error": f"{path.name}: landmarks: {len(rec.landmarks)} landmarks, at least {MIN_PAIRS} are needed"}
    return {"photo_key": keys.photo_key(rec), "photo_id": rec.photo_id, "source": str(path), "status": "ok",
            "error": None, "record": rec.model_dump_json()}


def _upgrade_case(doc: dict) -> dict:
    from digibot.migrations import upgrade
    from digibot.schemas import CASE_SCHEMA_VERSION

    return upgrade("Case", doc, CASE_SCHEMA_VERSION)


def read_photo_dir(folder: str | Path) -> list[dict]:
    """The `photos` rows of every *.json in a folder (sorted by name). ValueError if it is not a folder
    or holds no *.json."""
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"--photos {folder}: not a folder")
    files = sorted(d.glob("*.json"))
    if not files:
        raise ValueError(f"--photos {folder}: no *.json photo records in it")
    return [read_photo(p) for p in files]


def read_skull(path: str | Path) -> SkullRecord:
    """A skull record from a case file (mesh read and checked) or a skull record file. ValueError naming the
    file and field (FileNotFoundError for a missing mesh is turned into one too)."""
    from pydantic import ValidationError

    p = Path(path)
    try:
        doc = json.loads(p.read_bytes())
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not JSON ({e})") from None
    try:
        if isinstance(doc, dict) and "case_id" in doc:
            from digibot.paths import case_dir
            from digibot.schemas import Case
            from matching.records import skull_record_from_case

            return skull_record_from_case(Case.model_validate(_upgrade_case(doc)), case_dir(p))
        return SkullRecord.model_validate(doc)
    except ValidationError as e:
        raise ValueError(f"{path}: {_validation(e)}") from None
    except (ValueError, KeyError, FileNotFoundError, OSError) as e:
        raise ValueError(f"{path}: {e}") from None
