"""`digibot fit CASE.json --out FIT.json [--solver NAME] [--no-tissue] [--robust LOSS] [--seed N]`.

Exit status: 0 fitted (warnings, if any, are printed and recorded in FIT.json but do not change it);
1 not converged (FIT.json still written, flagged converged: false) or no usable camera at all (nothing
written); 2 bad input (the message names the field or landmark), including an option the chosen
solver does not support (e.g. --robust huber with --solver ga).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fitting.loss import LOSSES
from fitting.solve import SOLVERS


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="digibot fit",
                                 description="Fit the skull to the face: camera, residuals, uncertainty.")
    ap.add_argument("case", help="case file (JSON, digibot.schemas.Case)")
    ap.add_argument("--out", required=True, help="fit result to write (JSON, digibot.schemas.FitResult)")
    ap.add_argument("--solver", default="exact", choices=SOLVERS, help="default: exact (P4Pf + Levenberg–Marquardt)")
    ap.add_argument("--no-tissue", action="store_true",
                    help="fit the bone landmarks as they are (no soft-tissue offsets)")
    ap.add_argument("--robust", choices=["auto", *LOSSES], default="auto",
                    help="loss: auto (default) = huber with the tissue model, least squares (none) with --no-tissue "
                         "or with a solver that has no robust loss; huber and cauchy need --solver exact")
    ap.add_argument("--seed", type=int, default=None, help="seed of the stochastic solver (ga only; default 0)")
    ap.add_argument("--face-outline", choices=["auto", "on", "off"], default="auto",
                    help="the face outline (photo.outline) as a term of the tissue fit: auto (default) = on when "
                         "the case has an outline (docs/fitting.md \"The face outline\"; not --outline: a flag "
                         "starting with --out names an output, digibot/outputs.py)")
    return ap


def _summary(res, out: str) -> str:
    iec = [r.residual_frac_iec for r in res.residuals if r.residual_frac_iec is not None]
    dist = ""
    if res.distance_mm:
        sd = f" ± {res.distance_sd_mm:.0f}" if res.distance_sd_mm else ""
        dist = f", distance {res.distance_mm:.0f}{sd} mm"
    return (f"{res.solver} ({res.loss}): rms {res.rms_px:.2f} px over {len(res.residuals)} landmarks"
            + (f" ({100 * max(iec):.1f} % of the inter-ectocanthion distance at most)" if iec else "")
            + f", f35 {res.camera.focal_35mm:.1f} mm"
            + (f" ± {res.focal_sd_pct:.0f} %" if res.focal_sd_pct is not None else "")
            + dist + f", {res.time_ms:.1f} ms -> {out}")


def _once(case: str, e: Exception) -> str:
    """The error with the case path in front, unless the message names it already (loaders do)."""
    msg = str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)
    named = case in msg or str(Path(case)) in msg  # the loaders write the path as pathlib normalizes it
    return msg if named else f"{case}: {msg}"


def _match(case, res, base_dir, mesh):
    """The match scores and LR (matching/evidence.py); a comparison that cannot run is recorded as not
    assessable with its reason, and the fit is still written."""
    from digibot.schemas import MatchEvidence
    from matching.evidence import match_evidence

    try:
        return match_evidence(case, res, base_dir, mesh=mesh)
    except ValueError as e:
        return MatchEvidence(assessable=False, reasons=[f"no comparison: {e}"])


def main(argv: list[str] | None = None) -> int:
    """Run `digibot fit`; returns the exit status (module docstring)."""
    a = _parser().parse_args(argv)

    from digibot.paths import case_dir
    from digibot.schemas import Case
    from fitting.fit_case import FitFailed, fit_case, load_mesh

    from digibot import outputs
    from digibot.evidence import check_photo

    try:
        case = Case.load(a.case)
        outputs.refuse_inputs({"--out": a.out}, [a.case, *outputs.case_files(case, a.case)])
        check_photo(case.photo, case_dir(a.case))
        mesh = load_mesh(case, case_dir(a.case))
        res = fit_case(case, solver=a.solver, use_tissue=not a.no_tissue, robust=a.robust,
                       base_dir=case_dir(a.case), seed=a.seed, mesh=mesh, outline=a.face_outline)
        res.match = _match(case, res, case_dir(a.case), mesh)
    except FitFailed as e:
        print(f"digibot fit: {_once(a.case, e)}", file=sys.stderr)
        return 1
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"digibot fit: {_once(a.case, e)}", file=sys.stderr)
        return 2
    try:
        res.save(a.out)
    except (ValueError, OSError) as e:  # --out a folder, not writable, disk full
        print(f"digibot fit: {e}", file=sys.stderr)
        return 2
    print(_summary(res, a.out))
    m = res.match
    if m is not None and m.log10_lr is not None:
        lo, hi = m.log10_lr_ci95 or (m.log10_lr, m.log10_lr)
        print(f"match: log10 LR {m.log10_lr:+.2f} [{lo:+.2f}, {hi:+.2f}]: {m.verbal_enfsi} (decision support, "
              f"not an identification)")
    elif m is not None and not m.assessable:
        print(f"match: not assessable: {'; '.join(m.reasons)}")
    for w in res.warnings:
        print(f"digibot fit: warning [{w.code}]: {w.message}", file=sys.stderr)
    if not res.converged:
        print(f"digibot fit: not converged: {res.message}", file=sys.stderr)
        return 1
    if res.message and res.message != "converged":
        print(f"note: {res.message}")
    return 0
