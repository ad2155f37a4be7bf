"""A case made from the browser: `digibot app DIR` on a folder with no case.json shows a form; the photograph,
the skull mesh and optional landmark files are uploaded into `DIR/.uploads/`, then `cases.new.make_case` (what
`digibot case new` runs) writes the case into DIR and the workstation opens it.

Uploads are checked as they arrive: a plain file name with the suffix of its role, a size limit per role, and
for the photograph the pixel budget (digibot/imageio.py) read from its header before it is kept.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from workstation.guard import MAX_IMPORT_BYTES, Refused, import_name

UPLOADS = ".uploads"
MESH_SUFFIXES = (".ply", ".stl", ".obj")
# role -> (suffixes, most bytes): a 200 Mpx photograph as PNG is ~600 MB; a skull scan a few hundred MB at most
ROLES = {"photo": ((".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"), 600 << 20),
         "skull": (MESH_SUFFIXES, 500 << 20),
         "face_landmarks": (None, MAX_IMPORT_BYTES), "skull_landmarks": (None, MAX_IMPORT_BYTES)}


def limit(role: str) -> int:
    """The most bytes an upload of this role may have; Refused (400) for an unknown role."""
    if role not in ROLES:
        raise Refused(400, f"role '{role}': give one of {', '.join(ROLES)}")
    return ROLES[role][1]


class NewCase:
    """The uploads waiting to become a case in `root`."""

    def __init__(self, root: str | Path):
        self.root = Path(root).resolve()
        self.staged: dict[str, Path] = {}

    def stage(self, role: str, name: str, data: bytes) -> None:
        """Keep one uploaded file (replacing an earlier one of the same role); Refused for a bad name or photo."""
        from digibot.atomic import write_atomic
        from digibot.imageio import check_budget, image_size

        limit(role)
        suffixes = ROLES[role][0]
        if suffixes is None:
            name = import_name(name)
        elif not name or "/" in name or "\\" in name or name.startswith(".") or not name.lower().endswith(suffixes):
            raise Refused(400, f"{role} '{name[:120]}': give a plain file name ending in {', '.join(suffixes)}")
        target = self.root / UPLOADS / role / name
        if role in self.staged:
            self.staged.pop(role).unlink(missing_ok=True)
        write_atomic(target, data)
        if role == "photo":
            try:
                check_budget(name, image_size(target))
            except ValueError as e:
                target.unlink()
                raise Refused(400, str(e).splitlines()[0]) from None
        self.staged[role] = target

    def state(self) -> dict:
        """What the form shows: which roles have a file."""
        return {"new_case": True, "folder": self.root.name, "staged": {r: p.name for r, p in self.staged.items()}}

    def create(self):
        """make_case from the uploads (ValueError in one line for bad input), then the Session on the new case."""
        from cases.new import make_case
        from workstation.session import Session

        missing = [r for r in ("photo", "skull") if r not in self.staged]
        if missing:
            raise Refused(400, f"upload the {' and the '.join(missing)} first")
        s = self.staged
        make_case(s["photo"], s["skull"], self.root, s.get("face_landmarks"), s.get("skull_landmarks"))
        shutil.rmtree(self.root / UPLOADS, ignore_errors=True)
        return Session(self.root)
