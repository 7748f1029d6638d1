"""Speed and accuracy of the fluctuating band model (run by `make bench`).

1. Slips per second on one core, paper cell (l = 2 mm, H = 80 mm, mu_rel = 0.8), for the
   compiled kernel with 8 and 16 neighbours and for the scipy.sparse.csgraph reference loop
   on the same lattice, measured in this run: the ratio is what counts on a shared machine.
2. A sweep on 1 and on 2 worker threads.
3. The profile's standard error against slips and against seconds (chart).
4. The angular bias of the 8- and 16-neighbour lattices: the deterministic band against the
   continuum minimum of Eq. 1 (R_c and cost), as the cell size shrinks.
Results go to benchmarks/results/band.json and band_*.png.
"""

from __future__ import annotations

import functools
import json
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import RESULTS as OUT  # noqa: E402

from granflow.band import (  # noqa: E402
    Lattice,
    deterministic_band,
    simulate_point,
    simulate_seeded,
)
from granflow.band.reference import reference_slips  # noqa: E402
from granflow.cell import Cell  # noqa: E402
from granflow.executor import ThreadExecutor  # noqa: E402
from granflow.variational import bulk_band  # noqa: E402


def best_rate(fn, n, repeats=3):
    """Highest rate over a few repeats (the least disturbed by other load)."""
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(n / (time.perf_counter() - t))
    return max(rates)


def slips_per_second(n_kernel=20_000, n_ref=400):
    out = {}
    for nb in (8, 16):
        lat = Lattice(57.0, 99.0, 80.0, 2.0, 0.8, nb)
        simulate_point(lat, slips=100, transient=0, batches=2, seed=1)  # compile / load cache
        out[f"kernel_{nb}"] = best_rate(
            lambda lat=lat: simulate_point(lat, slips=n_kernel, transient=0, batches=20,
                                           seed=1), n_kernel)
        out[f"reference_{nb}"] = best_rate(
            lambda lat=lat: reference_slips(lat, n_ref, seed=1), n_ref)
        out[f"ratio_{nb}"] = out[f"kernel_{nb}"] / out[f"reference_{nb}"]
    return out


def sweep_scaling():
    lattices = [Lattice(57.0, 99.0, h, 2.0, mu, 16) for mu in (0.6, 0.8, 1.0, 1.2)
                for h in (30.0, 60.0, 90.0)]

    def sweep(threads):
        ThreadExecutor(threads).map(
            functools.partial(simulate_seeded, slips=4000, transient=200, batches=20),
            [(lat, 3) for lat in lattices], cost=lambda run: run[0].n_nodes)

    seconds = {}
    for threads in (1, 2):
        t = time.perf_counter()
        sweep(threads)
        seconds[threads] = time.perf_counter() - t
    return {"points": len(lattices), "seconds_1": seconds[1], "seconds_2": seconds[2],
            "speedup_2": seconds[1] / seconds[2]}


def error_against_slips():
    lat = Lattice(57.0, 99.0, 60.0, 2.0, 0.8, 16)
    rows = []
    for slips in (1000, 2000, 5000, 10_000, 20_000, 50_000, 100_000):
        t = time.perf_counter()
        res = simulate_point(lat, slips=slips, transient=1000, batches=20, seed=2)
        rows.append({"slips": slips, "seconds": time.perf_counter() - t,
                     "max_err": float(res.omega_norm_err.max()),
                     "rms_err": float(np.sqrt(np.mean(res.omega_norm_err**2)))})
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    s = np.array([r["slips"] for r in rows])
    for key, style in (("max_err", "o-"), ("rms_err", "s--")):
        e = np.array([r[key] for r in rows])
        a.loglog(s, e, style, label=key.replace("_", " "))
        b.loglog([r["seconds"] for r in rows], e, style, label=key.replace("_", " "))
    a.loglog(s, rows[0]["max_err"] * np.sqrt(s[0] / s), "k:", label="∝ slips^-1/2")
    a.set(xlabel="slips", ylabel="standard error of ω/Ω")
    b.set(xlabel="seconds (one core)", ylabel="standard error of ω/Ω")
    a.legend(fontsize=8)
    fig.suptitle("band model, μ_rel = 0.8, H = 60 mm, l = 2 mm, 16 neighbours", fontsize=9)
    fig.savefig(OUT / "band_error_vs_cost.png", dpi=110)
    return rows


def lattice_bias():
    cell = Cell(57.0, 99.0)
    cont = {h: bulk_band(cell, h) for h in (30.0, 50.0, 70.0)}
    rows = []
    for ell in (2.0, 1.0, 0.5, 0.25):
        for nb in (8, 16):
            for h, band in cont.items():
                d = deterministic_band(Lattice(57.0, 99.0, h, ell, 1.0, nb))
                rows.append({"cell_size": ell, "neighbours": nb, "H": h,
                             "R_c_lattice": d.r_end, "R_c_continuum": band.r_c,
                             "cost_ratio": 2 * d.cost / band.cost})
    fig, ax = plt.subplots(figsize=(5, 3.6), constrained_layout=True)
    for nb, marker in ((8, "o"), (16, "s")):
        for h in cont:
            sel = [r for r in rows if r["neighbours"] == nb and r["H"] == h]
            ax.semilogx([r["cell_size"] for r in sel], [r["cost_ratio"] - 1 for r in sel],
                        marker + "-", label=f"{nb} neighbours, H={h:g}")
    ax.axhline(0, color="k", lw=0.5)
    ax.set(xlabel="cell size l (mm)", ylabel="lattice cost / continuum cost − 1")
    ax.legend(fontsize=7)
    fig.savefig(OUT / "band_lattice_bias.png", dpi=110)
    return rows


def main():
    OUT.mkdir(exist_ok=True)
    results = {"slips_per_second": slips_per_second()}
    r = results["slips_per_second"]
    for nb in (8, 16):
        print(f"{nb:2d} neighbours: kernel {r[f'kernel_{nb}']:8.0f} slips/s, scipy reference "
              f"{r[f'reference_{nb}']:6.0f} slips/s, ratio {r[f'ratio_{nb}']:5.1f}x")
    results["sweep"] = sweep_scaling()
    s = results["sweep"]
    print(f"sweep of {s['points']} points: 1 thread {s['seconds_1']:.2f} s, 2 threads "
          f"{s['seconds_2']:.2f} s, speedup {s['speedup_2']:.2f}x")
    results["error_vs_slips"] = error_against_slips()
    for row in results["error_vs_slips"]:
        print(f"slips {row['slips']:7d}: {row['seconds']:6.2f} s, max s.e. {row['max_err']:.4f}")
    results["lattice_bias"] = lattice_bias()
    for row in results["lattice_bias"]:
        print(f"l={row['cell_size']:<5g} {row['neighbours']:2d} nb H={row['H']:g}: R_c "
              f"{row['R_c_lattice']:.1f} vs {row['R_c_continuum']:.1f} mm, cost ratio "
              f"{row['cost_ratio']:.3f}")
    (OUT / "band.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
