"""`digibot render CASE.json FIT.json --out DIR`: overlay and outline PNGs, fade and sweep GIFs, a contact
sheet and the case report (report.html), all from one rendering of the skull through the fitted camera.

Exit status: 0 written; 2 bad input (a file named in the message; an output that would overwrite an input or
a file this command did not write into DIR); 1 a run that failed on valid input."""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from digibot import errors
from digibot.outputs import OutputFolder, case_files
from digibot.schemas import Case, FitResult

# every file render_case writes into its folder (digibot/outputs.py: an output folder's manifest)
RENDER_FILES = ("overlay.png", "outline.png", "uncertainty.png", "fade.gif", "sweep_horizontal.gif",
                "sweep_vertical.gif", "contact_sheet.png", "report.html")


@dataclass
class Rendered:
    """What render_case wrote (name -> path), its timings (s) and, for synthetic cases, the errors against the truth."""
    files: dict[str, Path]
    timings_s: dict[str, float]
    truth_errors: dict[str, float] | None
    render_s: float
    extra: dict = field(default_factory=dict)


def render_case(
    case: Case,
    fit: FitResult,
    out_dir: str | Path,
    case_path: Path | None = None,
    fit_path: Path | None = None,
    alpha: float = 0.5,
    mesh=None,
    timings_s: dict[str, float] | None = None,
    assumed_depths_mm: dict[str, float] | None = None,
    base=None,
    iec_px: float | None = None,
) -> Rendered:
    """Write the superimposition's images and the report into `out_dir` (RENDER_FILES; refused, before
    anything is written, where one would overwrite an input or a file render did not write there).
    `timings_s`: earlier steps' times (the demo's) to list in the report before this one's."""
    from render import report, views
    from render.overlay import Superimposition
    from digibot.imageio import write_image as write_png

    out = Path(out_dir)
    refs = [r.resolve(base) for r in (case.skull, case.photo.original, case.photo.enhanced) if r is not None]
    folder = OutputFolder(out, "render")
    folder.check_root()
    times = dict(timings_s or {})
    t0 = time.perf_counter()
    sup = Superimposition(case, fit, mesh=mesh, base=base)  # the inputs checked first, so their errors come first
    folder.claim(RENDER_FILES, [case_path, fit_path, *refs, *case_files(case, case_path)])
    folder.begin()
    times["render skull through the fitted camera"] = sup.render_s
    t1 = time.perf_counter()
    overlay = sup.overlay(alpha)
    outline = sup.outline()
    files = {"overlay": write_png(out / "overlay.png", overlay), "outline": write_png(out / "outline.png", outline)}
    times["overlay and outline"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    unc_img, band_note = sup.uncertainty(alpha)
    files["uncertainty"] = write_png(out / "uncertainty.png", unc_img)
    times["uncertainty band and ellipses"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    files["fade"] = views.write_gif(views.fade_frames(sup.photo, sup.skull), out / "fade.gif")
    for axis in ("horizontal", "vertical"):
        frames = views.sweep_frames(sup.photo, sup.skull, axis)
        files[f"sweep_{axis}"] = views.write_gif(frames, out / f"sweep_{axis}.gif")
    sheet = views.standard_sheet(sup.photo, sup.skull)
    files["contact_sheet"] = write_png(out / "contact_sheet.png", sheet)
    times["fade and sweep views"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    check = chain_check(case, base)
    if check is not None:
        times["replay the enhancement chain"] = time.perf_counter() - t1
    truth = report.overlay_error(case, fit, sup.mesh.vertices, iec_px)
    render_s = time.perf_counter() - t0
    times["render total"] = render_s
    figs = [
        report.Figure(f"Overlay: photograph at opacity {alpha:.2f} over the skull", files["overlay"].read_bytes(),
                      caption="green circles: facial landmarks; magenta crosses: cranial landmarks projected through "
                      "the fitted camera (tissue offsets included); yellow: residual vectors", css_id="overlay"),
        report.Figure("Outline: skull silhouette (red) and edges (yellow) over the photograph",
                      report.png_bytes(views.downscale(outline, 1600)), css_id="outline"),
        report.Figure("Uncertainty: 95 % band about the skull's outline, 95 % ellipse per landmark",
                      report.png_bytes(views.downscale(unc_img, 1600)), css_id="uncertainty",
                      caption=band_note or "cyan: where the skull's outline lies under the camera posterior "
                      "(95 %); orange: where each cranial landmark, with its tissue, projects (95 %)"),
        report.Figure("Contact sheet: fade and sweeps", files["contact_sheet"].read_bytes(), css_id="sheet"),
        report.Figure("Fade face → skull → face", files["fade"].read_bytes(), "image/gif", css_id="fade"),
        report.Figure("Horizontal sweep", files["sweep_horizontal"].read_bytes(), "image/gif", css_id="sweep-h"),
        report.Figure("Vertical sweep", files["sweep_vertical"].read_bytes(), "image/gif", css_id="sweep-v"),
    ]
    inp = report.ReportInputs(case, fit, case_path, fit_path, figs, dict(files), times, truth, assumed_depths_mm,
                              chain_check=check)
    files["report"] = report.write_report(inp, out / "report.html")
    folder.record(files.values())
    return Rendered(files, times, truth, render_s)


def chain_check(case: Case, base) -> str | None:
    """Replay the case's enhancement chain on the original and compare it with the enhanced file: what the
    report may say about it (None: no chain to check)."""
    from digibot.imageio import read_image
    from processing import enhance as E

    photo = case.photo
    if not photo.chain:
        return None
    if photo.enhanced is None:
        return "NOT CHECKED: the case records a chain but no enhanced file"
    try:
        photo.original.verify(base)
        original = read_image(photo.original.resolve(base))
        enhanced = read_image(photo.enhanced.resolve(base))
    except (ValueError, OSError) as e:
        return f"NOT CHECKED: {e}"
    got = E.replay(original, photo.chain)
    if got.shape == enhanced.shape and bool((got == enhanced).all()):
        return "it reproduces the enhanced file pixel for pixel"
    return "DOES NOT reproduce the enhanced file: the enhanced photograph is not what the recorded chain gives"


def main(argv: list[str] | None = None) -> int:
    """`digibot render`: exit 0 written, 2 bad input, 1 a run that failed on valid input."""
    ap = argparse.ArgumentParser(prog="digibot render", description=__doc__)
    ap.add_argument("case", help="case JSON (digibot.schemas.Case)")
    ap.add_argument("fit", help="fit result JSON (digibot.schemas.FitResult)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--alpha", type=float, default=0.5,
                    help="photograph opacity in the overlay, 0 (skull) .. 1 (photo) [0.5]")
    args = ap.parse_args(argv)
    if not 0.0 <= args.alpha <= 1.0:
        ap.error(f"--alpha {args.alpha}: must lie in [0, 1]")
    from digibot.paths import case_dir
    from fitting.digest import mismatch

    try:
        case = Case.load(args.case)
        fit = FitResult.load(args.fit)
        if (fit.camera.width_px, fit.camera.height_px) != (case.photo.width_px, case.photo.height_px):
            raise ValueError(
                f"{args.fit}: the fitted camera is {fit.camera.width_px}×{fit.camera.height_px} px but the "
                f"case's photograph is {case.photo.width_px}×{case.photo.height_px} px"
            )
        changed = mismatch(case, fit, case_dir(args.case))
        if changed:  # a fit of other inputs: its residual table would contradict the case's landmarks
            print(f"digibot render: {args.fit}: {changed}", file=sys.stderr)
            return 2
        res = render_case(case, fit, args.out, Path(args.case), Path(args.fit), args.alpha, base=case_dir(args.case))
    except (ValueError, OSError, RuntimeError) as e:
        return errors.report("digibot render", e)
    summary = {k: str(v) for k, v in res.files.items()}
    summary["render_s"] = round(res.render_s, 2)
    if res.truth_errors:
        summary.update({k: round(v, 3) for k, v in res.truth_errors.items()})
    print(json.dumps(summary))
    return 0
