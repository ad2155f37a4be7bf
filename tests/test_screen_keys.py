"""Comparison keys: record content, model and options name a comparison; ids and paths do not."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from fitting import tissue
from matching.records import PhotoRecord, SkullRecord
from screening import keys

SKULL = SkullRecord(skull_id="s1", mesh="a/skull.ply", landmarks={"nasion": (90.0, 0.0, 10.0)},
                    normals={"nasion": (1.0, 0.0, 0.0)})
PHOTO = PhotoRecord(photo_id="p1", photo="a.jpg", width_px=3000, height_px=4000,
                    landmarks={"soft_nasion": (1500.0, 1800.0)})


def test_a_rename_keeps_the_key_a_landmark_edit_changes_it():
    renamed = SKULL.model_copy(update={"skull_id": "other", "mesh": "b/moved.ply"})
    assert keys.skull_key(renamed) == keys.skull_key(SKULL)
    edited = SKULL.model_copy(update={"landmarks": {"nasion": (90.5, 0.0, 10.0)}})
    assert keys.skull_key(edited) != keys.skull_key(SKULL)
    assert keys.photo_key(PHOTO.model_copy(update={"photo_id": "x", "photo": "y.jpg"})) == keys.photo_key(PHOTO)
    moved = PHOTO.model_copy(update={"landmarks": {"soft_nasion": (1501.0, 1800.0)}})
    assert keys.photo_key(moved) != keys.photo_key(PHOTO)


@dataclass
class Settings:
    """A model without a model_id: keyed by its class, settings and depth table."""

    table: dict
    robust: str = "huber"
    focal: str = "profile"


def test_the_model_is_keyed_by_its_model_id_when_it_has_one():
    class Tissue:
        model_id = "ab" * 32

    class PerPairs:  # a model_id of the landmark names: the model's own table is asked for
        def model_id(self, cranial):
            return f"id-of-{len(cranial)}-names"

    assert keys.model_id_of(Tissue()) == "ab" * 32 and keys.model_id_of(PerPairs()) == "id-of-0-names"
    table = tissue.load_table()
    a, b = Settings(table), Settings(table, focal="free")
    assert keys.model_id_of(a) == keys.model_id_of(Settings(dict(table))) != keys.model_id_of(b)
    name = next(iter(table))
    edited = {**table, name: table[name].model_copy(update={"depth_mm": table[name].depth_mm + 1})}
    assert keys.model_id_of(Settings(edited)) != keys.model_id_of(a)


@pytest.mark.parametrize("i", range(4))
def test_each_part_of_the_comparison_key_counts(i):
    parts = ["s", "p", "m", "o"]
    changed = list(parts)
    changed[i] = "x"
    assert keys.comparison_key(*parts) != keys.comparison_key(*changed)
    assert len(keys.comparison_key(*parts)) == 64


def test_the_recording_model_is_the_wrapped_one_plus_its_last_fit():
    import copy

    from screening.engine import Recording

    class M:
        calibration = "cal"
        model_id = "m" * 64

        def fit(self, *a):
            return ("fit", a)

    r = Recording(M())
    assert r.calibration == "cal" and keys.model_id_of(r) == "m" * 64 and r.last is None
    assert r.fit(1, 2) == ("fit", (1, 2)) and r.last == (("fit", (1, 2)), (1, 2))
    assert copy.copy(r).inner is r.inner
