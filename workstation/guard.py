"""What a request may touch: the access token, the Host header, paths inside the case folder, sizes.

Local by default (127.0.0.1): no token, but the Host header must name this server, so a web page elsewhere
cannot reach it by rebinding a DNS name to 127.0.0.1. With `--host` a random token is required (printed at
start, as Jupyter does): `?token=` once, then a cookie that only this origin's requests carry.
"""
from __future__ import annotations

import hmac
import secrets
from pathlib import Path
from urllib.parse import unquote

COOKIE = "digibot_token"
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
MAX_IMPORT_BYTES = 2 << 20  # a landmark file is a few kB (478 MediaPipe rows: 11 kB); more is not one
MAX_JSON_BYTES = 1 << 20

# no inline script or style anywhere: scripts, styles, images and requests only from this origin
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
       "worker-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
# the report (render/report.py) is one self-contained file: its own <style>, data: images, and no script at all
REPORT_CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:; base-uri 'none'; frame-ancestors 'none'"


class Refused(Exception):
    """A request outside what the app allows; `status` is the HTTP status to answer."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def new_token(host: str) -> str | None:
    """A fresh access token when the server listens beyond the loopback, else None (no token)."""
    return None if host in LOCAL_HOSTS else secrets.token_urlsafe(24)


def check_token(token: str | None, query_token: str | None, cookie_token: str | None) -> bool:
    """True when no token is needed or one of the given ones is right (constant-time compare)."""
    if token is None:
        return True
    return any(t is not None and hmac.compare_digest(t.encode(), token.encode()) for t in (query_token, cookie_token))


def check_host(host_header: str | None, port: int, bound: str) -> None:
    """Refuse a Host header that does not name this server (DNS rebinding), when bound to the loopback."""
    if bound not in LOCAL_HOSTS:
        return  # the token guards a server reachable by other names
    allowed = {f"{h}:{port}" for h in ("127.0.0.1", "localhost", "[::1]")}
    if (host_header or "").lower() not in allowed:
        raise Refused(403, f"Host '{host_header}' is not this server; open http://127.0.0.1:{port}/")


def inside(root: Path, rel: str) -> Path:
    """The file `rel` (URL-encoded, '/'-separated) inside the case folder `root`; Refused (403) for anything
    that leaves it: '..', an absolute path, a NUL, a backslash, or a symlink (anywhere on the way) out."""
    rel = unquote(rel)
    parts = rel.split("/")
    if not rel or "\0" in rel or "\\" in rel or rel.startswith("/") or any(p in ("..", ".") for p in parts):
        raise Refused(403, f"'{rel}': not a path inside the case folder")
    if any(p.startswith(".") for p in parts):
        raise Refused(403, f"'{rel}': hidden files are not served")
    target = (root / rel).resolve()
    if not target.is_relative_to(root.resolve()):
        raise Refused(403, f"'{rel}': leads outside the case folder")
    if not target.is_file():
        raise Refused(404, f"'{rel}': no such file in the case folder")
    return target


def import_name(name: str) -> str:
    """A landmark file's name as uploaded, checked: a plain file name with a landmark file's suffix."""
    from workstation.suggest import FACE_SUFFIXES, SKULL_SUFFIXES

    if not name or "/" in name or "\\" in name or "\0" in name or name.startswith(".") or len(name) > 120:
        raise Refused(400, f"file name '{name[:120]}': give a plain file name")
    if not name.lower().endswith(FACE_SUFFIXES + SKULL_SUFFIXES):
        raise Refused(400, f"file name '{name}': a landmark file is .csv/.txt (2-D) or .mrk.json/.pp/.json (3-D)")
    return name
