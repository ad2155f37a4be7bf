"""The shipped calibration (config/match_calibration.json): loads, says where it came from, bounds its LRs."""
import numpy as np

from matching.calibration import DEFAULT_PATH, CalibrationModel
from matching.scores import SCORES


def test_shipped_calibration_has_provenance_and_bounded_lrs():
    cal = CalibrationModel.load(DEFAULT_PATH)
    p = cal.provenance
    assert p is not None and p.command.startswith("bench/match.py")
    assert "--calibration-only" in p.command or "--write-calibration" in p.command  # the one regenerating command
    assert p.model == "map"  # fitted on the default model's scores, which compare_pair and digibot fit use
    assert p.n_matches > 0 and p.n_mismatches > p.n_matches and p.n_skulls >= 3
    assert set(cal.features) <= set(SCORES) and len(cal.bootstrap) >= 50
    lo, hi = cal.elub_log10
    assert lo < 0 < hi
    extreme = np.array([np.asarray(cal.mean) + s * 50 * np.asarray(cal.scale) for s in (-1, 1)])
    out = cal.llr(extreme)
    assert np.all(np.isfinite(out)) and np.all((out >= lo) & (out <= hi))
    # higher scores (each oriented so) must not lower the LR overall: the fused slope sum is positive
    assert float(np.sum(cal.slopes)) > 0
