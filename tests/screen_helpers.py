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


def _pg_bin(name: str):
    import glob
    import shutil

    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else shutil.which(name)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Postgres:
    """A throwaway PostgreSQL server (the Debian package's initdb/pg_ctl) in a temporary folder, on a unix
    socket and a free port; as root (CI), through `runuser -u postgres` (initdb refuses root)."""

    def __init__(self):
        """Find the binaries and the user; `skip` says why it cannot run (None: it can)."""
        import os
        import pwd
        import shutil

        self.initdb, self.pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
        self.prefix: list[str] = []
        self.skip = None
        if not (self.initdb and self.pg_ctl):
            self.skip = "PostgreSQL is not installed (Debian package postgresql: ./run installs it as root)"
        elif os.geteuid() == 0:
            try:
                pwd.getpwnam("postgres")
            except KeyError:
                self.skip = "running as root and there is no 'postgres' user for initdb"
            if shutil.which("runuser") is None:
                self.skip = "running as root and runuser is missing"
            self.prefix = ["runuser", "-u", "postgres", "--"]

    def start(self) -> str:
        """Start the server; its SQLAlchemy-style URL (postgresql://…?host=SOCKET_DIR&port=N)."""
        import os
        import shutil
        import subprocess
        import tempfile

        self.dir = Path(tempfile.mkdtemp(prefix="digibot-pg-"))
        if self.prefix:
            shutil.chown(self.dir, "postgres")
        os.chmod(self.dir, 0o700)
        self.port = _free_port()
        data = self.dir / "data"
        run = dict(check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=self.dir)
        subprocess.run([*self.prefix, self.initdb, "-D", str(data), "-A", "trust", "-U", "postgres", "--no-sync",
                        "-E", "UTF8"], **run)
        opts = f"-p {self.port} -k {self.dir} -c listen_addresses='' -c fsync=off"
        subprocess.run([*self.prefix, self.pg_ctl, "-D", str(data), "-w", "-o", opts, "-l",
                        str(self.dir / "log"), "start"], **run)
        return f"postgresql://postgres@/postgres?host={self.dir}&port={self.port}"

    def stop(self) -> None:
        """Stop the server and remove its folder."""
        import shutil
        import subprocess

        subprocess.run([*self.prefix, self.pg_ctl, "-D", str(self.dir / "data"), "-m", "immediate", "stop"],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=self.dir)
        shutil.rmtree(self.dir, ignore_errors=True)
