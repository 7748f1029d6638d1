"""Executors against each other, and the projection of a large sweep (run by `make bench`).

1. The default phase grid (17 x 25 points at precision 0.01, d_bulk = 2 mm) on this
   machine's 2 threads, on a 2-worker Dask LocalCluster and on a 2-worker external cluster
   (`dask scheduler` + 2 `dask worker` processes on loopback), each from an empty output
   directory, in one run so that the machine's load is shared: wall time, the ratio to
   threads, the overhead per point, and whether the results are identical.
2. The cost of single points at l = 1 mm (model.cell_size = 1) on a 5 x 5 sample of the
   (mu_rel, H) range, one at a time, from which docs/scaling.md projects a 33 x 49 grid
   on 1, 8 and 64 workers.
Results go to benchmarks/results/scaling.json and scaling.png.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))
import bench_phase  # noqa: E402
from bench_common import RESULTS as OUT  # noqa: E402
from cluster import Cluster  # noqa: E402  (the tests' launcher of a real cluster)

KEYS = ("omega_norm", "slips", "zones", "zone_weight")  # compared for identity


def run_phase(overrides: list[str]) -> tuple[float, dict]:
    seconds, data = bench_phase.run(overrides)
    return seconds, {**data, "point_seconds": float(data["point_seconds"].sum())}


def executors(folder: Path) -> dict:
    run_phase(["sweep.mu_rel=[0.8]", "sweep.fill_height=[40]"])  # compile / load the kernels
    cluster = Cluster(folder / "cluster", workers=2)
    try:
        # warm the external workers' kernels as a long-lived cluster would have them
        run_phase(["sweep.mu_rel=[0.8]", "sweep.fill_height=[40, 60]",
                   f'run.scheduler="{cluster.address}"'])
        out = {}
        for name, scheduler in (("threads", ""), ("local", "local"),
                                ("external", cluster.address)):
            seconds, data = run_phase([f'run.scheduler="{scheduler}"', "run.threads=2"])
            out[name] = (seconds, data)
            print(f"17 x 25 grid on {name}: {seconds:.1f} s "
                  f"(points' own time {data['point_seconds']:.1f} s)", flush=True)
    finally:
        cluster.stop()
    base, ref = out["threads"]
    n_points = ref["slips"].size
    return {name: {"seconds": s, "ratio_to_threads": s / base,
                   "overhead_per_point_s": (s - base) * 2 / n_points,
                   "points_own_seconds": d["point_seconds"],
                   "identical_to_threads": all(np.array_equal(d[k], ref[k], equal_nan=True)
                                               for k in KEYS)}
            for name, (s, d) in out.items()}


def point_costs() -> dict:
    """Seconds and slips of single points at l = 1 mm, one worker."""
    mus = np.linspace(0.4, 1.2, 5)
    hs = np.linspace(10, 130, 5)
    seconds = np.zeros((mus.size, hs.size))
    slips = np.zeros_like(seconds)
    for a, mu in enumerate(mus):
        for b, h in enumerate(hs):
            t, data = run_phase([f"sweep.mu_rel=[{mu}]", f"sweep.fill_height=[{h}]",
                                 "model.cell_size=1", "run.threads=1"])
            seconds[a, b], slips[a, b] = data["point_seconds"], data["slips"].sum()
            print(f"l = 1 mm, mu_rel {mu:.2f}, H {h:5.1f}: {seconds[a, b]:6.2f} s, "
                  f"{int(slips[a, b])} slips", flush=True)
    return {"mu_rel": mus.tolist(), "fill_height": hs.tolist(), "seconds": seconds.tolist(),
            "slips": slips.tolist()}


def projection(costs: dict, overhead: float) -> dict:
    """A 33 x 49 grid at l = 1 mm: every point's cost interpolated from the sample (in H,
    then mu_rel), scheduled dearest first (LPT) on W workers, plus the measured per-point
    overhead of the cluster."""
    mus, hs = np.array(costs["mu_rel"]), np.array(costs["fill_height"])
    sec = np.array(costs["seconds"])
    grid_mu, grid_h = np.linspace(0.4, 1.2, 33), np.linspace(10, 130, 49)
    by_h = np.array([np.interp(grid_h, hs, row) for row in sec])  # (5, 49)
    cost = np.array([np.interp(grid_mu, mus, by_h[:, b]) for b in range(grid_h.size)]).T
    tasks = np.sort(cost.ravel())[::-1] + max(overhead, 0.0)
    out = {"points": int(tasks.size), "total_seconds": float(tasks.sum()),
           "longest_point_seconds": float(tasks.max())}
    for workers in (1, 8, 64):
        load = np.zeros(workers)
        for t in tasks:  # LPT: each task to the least-loaded worker
            load[np.argmin(load)] += t
        out[f"workers_{workers}"] = {"seconds": float(load.max()),
                                     "efficiency": float(tasks.sum() / workers / load.max())}
    return out


def main() -> None:
    OUT.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        result = {"executors": executors(Path(tmp))}
    result["point_costs_l1"] = point_costs()
    overhead = max(result["executors"]["external"]["overhead_per_point_s"], 0.0)
    result["projection_33x49_l1"] = projection(result["point_costs_l1"], overhead)
    (OUT / "scaling.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result["projection_33x49_l1"], indent=1))

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    names = list(result["executors"])
    secs = [result["executors"][n]["seconds"] for n in names]
    a.bar(names, secs, color=["0.5", "tab:blue", "tab:orange"])
    for k, n in enumerate(names):
        e = result["executors"][n]
        same = "identical" if e["identical_to_threads"] else "DIFFERENT"
        a.annotate(f"{e['ratio_to_threads']:.2f}x\n{same}", (k, secs[k]), ha="center",
                   va="bottom", fontsize=8)
    a.set(ylabel="wall time (s)", title="17 × 25 phase grid, precision 0.01, 2 workers")
    proj = result["projection_33x49_l1"]
    workers = [1, 8, 64]
    hours = [proj[f"workers_{w}"]["seconds"] / 3600 for w in workers]
    b.loglog(workers, hours, "o-k", label="projected (LPT, measured point costs)")
    b.loglog(workers, [proj["total_seconds"] / 3600 / w for w in workers], ":",
             color="0.5", label="perfect scaling")
    b.axhline(proj["longest_point_seconds"] / 3600, color="tab:red", lw=0.8,
              label="longest single point")
    b.set(xlabel="workers", ylabel="hours", title="33 × 49 grid at ℓ = 1 mm")
    b.legend(fontsize=8)
    fig.savefig(OUT / "scaling.png", dpi=110)


if __name__ == "__main__":
    main()
