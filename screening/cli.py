"""`digibot screen`: skulls against a photo set on Dask, results in a database (docs/screening.md).

    digibot screen import PHOTO_DIR --db URL              check each photo record once, into `photos`
    digibot screen SKULL... (--photos DIR | --db URL) --out DIR [--db URL] [--workers N | --scheduler ADDR]
    digibot screen report --db URL --out DIR [--top K]    rankings again, K candidates drawn

Exit status: 0 done (failed comparisons are recorded and counted, not fatal); 1 the run failed on
valid input (the cluster could not run it); 2 bad input (a skull, the photo folder, the database URL;
the message names the file and field). Stored results are never lost: a rerun continues.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import sqlalchemy as sa

PROG = "digibot screen"


def _common(ap):
    ap.add_argument("--fit", dest="fit_mode", choices=["map", "previous"], default="map",
                    help="the comparison's fit, as digibot compare --model: map (default: the tissue MAP fit of "
                         "digibot fit) or previous (the fit before it, two-pass, needs --calibration none)")
    ap.add_argument("--calibration", default=None,
                    help="calibration JSON (default: config/match_calibration.json when present; "
                    "'none': no LR, ranked by the residual, which is no better than chance)")


def _import(argv) -> int:
    from screening import db, photos

    ap = argparse.ArgumentParser(prog=f"{PROG} import", description="Check each photo record once, into the db.")
    ap.add_argument("photo_dir", metavar="PHOTO_DIR", help="folder of photo records or case files (*.json)")
    ap.add_argument("--db", required=True, help="sqlite:///FILE (or a path) or postgresql://USER@HOST:PORT/DB")
    a = ap.parse_args(argv)
    try:
        rows = photos.read_photo_dir(a.photo_dir)
        eng = db.open_db(a.db)
    except ValueError as e:
        print(f"{PROG} import: {e}", file=sys.stderr)
        return 2
    new = db.insert_rows(eng, db.PHOTOS, rows)
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"{len(rows)} photo records: {len(rows) - len(bad)} ok, {len(bad)} failed; {new} new in the database")
    for r in bad[:10]:
        print(f"  failed: {r['error']}")
    return 0


def _db_photos(eng) -> list[dict]:
    from screening import db

    with eng.connect() as c:
        return [dict(r._mapping) for r in c.execute(sa.select(db.PHOTOS).order_by(db.PHOTOS.c.source))]


def _report(argv) -> int:
    from screening import db
    from screening.engine import default_model
    from screening.report import write_reports

    ap = argparse.ArgumentParser(prog=f"{PROG} report", description="Rankings and summaries from a screen's db.")
    ap.add_argument("--db", required=True, help="the screen's database URL")
    ap.add_argument("--out", required=True, help="output folder (one sub-folder per skull)")
    ap.add_argument("--top", type=int, default=5, help="candidates drawn with their fit per skull (default 5)")
    _common(ap)
    a = ap.parse_args(argv)
    if a.top < 0:
        print(f"{PROG} report: --top {a.top}: must be >= 0", file=sys.stderr)
        return 2
    try:
        eng = db.open_db(a.db)
        model = default_model(a.calibration, a.fit_mode)
    except (ValueError, FileNotFoundError) as e:
        print(f"{PROG} report: {e}", file=sys.stderr)
        return 2
    dirs = write_reports(eng, a.out, model, top=a.top)
    if not dirs:
        print(f"{PROG} report: {a.db}: no comparisons stored under this model and calibration", file=sys.stderr)
        return 2
    for d in dirs:
        print(f"{d}/summary.html")
    return 0


def _screen(argv) -> int:
    from screening import db, photos
    from screening.engine import default_model
    from screening.keys import skull_key
    from screening.rank import NO_LR
    from screening.report import write_reports
    from screening.run import screen

    ap = argparse.ArgumentParser(prog=PROG, description="Compare skulls with a photo set; results in a database.",
                                 epilog="also: `digibot screen import PHOTO_DIR --db URL` and `digibot screen report "
                                        "--db URL --out DIR --top K` (docs/screening.md)")
    ap.add_argument("skulls", nargs="+", metavar="SKULL", help="case files (skull half) or skull record files")
    ap.add_argument("--photos", default=None, help="folder of photo records (else the db's photos table)")
    ap.add_argument("--db", default=None, help="results database (default: sqlite:///OUT/screen.sqlite)")
    ap.add_argument("--out", required=True, help="output folder: one sub-folder per skull")
    ap.add_argument("--workers", type=int, default=None,
                    help="LocalCluster workers (default: one per core; 0: in this process, no Dask)")
    ap.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of a running Dask scheduler")
    ap.add_argument("--batch", type=int, default=200, help="comparisons per task (default 200)")
    ap.add_argument("--top", type=int, default=5, help="candidates per skull with a full fit, drawn (default 5)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    _common(ap)
    a = ap.parse_args(argv)

    def bad(msg):
        print(f"{PROG}: {msg}", file=sys.stderr)
        return 2

    if a.batch < 1 or a.top < 0 or (a.workers is not None and a.workers < 0):
        return bad("--batch must be >= 1, --top and --workers >= 0")
    if a.scheduler is not None and not re.fullmatch(r"[a-z]+://[^\s:/]+:\d+", a.scheduler):
        return bad(f"--scheduler {a.scheduler}: expected tcp://HOST:PORT (what `dask scheduler` prints)")
    if a.photos is None and a.db is None:
        return bad("give the photo set: --photos DIR, or --db URL of a database filled by `screen import`")
    try:
        _refuse_inputs(a)
        eng = db.open_db(a.db or _default_db(a.out))
        model = default_model(a.calibration, a.fit_mode)
        rows = photos.read_photo_dir(a.photos) if a.photos else _db_photos(eng)
        if not rows:
            raise ValueError(f"--db {a.db}: its photos table is empty (fill it with `digibot screen import`)")
    except (ValueError, FileNotFoundError) as e:
        return bad(e)
    skulls, skull_errors = [], []
    for p in a.skulls:
        try:
            skulls.append((photos.read_skull(p), str(p)))
        except ValueError as e:
            skull_errors.append(str(e))
            print(f"{PROG}: skull skipped: {e}", file=sys.stderr)
    if not skulls:
        return bad("no skull could be read")
    try:
        s = screen(eng, skulls, rows, model, workers=a.workers, scheduler=a.scheduler, batch_size=a.batch,
                   progress=not a.no_progress)
    except (RuntimeError, OSError, TimeoutError) as e:
        print(f"{PROG}: the run failed: {e} (what was stored is kept: rerun to continue)", file=sys.stderr)
        return 1
    dirs = write_reports(eng, a.out, model, [skull_key(k) for k, _ in skulls], top=a.top)
    print(s.line())
    if skull_errors:
        print(f"{len(skull_errors)} skull(s) skipped (bad input): " + "; ".join(skull_errors))
    for e in s.errors:
        print(f"  failed: {e}")
    if model.calibration is None:
        print(f"note: ranking is {NO_LR}")
    for d in dirs:
        print(f"{d}/summary.html")
    return 2 if skull_errors else 0


def _refuse_inputs(a) -> None:
    """Before any work: --out is a folder that is not the photo folder, and neither it nor a SQLite --db is
    one of the inputs (a skull, a file a skull case references, a photo record, the calibration)."""
    from digibot import outputs

    out = Path(a.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {a.out}: is a file; give a folder (one sub-folder per skull is written there)")
    if a.photos and out.exists() and out.resolve() == Path(a.photos).resolve():
        raise ValueError(f"--out {a.out}: is the photo folder; give another folder")
    read = [*a.skulls, a.photos, a.calibration if a.calibration != "none" else None]
    for p in a.skulls:
        try:
            from digibot.schemas import Case

            read += outputs.case_files(Case.load(p), p)
        except (ValueError, OSError):
            pass  # not a case (a skull record), or a bad one: read_skull names what is wrong
    sqlite = a.db[len("sqlite:///"):] if a.db and a.db.startswith("sqlite:///") else (
        a.db if a.db and "://" not in a.db else None)
    outputs.refuse_inputs({"--out": out / "screen.sqlite" if a.db is None else None, "--db": sqlite}, read)


def _default_db(out: str) -> str:
    Path(out).mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{Path(out) / 'screen.sqlite'}"


def main(argv: list[str] | None = None) -> int:
    """Dispatch `import`, `report` or a screen; see the module docstring for the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "import":
        return _import(argv[1:])
    if argv and argv[0] == "report":
        return _report(argv[1:])
    return _screen(argv)
