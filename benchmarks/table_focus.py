"""What a focused mu_rel table (fit.table_focus) saves and how far it moves the fit.

make all's series (the 12 (mu_rel, H, d_wall) of the Makefile's SERIES) as band-model
profiles on their own streams (100 000 slips, realisation noise only: no rendering, no
PIV), fitted as `granflow fit` fits them (granflow.fitting.analysis.fit, one worker) once
with the whole table (fit.table_focus = 0) and once focused, each on a fresh result cache:
the CPU seconds of each fit (tables and fits; one round each, process time), the table
values each H ran, and every profile's and material's shift in units of the whole
table's 68 % half-width and the change of its width, and how many 68 % / 95 % intervals
hold the truth with each. Then a lab's one recording at a new H: two of the profiles
(mu_rel 0.45 and 0.95 at H = 50 mm) each fitted alone, the same way. --quick: a 4 mm
lattice, tables of 4 000 slips, profiles of 20 000. Results: table_focus.json (--out).
"""

from __future__ import annotations

import json
import tempfile
import time

from bench_common import options

from granflow import config
from granflow.band import Lattice, simulate_seeded
from granflow.executor import ThreadExecutor
from granflow.fitting.analysis import fit
from granflow.fitting.profiles import Profile
from granflow.fitting.result import FitItem

# make all's SERIES: mu_rel, H (mm), d_wall (mm); d_bulk 2 mm
SERIES = [(0.45, 20, 2), (0.45, 35, 2), (0.45, 50, 2), (0.45, 65, 2), (0.45, 80, 2),
          (0.35, 80, 1), (0.6, 80, 3), (0.95, 20, 5), (0.95, 35, 5), (0.95, 50, 5),
          (0.95, 65, 5), (0.95, 80, 5)]
FOCUS = 0.1  # the margin measured (fit.table_focus)


def items(cfg, slips: int) -> list[FitItem]:
    out = []
    for k, (mu, h, d_wall) in enumerate(SERIES):
        lat = Lattice.of(cfg, float(h), mu)
        p = simulate_seeded((lat, 7100 + k), slips=slips, transient=cfg.model.transient,
                            batches=cfg.model.batches)
        prof = Profile(lat.r, p.omega_norm, p.omega_norm_err, f"mu{mu}_H{h}", float(h),
                       err_kind="realisation")
        out.append(FitItem(prof, float(h), 1.0, float(d_wall), 2.0))
    return out


def fitted(sets: tuple[str, ...], series: list[FitItem]):
    with tempfile.TemporaryDirectory(prefix="table_focus_") as cache:
        cfg = config.load(None, (*sets, f"run.cache={cache}"))
        start = time.process_time()
        res = fit(series, cfg, executor=ThreadExecutor(1))
        return res, time.process_time() - start


def compare(whole, focus, truths) -> tuple[list[dict], dict]:
    """Per profile: the focused fit's shift and width change against the whole table's,
    in units of the whole table's 68 % half-width; and the intervals holding the truth."""
    rows = []
    hits = {"whole": [0, 0], "focused": [0, 0]}
    for a, b, mu in zip(whole.profiles, focus.profiles, truths, strict=True):
        half = 0.5 * (a.mu_rel.ci_high - a.mu_rel.ci_low)
        rows.append({"profile": a.item.profile.source, "whole": a.mu_rel.value,
                     "focused": b.mu_rel.value,
                     "shift": (b.mu_rel.value - a.mu_rel.value) / half,
                     "width": (b.mu_rel.ci_high - b.mu_rel.ci_low) / (2 * half) - 1,
                     "points": [a.table.mu_rel.size, b.table.mu_rel.size],
                     "range": [float(b.table.mu_rel[0]), float(b.table.mu_rel[-1])]})
        for name, m in (("whole", a.mu_rel), ("focused", b.mu_rel)):
            hits[name][0] += int(m.ci_low <= mu <= m.ci_high)
            hits[name][1] += int(m.ci95_low <= mu <= m.ci95_high)
    return rows, hits


def main() -> None:
    args = options(__doc__)
    quick = (("model.cell_size=4.0", "fit.slips=4000", "model.transient=200")
             if args.quick else ())
    series = items(config.load(None, quick), 20_000 if args.quick else 100_000)
    whole, cpu_whole = fitted((*quick, "fit.table_focus=0"), series)
    focus, cpu_focus = fitted((*quick, f"fit.table_focus={FOCUS}"), series)
    rows, hits = compare(whole, focus, [mu for mu, _, _ in SERIES])
    joints = []
    for a, b in zip(whole.series.joints, focus.series.joints, strict=True):
        half = 0.5 * (a.ci_high - a.ci_low)
        joints.append({"material": a.material, "whole": a.value, "focused": b.value,
                       "shift": (b.value - a.value) / half,
                       "width": (b.ci_high - b.ci_low) / (2 * half) - 1,
                       "p_constant": [a.p_constant, b.p_constant]})
    out = {"focus": FOCUS, "quick": args.quick, "cpu_s": {"whole": cpu_whole,
                                                          "focused": cpu_focus},
           "profiles": rows, "joints": joints,
           "max_abs_shift": max(abs(r["shift"]) for r in rows + joints),
           "max_abs_width": max(abs(r["width"]) for r in rows + joints),
           "hits_68_95": hits, "alone": []}
    for k in (2, 9):  # mu_rel 0.45 and 0.95 at H = 50 mm, each the only profile
        one = [series[k]]
        a, cpu_a = fitted((*quick, "fit.table_focus=0"), one)
        b, cpu_b = fitted((*quick, f"fit.table_focus={FOCUS}"), one)
        row = compare(a, b, [SERIES[k][0]])[0][0]
        out["alone"].append({**row, "cpu_s": {"whole": cpu_a, "focused": cpu_b}})
    (args.out / "table_focus.json").write_text(json.dumps(out, indent=1))
    print(f"CPU: whole {cpu_whole:.1f} s, focused {cpu_focus:.1f} s "
          f"({cpu_focus / cpu_whole:.2f})")
    print("68 % / 95 % intervals holding the truth:", hits)
    for r in rows + joints + out["alone"]:
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()})


if __name__ == "__main__":
    main()
