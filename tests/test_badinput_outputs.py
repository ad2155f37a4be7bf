"""No command overwrites an input: the property over every command and every output option.

The commands come from the CLI's own table (digibot.cli.COMMANDS) and each command's options from its own
parser (captured as the command's main() builds it), so a new command, or a new output option of an old
one, is covered without editing this test. Output options are those whose flag starts with `--out`
(digibot/outputs.py). Each invocation is run in process with every output option pointed at each of its
inputs (a file named on the command line, every file inside a folder named on it, every file a case named
on it references), as the path itself, through a symlink and through a hard link: exit 2, and every input
keeps its bytes and mtime.
"""
from __future__ import annotations

import argparse
import importlib
import os
import shutil
from pathlib import Path

import pytest

from digibot import paths
from digibot.cli import COMMANDS
from digibot.outputs import OUTPUT_FLAG_PREFIX
from test_badinput_common import Snapshot, cli, write_case_folder

W, H = 120, 160


class _Parser(BaseException):
    """Carries the parser out of a command's main() before it parses anything."""

    def __init__(self, parser):
        super().__init__()
        self.parser = parser


def command_parser(name: str, monkeypatch) -> argparse.ArgumentParser:
    """The parser `digibot NAME` builds, taken from its main() at the moment it would parse."""
    def grab(self, *a, **k):
        raise _Parser(self)

    module = importlib.import_module(COMMANDS[name][0])
    with monkeypatch.context() as m:
        m.setattr(argparse.ArgumentParser, "parse_args", grab)
        m.setattr(argparse.ArgumentParser, "parse_known_args", grab)
        try:
            module.main([])
        except _Parser as got:
            return got.parser
    raise AssertionError(f"digibot {name}: main() built no argparse parser")


def subcommands(name: str, monkeypatch) -> list[tuple[list[str], argparse.ArgumentParser]]:
    """The command's parsers with the words that reach them: `digibot case new` is (["new"], its parser)."""
    parser = command_parser(name, monkeypatch)
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [([], parser)]
    return [([word], p) for word, p in subs[0].choices.items()]


def output_options(parser) -> list[str]:
    return [s for a in parser._actions for s in a.option_strings if s.startswith(OUTPUT_FLAG_PREFIX)]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """One valid file or folder of each kind a command reads, by the parser's `dest` that takes it."""
    from test_badinput_cli import scan_folder

    d = write_case_folder(tmp_path_factory.mktemp("inputs"), W, H, seed=11, enhanced=True)
    scan = scan_folder(d / "scan")
    shutil.copyfile(paths.CONFIG / "scan-default.json", d / "scan-config.json")
    shutil.copyfile(paths.CONFIG / "demo.json", d / "demo-config.json")
    shutil.copyfile(Path(__file__).parent / "data" / "head-bielefeld-landmarks.json", d / "head.json")
    shutil.copyfile(paths.DATA / "landmarks" / "skull-oded.json", d / "skull-landmarks.json")
    (d / "face.csv").write_text("name,u,v\nsubnasale,60,80\n")
    by_dest = {"case": d / "case.json", "fit": d / "fit.json", "image": d / "photo.png", "replay": d / "case.json",
               "scandir": scan, "folder": scan, "resume": scan, "head_landmarks": d / "head.json",
               "photo": d / "photo.png", "skull": d / "skull.ply", "face_landmarks": d / "face.csv",
               "skull_landmarks": d / "skull-landmarks.json",
               "skull_case": d / "case.json", "photos": d / "case.json", "skulls": d / "case.json"}
    config = {"scan": d / "scan-config.json", "demo": d / "demo-config.json"}
    return d, by_dest, config


def _value(command: str, dest: str, by_dest, config):
    if dest == "config":
        return config.get(command)
    return by_dest.get(dest)


def invocations(command: str, parser, by_dest, config) -> list[list]:
    """The command with its positional inputs, alone and with each optional input option in turn."""
    base = []
    for a in parser._actions:
        if not a.option_strings and a.dest != "help":
            v = _value(command, a.dest, by_dest, config)
            assert v is not None, f"digibot {command}: no fixture for the input '{a.dest}': add one to `inputs`"
            base.append(v)
    for a in parser._actions:  # required options are part of every invocation
        if a.option_strings and a.required and not any(s.startswith(OUTPUT_FLAG_PREFIX) for s in a.option_strings):
            v = _value(command, a.dest, by_dest, config)
            assert v is not None, f"digibot {command}: no fixture for the input '{a.dest}': add one to `inputs`"
            base += [a.option_strings[-1], v]
    runs = [base]
    for a in parser._actions:
        if a.option_strings and not a.required and not any(s.startswith(OUTPUT_FLAG_PREFIX) for s in a.option_strings):
            v = _value(command, a.dest, by_dest, config)
            if v is not None:
                runs.append(base + [a.option_strings[-1], v])
    return runs


def targets(argv: list) -> list[Path]:
    """Every input of an invocation: its files, the files inside its folders, the files its cases reference."""
    from digibot.schemas import Case

    out = []
    for v in argv:
        if not isinstance(v, Path):
            continue
        if v.is_dir():
            out += sorted(p for p in v.rglob("*") if p.is_file())
            continue
        out.append(v)
        if v.suffix == ".json" and '"case_id"' in v.read_text() and '"skull"' in v.read_text():
            c = Case.load(v)
            out += [r.resolve(v.parent) for r in (c.skull, c.photo.original, c.photo.enhanced) if r is not None]
    return list(dict.fromkeys(out))


def _spellings(target: Path, scratch: Path) -> dict[str, Path]:
    scratch.mkdir(parents=True, exist_ok=True)
    sym, hard = scratch / f"sym-{target.name}", scratch / f"hard-{target.name}"
    for p in (sym, hard):
        if p.exists() or p.is_symlink():
            p.unlink()
    os.symlink(target, sym)
    os.link(target, hard)
    return {"path": target, "symlink": sym, "hard link": hard}


def test_every_command_has_been_found(monkeypatch):
    """The discovery itself: every command's parser is reached, and those that write have output options."""
    found = {" ".join([n, *words]): output_options(p) for n in COMMANDS for words, p in subcommands(n, monkeypatch)}
    writers = {n for n, opts in found.items() if opts}
    expected = {"fit", "enhance", "render", "export", "mesh", "scan", "synth", "demo", "case new", "case export"}
    assert expected <= writers, found


@pytest.mark.parametrize("command", list(COMMANDS))
def test_no_output_option_overwrites_an_input(command, inputs, tmp_path, capsys, monkeypatch):
    d, by_dest, config = inputs
    parsers = [(words, p, output_options(p)) for words, p in subcommands(command, monkeypatch)]
    if not any(opts for _, _, opts in parsers):
        pytest.skip(f"digibot {command} has no output option")
    watched = [d]
    ran = 0
    for words, parser, opts in parsers:
        ran += _each_invocation(command, words, parser, opts, by_dest, config, watched, tmp_path, capsys)
    assert ran, f"digibot {command}: no input to point the output at"


def _each_invocation(command, words, parser, opts, by_dest, config, watched, tmp_path, capsys) -> int:
    ran = 0
    for argv in invocations(command, parser, by_dest, config):
        for target in targets(argv):
            for how, spelled in _spellings(target, tmp_path / "links").items():
                for opt in opts:
                    snap = Snapshot(*watched)
                    rc, _, err = cli(capsys, command, *words, *argv, opt, spelled)
                    assert rc == 2, f"digibot {command} {argv} {opt} {spelled} ({how} of {target}): exit {rc}, {err}"
                    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
                    snap.assert_unchanged()
                    ran += 1
    return ran
