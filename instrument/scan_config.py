"""ScanConfig: which levels and turntable positions to measure and how to search for the spot.

Stored in `config/scan-*.json` and copied into every scan folder's manifest, so a scan is
reproducible from its folder alone. Units: mm and degrees (docs/conventions.md).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from digibot import paths
from digibot.schemas import Strict


class Mask(Strict):
    """A region not digitized (the paper masks orbits, nasal cavity, temples): positions whose
    level z and turntable angle fall inside are skipped — absent from the level record."""

    z_min_mm: float
    z_max_mm: float
    table_min_deg: float = Field(ge=0, le=360)
    table_max_deg: float = Field(ge=0, le=360, description="may be below table_min_deg: wraps through 0")

    @model_validator(mode="after")
    def _order(self):
        if self.z_max_mm < self.z_min_mm:  # would mask nothing, silently
            raise ValueError(f"mask z_max_mm {self.z_max_mm} is below z_min_mm {self.z_min_mm}")
        return self

    def contains(self, z_mm: float, table_deg: float) -> bool:
        """Whether the position at level z (mm) and turntable angle (deg) is masked."""
        if not self.z_min_mm <= z_mm <= self.z_max_mm:
            return False
        a, b = self.table_min_deg, self.table_max_deg
        return a <= table_deg <= b if a <= b else (table_deg >= a or table_deg <= b)


class SearchConfig(Strict):
    """Sensor search (docs/scan.md "Sensor search"). Steps are multiples of the encoder step."""

    strategy: Literal["smart", "exhaustive"] = "smart"
    fine_step_deg: float = Field(0.05, gt=0, description="sample spacing of the predicted window")
    window_min_deg: float = Field(0.2, gt=0, description="half-width of the predicted window, at least")
    window_k: float = Field(2.0, gt=0, description="half-width = max(window_min, k × disagreement of the predictors)")
    window_max_deg: float = Field(1.5, gt=0, description="a wider prediction goes straight to the coarse sweep")
    coarse_step_deg: float = Field(0.05, gt=0, description="sample spacing of the fallback sweep over the envelope")
    neighbourhood: int = Field(5, ge=1, description="the fallback sweep spans the spots seen at the steps within "
                               "this many positions on the previous level and the last ones on this level")
    envelope_margin_deg: float = Field(2.0, ge=0, description="... widened by this")
    level_margin_deg: float = Field(3.0, ge=0, description="no neighbour saw a spot: sweep the previous level's "
                                    "span widened by this (the whole range on the first level)")
    exhaustive_step_deg: float = Field(0.01, gt=0, description="the baseline sweeps the whole range at this step")
    min_peak_counts: int = Field(150, ge=1, le=4095, description="below: no spot (noise)")
    max_second_ratio: float = Field(0.3, gt=0, lt=1, description="second peak ≥ this × peak: double peak, no point")
    min_sigma_deg: float = Field(0.03, ge=0, description="a peak narrower (Gaussian sigma from its top three "
                                 "samples) is a noise spike, not the spot (the receiver's aperture alone is wider)")
    shape_tolerance: float = Field(0.3, gt=0, description="samples two away from the top may differ from the "
                                   "Gaussian through the top three by this fraction of the peak")
    weak_frac: float = Field(0.25, ge=0, lt=1, description="a peak below this fraction of the neighbours' is "
                             "checked by the fallback sweep (a noise spike while the spot lies outside the window)")
    max_width_deg: float = Field(0.8, gt=0, description="half-maximum width above: smeared / grazing, no point")
    remeasure: int = Field(1, ge=0, le=5, description="re-measurements of a double or odd peak before a gap")
    confirm_coarse: bool = Field(True, description="a spot found by a fallback sweep is measured again in a "
                                 "fine window around it (two independent looks: a noise spike does not repeat)")
    background_counts: float = Field(40.0, ge=0, description="dark level subtracted before interpolation")


class ScanConfig(Strict):
    """Which levels and turntable positions to measure, and how to search (module docstring)."""
    name: str
    z_start_mm: float = Field(ge=0, description="first level (laser plane height above the plate)")
    z_stop_mm: float = Field(gt=0, description="last level, inclusive if on the pitch")
    pitch_mm: float = Field(gt=0, description="level spacing")
    positions_per_turn: int = Field(gt=0, le=11520, description="turntable positions per level, evenly spaced")
    search: SearchConfig = Field(default_factory=SearchConfig)
    masks: list[Mask] = Field(default_factory=list)
    checkpoint_points: int = Field(64, gt=0, description="points between checkpoints (partial-level save, pause)")
    stop_after_empty_levels: int = Field(0, ge=0, description="end the pass when this many levels in a row find "
                                         "no spot after one that did (the top of the object, whose height in a "
                                         "new pose nobody knows); 0: scan every level")

    @model_validator(mode="after")
    def _order(self):
        if self.z_stop_mm < self.z_start_mm:
            raise ValueError(f"z_stop_mm {self.z_stop_mm} is below z_start_mm {self.z_start_mm}")
        return self

    @property
    def n_levels(self) -> int:
        """Number of levels from z_start_mm to z_stop_mm at pitch_mm."""
        return int((self.z_stop_mm - self.z_start_mm) / self.pitch_mm + 1e-9) + 1

    def level_z_mm(self, level: int) -> float:
        """Laser-plane height (mm) of level `level`."""
        return self.z_start_mm + level * self.pitch_mm

    def level_steps(self, steps_per_mm: int) -> list[int]:
        """Elevator step of every level."""
        return [round(self.level_z_mm(k) * steps_per_mm) for k in range(self.n_levels)]

    def table_steps(self, steps_per_turn: int) -> list[int]:
        """Turntable step of every position of a level, in scan order."""
        n = self.positions_per_turn
        return [round(k * steps_per_turn / n) for k in range(n)]

    def masked(self, z_mm: float, table_deg: float) -> bool:
        """Whether any mask covers level z (mm) at turntable angle (deg)."""
        return any(m.contains(z_mm, table_deg) for m in self.masks)

    @classmethod
    def load(cls, name_or_path: str | Path) -> "ScanConfig":
        """`default`, `fine` (config/scan-NAME.json) or a path to a JSON file. A name wins over a
        file or folder of that name here: only an argument with a path separator or an
        extension (`./fine`, `fine.json`) is taken as a path."""
        from digibot.schemas import load_json

        text = str(name_or_path)
        p = Path(text)
        if isinstance(name_or_path, str) and "/" not in text and os.sep not in text and not p.suffix:
            named = paths.CONFIG / f"scan-{text}.json"
            if not named.exists():
                known = sorted(q.stem[len("scan-"):] for q in paths.CONFIG.glob("scan-*.json"))
                raise ValueError(f"no scan config named {text!r} (known: {', '.join(known)}; a file: give its "
                                 f"path, e.g. ./{text})")
            p = named
        return load_json(cls, p)
