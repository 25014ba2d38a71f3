"""Ground motions for the shaking table: real records with provenance, synthetic inputs, processing.

    from pcatmd_sim.ground_motions import load_record, PAPER_CASES
    gm = load_record("el_centro", pga_gal=65)      # m/s², 200 Hz, PGA exactly 0.65 m/s²

See docs/ground_motions.md.
"""

from .library import (
    PAPER_CASES,
    SOURCES,
    SUBSTITUTES,
    PaperCase,
    available_records,
    load_raw,
    load_record,
    paper_case,
)
from .processing import baseline_correct, resample, scale_to_pga
from .records import GroundMotion, RecordError

__all__ = [
    "PAPER_CASES",
    "SOURCES",
    "SUBSTITUTES",
    "GroundMotion",
    "PaperCase",
    "RecordError",
    "available_records",
    "baseline_correct",
    "load_raw",
    "load_record",
    "paper_case",
    "resample",
    "scale_to_pga",
]
