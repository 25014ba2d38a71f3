"""``pcatmd records``: list the available ground motions, or plot one with its response spectrum.

    pcatmd records                       # table: key, event/station, dt, duration, PGA, site, substitute
    pcatmd records --json                # the same as a JSON array
    pcatmd records --plot el_centro --pga-gal 65 [--out DIR] [--dt 0.005] [--damping 0.05]
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from .library import PAPER_CASES, SOURCES, SUBSTITUTES, load_raw, load_record
from .records import RecordError
from .synthetic import SYNTHETIC_KINDS

#: natural frequencies of the paper's bare frame, Hz (Table 1; REFERENCE §2) — marked on the spectrum
SPECIMEN_FREQUENCIES_HZ = (1.4293, 5.0550, 7.2740)


def register(subparsers) -> None:
    p = subparsers.add_parser("records", help="list the bundled ground motions, or plot one")
    p.add_argument("--json", action="store_true", help="print the list as a JSON array")
    p.add_argument("--plot", metavar="KEY", help="plot record KEY (a listed key, or synthetic:<kind>?...)")
    p.add_argument("--pga-gal", type=float, default=None, help="scale the plotted record to this PGA, gal")
    p.add_argument("--dt", type=float, default=0.005, help="resample the plotted record to dt, s (0.005)")
    p.add_argument("--damping", type=float, default=0.05, help="response-spectrum damping ratio (0.05)")
    p.add_argument("--out", default="out/records", help="directory for the PNG (out/records)")
    p.set_defaults(func=run)


def record_rows() -> list[dict]:
    """One dict per real record (paper cases first): what ``pcatmd records`` prints."""
    rows = []
    paper = {c.key: c for c in PAPER_CASES}
    keys = [c.key for c in PAPER_CASES] + [k for k in SOURCES if k not in paper]
    for key in keys:
        real = SUBSTITUTES[key][0] if key in SUBSTITUTES else key
        row: dict = {
            "key": key,
            "record": real,
            "paper_label": paper[key].paper_label if key in paper else None,
            "paper_pga_gal": paper[key].pga_gal if key in paper else None,
            "paper_site_effect": paper[key].site_effect if key in paper else None,
            "substitute_for": SUBSTITUTES[key][1] if key in SUBSTITUTES else None,
            "description": SOURCES[real].description,
        }
        try:
            gm = load_raw(real)
        except RecordError as err:
            row.update(available=False, error=str(err))
        else:
            prov = gm.provenance
            row.update(
                available=True,
                dt_s=gm.dt,
                npts=int(gm.accel.size),
                duration_s=gm.duration,
                pga_g=gm.pga_g,
                site=prov.get("site_class") or SOURCES[real].site_effect,
                source=f"{prov.get('source_package', '?')} {prov.get('source_package_version', '')}".strip(),
                original_file=prov.get("original_file"),
            )
        rows.append(row)
    return rows


def _table(rows: list[dict]) -> str:
    head = ("key", "record (event, station, component)", "dt s", "dur s", "PGA g", "site", "substitute for")
    lines = []
    for r in rows:
        if r["available"]:
            cells = (r["key"], r["description"], f"{r['dt_s']:.4g}", f"{r['duration_s']:.1f}",
                     f"{r['pga_g']:.3f}", r["site"], r["substitute_for"] or "-")
        else:
            cells = (r["key"], r["description"], "-", "-", "-", "unavailable: " + r["error"],
                     r["substitute_for"] or "-")
        lines.append(cells)
    widths = [max(len(head[i]), *(len(c[i]) for c in lines)) for i in range(len(head) - 1)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    out = [fmt.format(*head), fmt.format(*("-" * w for w in widths), "-" * len(head[-1]))]
    out += [fmt.format(*c) for c in lines]
    out.append("")
    out.append("Paper cases (Table 4): " + ", ".join(f"{c.key} {c.pga_gal:g} gal" for c in PAPER_CASES)
               + ". All but el_centro are substitutes (the originals are on no reachable registry).")
    out.append("Synthetic: " + "; ".join(f"synthetic:{k} ({v})" for k, v in SYNTHETIC_KINDS.items()))
    out.append("Load with pcatmd_sim.ground_motions.load_record(key, pga_gal=..., dt=0.005).")
    return "\n".join(out)


def _plot(args) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .spectrum import response_spectrum

    gm = load_record(args.plot, pga_gal=args.pga_gal, dt=args.dt)
    rs = response_spectrum(gm, damping=args.damping)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), constrained_layout=True)
    ax1.plot(gm.t, gm.accel, lw=0.6)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("ground acceleration (m/s²)")
    title = f"{gm.name}: PGA {gm.pga_gal:.1f} gal, dt {gm.dt:g} s"
    if gm.substitute_for:
        title += f"\nSUBSTITUTE for {gm.substitute_for}: {gm.provenance.get('station', '')}"
    ax1.set_title(title, fontsize=9)
    ax1.grid(alpha=0.3)
    ax2.loglog(rs.periods, rs.psa)
    for f in SPECIMEN_FREQUENCIES_HZ:
        ax2.axvline(1 / f, color="k", ls=":", lw=0.8)
    ax2.set_xlabel("period (s)   (dotted: specimen modes 1.43 / 5.06 / 7.27 Hz)")
    ax2.set_ylabel(f"PSA, ζ = {args.damping:g} (m/s²)")
    ax2.grid(alpha=0.3, which="both")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RecordError(f"--out {out}: cannot create directory ({err.strerror or err})") from None
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", gm.name).strip("_")
    suffix = f"_{args.pga_gal:g}gal" if args.pga_gal is not None else ""
    path = out / f"record_{safe}{suffix}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    if args.plot:
        if not (np.isfinite(args.dt) and 1e-5 <= args.dt <= 1.0):
            # the range of a config's sample_time_s: a record resampled to it
            raise RecordError(f"--dt: must be a number of seconds in [1e-05, 1], got {args.dt}")
        if not (0 <= args.damping < 1):
            raise RecordError(f"--damping: must be in [0, 1), got {args.damping}")
        if args.pga_gal is not None and not (np.isfinite(args.pga_gal) and 0 < args.pga_gal <= 1e12):
            raise RecordError(f"--pga-gal: must be a positive number of gal up to 1e+12, got {args.pga_gal}")
        from pcatmd_control.config.output_dir import check_output_dir

        check_output_dir(args.out)  # before the record is loaded and plotted
        print(_plot(args))
        return 0
    rows = record_rows()
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(_table(rows))
    return 0
