"""The results database on SQLite: WAL, schema version and migrations, idempotent inserts, clear errors."""
from __future__ import annotations

import pytest
import sqlalchemy as sa

from screening import db


def _row(key, **kw):
    base = {"key": key, "skull_key": "s", "photo_key": key, "model_id": "m", "options_key": "o", "skull_id": "s",
            "photo_id": key, "status": "ok"}
    return {**base, **kw}


def test_a_new_database_is_wal_and_versioned(tmp_path):
    eng = db.open_db(f"sqlite:///{tmp_path / 'r.sqlite'}")
    with eng.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        v = c.execute(sa.select(db.META.c.value).where(db.META.c.key == "schema_version")).scalar()
    assert int(v) == db.SCHEMA_VERSION


def test_insert_is_idempotent_and_one_transaction(tmp_path):
    eng = db.open_db(str(tmp_path / "r.sqlite"))  # a bare path is a SQLite file
    assert db.insert_rows(eng, db.COMPARISONS, [_row("a"), _row("b")]) == 2
    assert db.insert_rows(eng, db.COMPARISONS, [_row("a", status="failed"), _row("c")]) == 1
    with eng.connect() as c:
        rows = dict(c.execute(sa.select(db.COMPARISONS.c.key, db.COMPARISONS.c.status)).all())
    assert rows == {"a": "ok", "b": "ok", "c": "ok"}  # the stored row is kept, not overwritten
    assert db.stored_keys(eng, ["a", "c", "zz"]) == {"a", "c"}
    with pytest.raises(sa.exc.IntegrityError):  # the same comparison under another key is refused too
        db.insert_rows(eng, db.COMPARISONS, [_row("d", photo_key="a")])
    assert db.stored_keys(eng, ["d"]) == set()


def test_a_newer_database_is_refused_and_an_older_one_migrated(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'r.sqlite'}"
    eng = db.open_db(url)
    with eng.begin() as c:
        c.execute(sa.update(db.META).values(value=str(db.SCHEMA_VERSION + 1)))
    with pytest.raises(ValueError, match="newer digibot"):
        db.open_db(url)
    with eng.begin() as c:
        c.execute(sa.update(db.META).values(value=str(db.SCHEMA_VERSION)))
    # the next version's step: applied once, in order, and the version recorded
    done = []
    monkeypatch.setattr(db, "SCHEMA_VERSION", db.SCHEMA_VERSION + 1)
    monkeypatch.setitem(db.MIGRATIONS, db.SCHEMA_VERSION - 1, lambda conn: done.append(1))
    db.open_db(url)
    db.open_db(url)
    assert done == [1]
    monkeypatch.setattr(db, "SCHEMA_VERSION", db.SCHEMA_VERSION + 1)
    with pytest.raises(ValueError, match="no migration"):
        db.open_db(url)


@pytest.mark.parametrize("url,msg", [("mysql://x/y", "scheme 'mysql' is not supported"),
                                     ("sqlite:////no/such/folder/r.sqlite", "--db sqlite:////no/such")])
def test_a_bad_url_is_one_line(url, msg):
    with pytest.raises(ValueError, match=msg) as e:
        db.open_db(url)
    assert "\n" not in str(e.value)
