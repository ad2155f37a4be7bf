"""The `digibot` command: a thin dispatcher. Each subcommand lives beside the library it shells over
(`<package>/cli.py`, a `main(argv) -> int`), so `digibot fit --help` is that module's own parser."""
from __future__ import annotations

import importlib
import sys

# name: (module, one-line help)
COMMANDS = {
    "sim": ("sim.cli", "start the Digibot simulator on a pty (or socket) and print the port"),
    "scan": ("instrument.cli", "scan a skull (simulator by default) into a scan folder; --resume DIR"),
    "export": ("instrument.export_cli", "export a scan folder's points as PLY"),
    "mesh": ("processing.mesh_cli", "scan folder -> triangle mesh (PLY/STL/OBJ), optional reduction"),
    "enhance": ("processing.enhance_cli", "enhance a photograph and record the chain in the case"),
    "case": ("cases.cli", "make a case folder: case new --photo P --skull M [--face-landmarks F] --out DIR"),
    "fit": ("fitting.cli", "fit the skull to the face: CASE.json --out FIT.json"),
    "compare": ("matching.cli", "score one skull against candidate photographs: SKULL_CASE PHOTO_CASE..."),
    "screen": ("screening.cli", "screen skulls against a photo set on Dask into a database: SKULL... --photos DIR"),
    "synth": ("synth.cli", "render a synthetic photograph with known truth into a case"),
    "render": ("render.cli", "render the superimposition: CASE.json FIT.json --out DIR"),
    "app": ("workstation.cli", "the examiner's workstation in a browser: app CASE_DIR [--host H --port P]"),
    "demo": ("digibot.demo", "the whole pipeline on the embedded skull: scan, mesh, photo, fit, render, report"),
}

# modules of an optional dependency group (pyproject.toml [project.optional-dependencies]) -> the group
EXTRA_OF = {"pyrender": "render", "OpenGL": "render", "imageio": "render", "mcubes": "render"}


def usage() -> str:
    """The command list `digibot --help` prints."""
    width = max(map(len, COMMANDS))
    lines = ["usage: digibot COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "digibot COMMAND --help for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run `digibot COMMAND ARGS...`: the command's own exit code; 2 for an unknown command."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] in ("-V", "--version"):
        from digibot import __version__

        print(f"digibot {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"digibot: unknown command '{name}'\n\n{usage()}", file=sys.stderr)
        return 2
    import sim

    sim.register()  # sim:// port URLs for every command (the driver never imports the simulator)
    try:
        module = importlib.import_module(COMMANDS[name][0])
        return int(module.main(rest) or 0)
    except ModuleNotFoundError as e:
        extra = EXTRA_OF.get((e.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"digibot {name}: needs the '{extra}' extra ({e.name} is not installed): "
              f"pip install 'digibot[{extra}]' (./run installs it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
