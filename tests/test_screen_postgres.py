"""A small screen against a real PostgreSQL server (the Debian package, a throwaway cluster in a temporary
folder): the same rows as on SQLite, an idempotent rerun, and `digibot screen report` from it."""
from __future__ import annotations

import json

import pytest
import sqlalchemy as sa

import screen_helpers as H
from screening import cli, db

PG = H.Postgres()
pytestmark = pytest.mark.skipif(PG.skip is not None, reason=str(PG.skip))


@pytest.fixture(scope="module")
def pg_url():
    url = PG.start()
    yield url
    PG.stop()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("screen")
    H.write_photos(d / "photos", H.photo_records(2, 2))
    return d, H.write_skulls(d / "skulls", which=(0,))


def _rows(url):
    with db.open_db(url).connect() as c:
        return {r.key: (json.loads(r.scores), r.log10_lr, r.focal_px, r.status)
                for r in c.execute(sa.select(db.COMPARISONS))}


def test_a_screen_on_postgresql_equals_the_sqlite_one(pg_url, inputs, tmp_path, capsys):
    d, skulls = inputs
    args = [*map(str, skulls), "--photos", str(d / "photos"), "--workers", "0", "--no-progress", "--fit", "previous",
            "--calibration", "none"]
    assert cli.main([*args, "--db", pg_url, "--out", str(tmp_path / "pg")]) == 0
    lite = f"sqlite:///{tmp_path / 'r.sqlite'}"
    assert cli.main([*args, "--db", lite, "--out", str(tmp_path / "lite")]) == 0
    assert _rows(pg_url) == _rows(lite) and len(_rows(pg_url)) == 4
    assert db.open_db(pg_url).dialect.name == "postgresql"
    capsys.readouterr()
    assert cli.main([*args, "--db", pg_url, "--out", str(tmp_path / "pg")]) == 0
    assert "0 computed now, 4 already stored" in capsys.readouterr().out
    assert len(_rows(pg_url)) == 4
    assert cli.main(["report", "--db", pg_url, "--out", str(tmp_path / "rep"), "--top", "3", "--fit", "previous",
                     "--calibration", "none"]) == 0
    html = next((tmp_path / "rep").glob("*/summary.html")).read_text()
    assert html.count("<svg") == 3


def test_a_postgresql_url_that_does_not_connect_is_one_line(pg_url, inputs, tmp_path, capsys):
    d, skulls = inputs
    bad = pg_url.replace(f"port={PG.port}", f"port={H._free_port()}")
    code = cli.main([str(skulls[0]), "--photos", str(d / "photos"), "--db", bad, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("digibot screen: --db postgresql://") and err.count("\n") == 1
