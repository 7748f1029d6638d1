"""Speed of `granflow phase-diagram` and what its precision buys (run by `make bench`).

1. The default grid (17 x 25 points, mu_rel 0.4-1.2, H 10-130 mm, d_bulk = 2 mm) at profile
   precision 0.01, on all cores, with 16 and with 8 neighbours (target: 2 minutes on 2
   cores), each from an empty output directory.
2. Wall time against precision on a 9 x 13 subgrid, and how many points keep the zones
   they have at the finest precision (the least precision that settles the diagram), for
   the zones from the bands' routes (/zones) and for the Eq. 3 reading (/zones_eq3).
Results go to benchmarks/results/phase.json and phase_time_vs_precision.png.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import RESULTS as OUT  # noqa: E402

from granflow import config
from granflow.context import RunContext  # noqa: E402
from granflow.stages import phase  # noqa: E402

KEYS = ("zones", "zones_eq3", "zone_weight", "omega_norm", "slips", "point_seconds")


def run(overrides: list[str]) -> tuple[float, dict]:
    """Wall time of one phase diagram from an empty folder, every point computed (no
    result cache), and its datasets KEYS."""
    cfg = config.load(None, ("run.cache=off", *overrides))
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        phase.run(cfg, (), Path(tmp), RunContext(show_progress=False))
        seconds = time.perf_counter() - start
        with h5py.File(Path(tmp) / "phase.h5") as f:
            data = {k: f[k][()] for k in KEYS}
    return seconds, data


def main() -> None:
    OUT.mkdir(exist_ok=True)
    run(["sweep.mu_rel=[0.8]", "sweep.fill_height=[40]"])  # compile / load the kernels
    result = {}
    for nb in (16, 8):
        seconds, data = run([f"model.neighbours={nb}"])
        slips = int(data["slips"].sum())
        result[f"default_grid_{nb}"] = {"seconds": seconds, "slips": slips}
        print(f"17 x 25 grid, precision 0.01, {nb} neighbours: {seconds:.1f} s, "
              f"{slips} slips", flush=True)
    precisions = [0.04, 0.02, 0.01, 0.005]
    sub = ["phase.mu_rel_points=9", "phase.fill_height_points=13"]
    runs = {}
    for p in precisions:
        seconds, data = run([*sub, f"phase.precision={p}"])
        runs[p] = (seconds, data)
        print(f"9 x 13 grid, precision {p}: {seconds:.1f} s", flush=True)
    finest = runs[precisions[-1]][1]

    def same(d, key):
        return float(np.mean(np.all(d[key] == finest[key], axis=-1)))

    result["subgrid"] = {
        str(p): {"seconds": s, "slips": int(d["slips"].sum()),
                 "same_zones_as_finest": same(d, "zones"),
                 "same_eq3_zones_as_finest": same(d, "zones_eq3")}
        for p, (s, d) in runs.items()}
    for p in precisions:
        r = result["subgrid"][str(p)]
        print(f"precision {p}: zones from the routes as at {precisions[-1]}: "
              f"{100 * r['same_zones_as_finest']:.1f} %, Eq. 3 zones: "
              f"{100 * r['same_eq3_zones_as_finest']:.1f} %", flush=True)
    (OUT / "phase.json").write_text(json.dumps(result, indent=1))

    fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    sec = [result["subgrid"][str(p)]["seconds"] for p in precisions]
    agree = [result["subgrid"][str(p)]["same_zones_as_finest"] for p in precisions]
    ax.loglog(precisions, sec, "o-k")
    agree_eq3 = [result["subgrid"][str(p)]["same_eq3_zones_as_finest"] for p in precisions]
    for p, s, a, e in zip(precisions, sec, agree, agree_eq3, strict=True):
        ax.annotate(f"same zones: {100 * a:.0f} % (routes), {100 * e:.0f} % (Eq. 3)", (p, s),
                    xytext=(5, 5), textcoords="offset points", fontsize=7)
    ax.axvline(0.01, color="tab:red", lw=0.8, ls=":", label="default precision")
    ax.set(xlabel="profile precision (largest standard error of ω/Ω)",
           ylabel="wall time (s), 9 × 13 grid, 2 cores",
           title="phase diagram: time against precision")
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    fig.savefig(OUT / "phase_time_vs_precision.png", dpi=110)


if __name__ == "__main__":
    main()
