"""The results database (SQLAlchemy Core): SQLite by default, PostgreSQL by URL; schema version and migrations.

Tables: `meta` (schema_version), `skulls` and `photos` (each record once, by content key; a photo that
failed its check is kept with its error), `comparisons` (one row per comparison, primary key
screening.keys.comparison_key, so a rerun or a re-sent batch cannot duplicate a row) and `fits` (the full
FitResult of the top K per skull). One writer: the client process inserts each batch in one transaction
(INSERT … ON CONFLICT DO NOTHING), so a killed client leaves only whole batches. SQLite runs in WAL mode
(readers never block the writer; a committed transaction survives a killed process).
"""
from __future__ import annotations

import json
import time
from typing import Callable, Iterable

import sqlalchemy as sa

SCHEMA_VERSION = 1
meta = sa.MetaData()

META = sa.Table("meta", meta, sa.Column("key", sa.String(64), primary_key=True), sa.Column("value", sa.Text))
SKULLS = sa.Table(
    "skulls", meta,
    sa.Column("skull_key", sa.String(64), primary_key=True),
    sa.Column("skull_id", sa.Text, nullable=False),
    sa.Column("source", sa.Text),
    sa.Column("record", sa.Text, nullable=False),
)
PHOTOS = sa.Table(
    "photos", meta,
    sa.Column("photo_key", sa.String(70), primary_key=True),  # a record's key, or "file:" + the file's SHA-256
    sa.Column("photo_id", sa.Text, nullable=False),
    sa.Column("source", sa.Text),
    sa.Column("status", sa.String(16), nullable=False),  # ok | failed
    sa.Column("error", sa.Text),
    sa.Column("record", sa.Text),
)
CAMERA = ("rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm", "focal_px")
COMPARISONS = sa.Table(
    "comparisons", meta,
    sa.Column("key", sa.String(64), primary_key=True),
    sa.Column("skull_key", sa.String(64), nullable=False),
    sa.Column("photo_key", sa.String(70), nullable=False),
    sa.Column("model_id", sa.String(64), nullable=False),
    sa.Column("options_key", sa.String(64), nullable=False),
    sa.Column("skull_id", sa.Text, nullable=False),
    sa.Column("photo_id", sa.Text, nullable=False),
    sa.Column("fit_model_id", sa.String(64)),  # the model_id the comparison itself reports, when it does
    sa.Column("status", sa.String(16), nullable=False),  # ok | not_assessable | failed
    sa.Column("error", sa.Text),
    *[sa.Column(c, sa.Float) for c in CAMERA],  # rotation vector (deg), translation (mm), focal (px)
    sa.Column("rms_px", sa.Float),
    sa.Column("n_pairs", sa.Integer),
    sa.Column("scores", sa.Text),  # JSON: score name -> value or null
    sa.Column("log10_lr", sa.Float),
    sa.Column("log10_lr_lo", sa.Float),
    sa.Column("log10_lr_hi", sa.Float),
    sa.Column("verbal", sa.Text),  # JSON
    sa.Column("warnings", sa.Text),  # JSON list of the comparison's reasons
    sa.Column("time_ms", sa.Float),
    sa.Column("worker", sa.Text),
    sa.Column("stored_at", sa.Float),
    sa.UniqueConstraint("skull_key", "photo_key", "model_id", "options_key", name="uq_comparison"),
)
sa.Index("ix_comparisons_skull", COMPARISONS.c.skull_key, COMPARISONS.c.model_id, COMPARISONS.c.options_key)
FITS = sa.Table("fits", meta, sa.Column("key", sa.String(64), primary_key=True), sa.Column("fit", sa.Text))

# from_version -> function(connection) that lifts the database one version (none yet: version 1 is the first)
MIGRATIONS: dict[int, Callable] = {}


def engine_url(url: str) -> str:
    """The SQLAlchemy URL of `--db URL`: postgresql:// goes through psycopg 3; a bare path is a SQLite file."""
    if "://" not in url:
        return f"sqlite:///{url}"
    scheme = url.split("://", 1)[0]
    if scheme in ("postgresql", "postgres"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    if scheme in ("sqlite", "postgresql+psycopg"):
        return url
    raise ValueError(f"--db {url}: the scheme '{scheme}' is not supported (sqlite:///FILE or postgresql://...)")


def _sqlite_pragmas(dbapi_conn, _record):
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=NORMAL")  # in WAL: durable against a killed process, not a power cut
    cur.execute("PRAGMA busy_timeout=30000")
    cur.close()


def open_db(url: str) -> sa.Engine:
    """Connect, create the tables of a new database, migrate an older one. ValueError (one line) for a URL
    that does not connect or a database written by a newer digibot."""
    from sqlalchemy import event

    eng = sa.create_engine(engine_url(url), future=True)
    if eng.dialect.name == "sqlite":
        event.listen(eng, "connect", _sqlite_pragmas)
    try:
        with eng.begin() as c:
            meta.create_all(c)
            row = c.execute(sa.select(META.c.value).where(META.c.key == "schema_version")).first()
            if row is None:
                c.execute(sa.insert(META).values(key="schema_version", value=str(SCHEMA_VERSION)))
            else:
                migrate(c, int(row[0]))
    except sa.exc.SQLAlchemyError as e:
        raise ValueError(f"--db {url}: {str(e.orig if hasattr(e, 'orig') else e).splitlines()[0]}") from None
    return eng


def migrate(conn, version: int) -> None:
    """Lift a database of `version` to SCHEMA_VERSION, one registered step at a time."""
    if version > SCHEMA_VERSION:
        raise ValueError(f"schema_version {version}: written by a newer digibot (this one reads up to "
                         f"{SCHEMA_VERSION}); upgrade digibot")
    while version < SCHEMA_VERSION:
        step = MIGRATIONS.get(version)
        if step is None:
            raise ValueError(f"schema_version {version}: no migration to {version + 1} (screening/db.py)")
        step(conn)
        version += 1
        conn.execute(sa.update(META).where(META.c.key == "schema_version").values(value=str(version)))


def _insert(conn, table: sa.Table, rows: list[dict]) -> int:
    if conn.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    pk = [c.name for c in table.primary_key.columns]
    res = conn.execute(insert(table).on_conflict_do_nothing(index_elements=pk), rows)
    return max(res.rowcount, 0)


def insert_rows(eng: sa.Engine, table: sa.Table, rows: list[dict]) -> int:
    """Insert rows in ONE transaction, skipping any whose key is stored; the number inserted."""
    if not rows:
        return 0
    with eng.begin() as c:
        return _insert(c, table, rows)


def stored_keys(eng: sa.Engine, keys: Iterable[str]) -> set[str]:
    """Which of these comparison keys are stored."""
    keys = list(keys)
    out: set[str] = set()
    with eng.connect() as c:
        for i in range(0, len(keys), 500):
            q = sa.select(COMPARISONS.c.key).where(COMPARISONS.c.key.in_(keys[i:i + 500]))
            out.update(r[0] for r in c.execute(q))
    return out


def comparison_rows(eng: sa.Engine, skull_key: str, model_id: str, options_key: str) -> list[dict]:
    """Every stored comparison of one skull under one model and options (dicts, JSON columns decoded)."""
    q = sa.select(COMPARISONS).where(COMPARISONS.c.skull_key == skull_key, COMPARISONS.c.model_id == model_id,
                                     COMPARISONS.c.options_key == options_key)
    with eng.connect() as c:
        rows = [dict(r._mapping) for r in c.execute(q)]
    for r in rows:
        for k in ("scores", "verbal", "warnings"):
            r[k] = json.loads(r[k]) if r[k] else None
    return rows


def now() -> float:
    """Seconds since the epoch (stored_at)."""
    return time.time()
