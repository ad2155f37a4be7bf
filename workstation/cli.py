"""`digibot app CASE_DIR [--host H] [--port P]`: the examiner's workstation in a browser (README).

Local only by default (127.0.0.1, no token); with --host the server is reachable from elsewhere and a
random access token is required (printed with the URL). Exit 2 for a folder that is not a valid case,
1 for a server that cannot start (the port taken).
"""
from __future__ import annotations

import argparse
import os
import sys


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="digibot app", description="open a case folder in the browser workstation")
    p.add_argument("case_dir", help="a case folder (made by `digibot case new`)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; any other needs the token)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0: any free port)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run `digibot app`; returns the exit status (serves until interrupted)."""
    a = _parser().parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")  # the report renders offscreen
    from digibot.errors import exit_code
    from workstation import guard
    from workstation.server import serve
    from workstation.session import Session

    try:
        session = Session(a.case_dir)
    except (ValueError, KeyError, OSError) as e:
        print(f"digibot app: {e}", file=sys.stderr)
        return exit_code(e)
    token = guard.new_token(a.host)
    try:
        httpd = serve(session, a.host, a.port, token)
    except OSError as e:
        print(f"digibot app: cannot listen on {a.host}:{a.port}: {e.strerror or e} (give another --port)",
              file=sys.stderr)
        return 1
    host = a.host if ":" not in a.host else f"[{a.host}]"
    url = f"http://{host}:{httpd.server_address[1]}/" + (f"?token={token}" if token else "")
    print(f"digibot app: case {session.case.case_id} ({session.root})", flush=True)
    print(f"  open {url}", flush=True)
    if token:
        print("  (the token is needed: the server listens beyond this machine)", flush=True)
    try:
        httpd.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        httpd.server_close()
    return 0
