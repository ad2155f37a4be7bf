"""The docs name files and modules that exist: a moved or renamed module leaves no stale reference behind.

Checked in README.md, docs/*.md, config/*.md and data/README.md: every path into a repository folder
ending in .py/.json/.md, and every `package.module` of a product package. The `layers` block of
docs/architecture.md holds patterns (rooms may be placed before they exist) and is not read.
"""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("digibot", "instrument", "sim", "processing", "fitting", "cases", "render", "synth", "matching",
           "screening")
FOLDERS = PRODUCT + ("tools", "bench", "tests", "config", "docs", "data")
PATH = re.compile(r"(?<![\w./-])((?:%s)/[A-Za-z0-9_./-]*\.(?:py|json|md))\b" % "|".join(FOLDERS))
MODULE = re.compile(r"(?<![\w./-])(%s)\.([a-z_]+)" % "|".join(PRODUCT))


def _module_exists(root: Path, package: str, name: str) -> bool:
    init = root / package / "__init__.py"
    defined = init.is_file() and re.search(rf"^(def |class )?{name}\b", init.read_text(), flags=re.M)
    return (root / package / f"{name}.py").is_file() or (root / package / name).is_dir() or bool(defined)


def stale_references(root: Path) -> list[str]:
    """One line per reference in the docs under `root` to a path or module that does not exist."""
    docs = [root / "README.md", *sorted((root / "docs").glob("*.md")), *sorted((root / "config").glob("*.md")),
            root / "data" / "README.md"]
    out = []
    for doc in (d for d in docs if d.is_file()):
        text = re.sub(r"```layers\n.*?```", "", doc.read_text(), flags=re.S)
        for i, line in enumerate(text.splitlines(), 1):
            out += [f"{doc.relative_to(root)}:{i}: {m.group(1)}" for m in PATH.finditer(line)
                    if not (root / m.group(1)).exists()]
            out += [f"{doc.relative_to(root)}:{i}: {m.group(0)}" for m in MODULE.finditer(line)
                    if m.group(2) not in ("py", "md", "json") and not _module_exists(root, *m.groups())]
    return out


def test_the_docs_name_only_files_and_modules_that_exist():
    bad = stale_references(ROOT)
    assert not bad, "stale references in the docs:\n" + "\n".join(bad)


def test_a_moved_module_is_caught(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "render").mkdir()
    (tmp_path / "render" / "gl.py").write_text("")
    (tmp_path / "README.md").write_text("`render/synth.py`, render.synth.grow_skin; render/gl.py, render.gl.\n")
    assert stale_references(tmp_path) == ["README.md:1: render/synth.py", "README.md:1: render.synth"]
