"""Per-pair priors for the tissue fit: depth (mean, SD) and direction model from the table, one per pair.

Direction models (skull frame, docs/conventions.md: +x anterior, +y the skull's left, +z up):
    normal    the outward bone normal at the landmark (fitting.tissue.bone_normals)
    sagittal  the bone normal with its lateral (y) part removed: a midline landmark's skin point lies
              in the midsagittal plane, and a mesh's normal there tilts with its local asymmetry
    fixed     a fixed skull-frame direction (e.g. the Frankfort horizontal's forward axis, +x)
    offset    a vector bone → skin (mm): a positional relation, not a thickness
each with its angular SD (deg). Which one a pair gets, in order:
    1. a case override (Case.tissue) whose direction is not the table's: a vector → fixed (CASE_FIXED_SD_DEG),
       'normal' → the bone normal (NORMAL);
    2. the table's own direction model for the pair (config/tissue_depths.json, `direction` of each entry:
       model, vector, angle_sd_deg, offset_sd_mm, with its source);
    3. only where the table has no entry for the pair (a landmark in its 'missing', or an entry left out for
       leave-one-head-out): DEFAULTS below, each with its reason, else NORMAL.
None was set by fitting a head (docs/fitting.md, "The soft-tissue model").

A pair with the GENERIC prior (no table figure, no case override: fitting.tissue.generic_depth) says "some mm
of tissue, where unknown": its skin point is scattered isotropically, as far across its direction as along it
(the angular SD that makes the lateral SD equal the depth SD), and it is off the shared thickness factor (its
SD is ignorance of the mean, not a population's spread that co-varies with the person's thickness). Chosen
leave-one-head-out (docs/fitting.md, "Generic pairs"): better on each held-out real head than a bone-normal
cone loading the factor.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from fitting.tissue_fit import PairPriors, TissueModel


@dataclass(frozen=True)
class DirectionModel:
    """How a pair's skin point sits on its bone landmark (module docstring); lateral_sd_mm: an offset's SD
    across its own direction (mm; from the table's per-axis offset SDs), used instead of angle_sd_deg."""

    model: str  # normal | sagittal | fixed | offset
    vector: tuple[float, float, float] | None = None
    angle_sd_deg: float = 15.0
    why: str = ""
    lateral_sd_mm: float | None = None

    def __post_init__(self):
        if self.model not in ("normal", "sagittal", "fixed", "offset"):
            raise ValueError(f"direction model '{self.model}': choose normal, sagittal, fixed or offset")
        if self.model in ("fixed", "offset"):
            v = np.asarray(self.vector if self.vector is not None else (0, 0, 0), float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
                raise ValueError(f"direction model '{self.model}': vector {self.vector} must be a non-zero 3-vector")
        if not self.angle_sd_deg > 0:
            raise ValueError(f"direction angle_sd_deg {self.angle_sd_deg}: must be > 0")

    @classmethod
    def of_table(cls, d) -> "DirectionModel":
        """The model of a table entry's `direction` (fitting.tissue.Direction)."""
        lateral = None
        if d.model == "offset" and d.offset_sd_mm is not None:
            # the fit scatters an offset isotropically across its direction: the RMS of the per-axis SDs
            # projected onto the plane across it
            u = d.unit()
            C = np.diag(np.square(d.offset_sd_mm))
            P = np.eye(3) - np.outer(u, u)
            lateral = float(math.sqrt(np.trace(P @ C @ P) / 2))
        vec = None if d.vector is None else tuple(float(c) for c in d.vector)
        return cls(d.model, vec, float(d.angle_sd_deg), d.note or "the table's direction model", lateral)


MIDLINE = ("glabella", "nasion", "rhinion", "subspinale", "prosthion", "infradentale", "supramentale",
           "pogonion", "gnathion", "menton")
_MID = "midline landmark: its skin point lies in the midsagittal plane; 10 deg for the bone's local curvature"
# Used only for pairs the table has no entry for (module docstring, 3.). The table's own models win: it gives
# every pair it has a figure for a direction model with its source (config/tissue_depths.md).
DEFAULTS: dict[str, DirectionModel] = {
    **{n: DirectionModel("sagittal", None, 10.0, _MID) for n in MIDLINE},
    "anterior_nasal_spine": DirectionModel(
        "fixed", (1.0, 0.0, 0.0), 20.0,
        "subnasale lies in front of the spine along the Frankfort forward axis; the normal at a spine's tip "
        "is ill-defined (it pointed 28 deg sideways on one CT mesh); as the table's entry"),
    "zygion_l": DirectionModel("fixed", (0.0, 1.0, 0.0), 20.0,
                               "zygion and soft zygion are both the most lateral points; as the table's entry"),
    "zygion_r": DirectionModel("fixed", (0.0, -1.0, 0.0), 20.0, "as zygion_l"),
}
NORMAL = DirectionModel("normal", None, 15.0, "outward bone normal; 15 deg for the mesh's local shape")
CASE_FIXED_SD_DEG = 10.0  # a direction the case itself gives (Case.tissue): the examiner's, a narrow cone


def _same_direction(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(a @ b) >= (1 - 1e-9) * float(np.linalg.norm(a) * np.linalg.norm(b))


def direction_of(cranial: str, table_entry=None, table_pair=None) -> DirectionModel:
    """The direction model of a pair (module docstring): table_entry the TissueDepth the fit uses (the table's,
    a case override or the generic prior), table_pair the table's fitting.tissue.Pair for it (None: no entry)."""
    d = getattr(table_entry, "direction", "normal")
    if table_pair is not None:
        td = table_pair.direction
        if d == "normal" and td.model == "normal":
            return DirectionModel.of_table(td)
        if d != "normal" and td.model != "normal" and _same_direction(d, td.vector):
            return DirectionModel.of_table(td)
    if d is not None and d != "normal":
        return DirectionModel("fixed", tuple(float(c) for c in d), CASE_FIXED_SD_DEG, "the case's direction")
    if table_pair is not None:  # a case override that asks for the bone normal where the table has another model
        return NORMAL
    return DEFAULTS.get(cranial, NORMAL)


def table_pairs(table_pairs_by_facial: Mapping | None, cranial: Sequence[str], facial: Sequence[str]) -> list:
    """Per pair, the table's fitting.tissue.Pair for (cranial, facial) or None."""
    if table_pairs_by_facial is None:
        from fitting import tissue

        table_pairs_by_facial = tissue.load_pairs()
    out = []
    for c, f in zip(cranial, facial):
        p = table_pairs_by_facial.get(f)
        out.append(p if p is not None and p.landmark == c else None)
    return out


def build_priors(mesh, cranial: Sequence[str], points_mm, table: Mapping, facial: Sequence[str] | None = None,
                 generic=None, pairs: Mapping | None = None, normals=None) -> PairPriors:
    """PairPriors for the pairs anchored at `cranial` (points_mm (n, 3) on `mesh`).

    table: cranial name → TissueDepth (fitting.tissue.load_table, with a case's overrides); a name the
    table lacks gets `generic(name)` (default fitting.tissue.generic_depth), isotropic and off the shared
    factor (module docstring). pairs: facial name →
    fitting.tissue.Pair, the table's direction models (default fitting.tissue.load_pairs(); pass the same
    option / exclude_head as the table). facial defaults to each cranial's FACIAL_OF counterpart. An offset
    model's depth is |vector| along it (the table checks depth_mm equals it), with the entry's SD.
    normals: (n, 3) outward bone normals at points_mm computed beforehand (a skull record carries them, so a
    comparison needs no mesh: mesh may then be None); default fitting.tissue.bone_normals on `mesh`."""
    from fitting import landmarks as lmk
    from fitting import tissue

    X = np.asarray(points_mm, float).reshape(len(cranial), 3)
    names = list(facial) if facial is not None else [lmk.FACIAL_OF.get(c, c) for c in cranial]
    tp = table_pairs(pairs, cranial, names)
    entries = []
    is_generic = np.array([table.get(c) is None for c in cranial], bool)
    for c in cranial:
        e = table.get(c)
        entries.append(e if e is not None else (generic or (lambda n: tissue.generic_depth(n, table)))(c))
    models = [direction_of(c, e, p) for c, e, p in zip(cranial, entries, tp)]
    need = [i for i, m in enumerate(models) if m.model in ("normal", "sagittal")]
    if normals is not None:
        normals = np.asarray(normals, float).reshape(len(X), 3)[need]
    else:
        normals = tissue.bone_normals(mesh, X[need]) if need else np.zeros((0, 3))
    U, mu, sd, ang = np.zeros((len(X), 3)), np.zeros(len(X)), np.zeros(len(X)), np.zeros(len(X))
    for k, i in enumerate(need):
        U[i] = normals[k]
        if models[i].model == "sagittal":
            U[i, 1] = 0.0
            if np.linalg.norm(U[i]) < 0.2:  # a normal that points sideways at the midline: forward instead
                U[i] = (1.0, 0.0, 0.0)
    for i, (c, m, entry) in enumerate(zip(cranial, models, entries)):
        mu[i], sd[i] = float(entry.depth_mm), float(entry.sd_mm)
        if m.model in ("fixed", "offset"):
            U[i] = m.vector
        if m.model == "offset":
            mu[i] = float(np.linalg.norm(m.vector))
        ang[i] = m.angle_sd_deg
        if m.lateral_sd_mm is not None:  # the fit's lateral scatter is angle × √(μ² + σ²) (fitting/tissue_fit.py)
            ang[i] = math.degrees(m.lateral_sd_mm / math.hypot(mu[i], sd[i]))
        if sd[i] <= 0:
            raise ValueError(f"tissue sd_mm of '{c}' is {sd[i]:g} mm: must be > 0 (a prior, not an exact depth)")
        if is_generic[i]:  # isotropic: the lateral scatter angle × √(μ² + σ²) equals the depth SD
            ang[i] = math.degrees(sd[i] / math.hypot(mu[i], sd[i]))
    return PairPriors(X, U, mu, sd, ang, names, np.where(is_generic, 0.0, 1.0))


def model_id(table: Mapping, model: TissueModel, outline: Mapping | None = None, pairs: Mapping | None = None) -> str:
    """SHA-256 of the canonical JSON of the depth table, the direction models (the table's per pair, pairs:
    facial → fitting.tissue.Pair, default the table's; and DEFAULTS), the priors' settings and the outline
    settings, with the package version: the key a result, a report and screening share."""
    import digibot
    from fitting import tissue

    pairs = tissue.load_pairs() if pairs is None else pairs
    doc = {
        "table": {k: {"depth_mm": v.depth_mm, "sd_mm": v.sd_mm, "direction": v.direction}
                  for k, v in sorted(table.items())},
        "table_directions": {k: [p.landmark, p.direction.model_dump(exclude={"note", "source"})]
                             for k, p in sorted(pairs.items())},
        "directions": {k: {"model": m.model, "vector": m.vector, "angle_sd_deg": m.angle_sd_deg}
                       for k, m in sorted(DEFAULTS.items())},
        "normal": {"angle_sd_deg": NORMAL.angle_sd_deg}, "case_fixed_sd_deg": CASE_FIXED_SD_DEG,
        "generic": {"sd_mm": tissue.GENERIC_SD_MM, "isotropic": True, "shared_factor": 0.0},
        "priors": model.as_dict(), "outline": dict(outline or {"enabled": False}),
        "version": digibot.__version__,
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()
