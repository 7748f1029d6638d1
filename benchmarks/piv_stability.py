"""Where the PIV stops working: RMS error of omega/Omega against the synthetic truth as each
camera effect grows, one at a time, on the default scene (0.2 mm/px, 60 frames).
Also the displacement per frame (through the frame rate) and an axis error that is not
refined from the walls. Writes benchmarks/results/piv_stability.{json,png} (make bench).
"""

from __future__ import annotations

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_piv import OUT, granflow_piv, rms_against_truth  # noqa: E402

from granflow import config  # noqa: E402
from granflow.frames.synth import Renderer, build_scene  # noqa: E402

LIMIT = 0.005
SWEEPS = {
    "synth.noise": [2, 10, 20, 40, 80],
    "synth.flicker": [0.05, 0.1, 0.2, 0.4],
    "synth.blur": [0.25, 0.5, 1.0],
    "synth.contrast": [0.5, 0.2, 0.1, 0.05, 0.02],
    "synth.jitter": [0.05, 0.1, 0.2, 0.4],
    "synth.renew": [0.05, 0.2, 0.4, 0.8],
    "camera.fps": [60, 30, 15, 8, 4],
    "axis error (px)": [1, 2, 3, 5, 10],
}


def run_point(key: str, value: float, frames: int = 60) -> tuple[float, int]:
    overrides = ["camera.mm_per_px=0.2", f"synth.frames={frames}"]
    offset = 0.0
    if key.startswith("axis"):
        offset = value
    else:
        overrides.append(f"{key}={value}")
    cfg = config.load(None, tuple(overrides))
    scene = build_scene(cfg)
    renderer = Renderer(scene, cfg)
    images = [renderer.frame(k) for k in range(frames)]
    true_centre = scene.centre
    scene.centre = (true_centre[0] + offset, true_centre[1])  # what the PIV is told
    sampler, omega, _, _ = granflow_piv(cfg, scene, images)
    scene.centre = true_centre
    return rms_against_truth(scene, sampler.ring_edges, omega)


def main():
    OUT.mkdir(exist_ok=True)
    results = {}
    for key, values in SWEEPS.items():
        rows = []
        for v in values:
            rms, flagged = run_point(key, v)
            rows.append({"value": v, "rms": rms, "flagged": flagged})
            print(f"{key:18s} {v:>6}: RMS {rms:.4f}, {flagged} rings flagged")
        results[key] = rows
    (OUT / "piv_stability.json").write_text(json.dumps(results, indent=1))
    fig, axes = plt.subplots(2, 4, figsize=(13, 6), constrained_layout=True)
    for ax, (key, rows) in zip(axes.ravel(), results.items(), strict=True):
        ax.semilogy([r["value"] for r in rows], [max(r["rms"], 1e-5) for r in rows], "o-")
        for r in rows:
            if r["flagged"]:
                # a ring flagged is not measured: marked, at the limit if nothing is left
                y = r["rms"] if np.isfinite(r["rms"]) else 2 * LIMIT
                ax.plot(r["value"], y, "rx")
                ax.annotate(f"{r['flagged']} flagged", (r["value"], y), fontsize=7)
        ax.axhline(LIMIT, color="r", lw=0.8, ls="--")
        ax.set(xlabel=key, ylabel="RMS error of ω/Ω")
    fig.suptitle("granflow piv: error against the truth as one effect grows "
                 "(dashed: 0.005)", fontsize=10)
    fig.savefig(OUT / "piv_stability.png", dpi=110)


if __name__ == "__main__":
    main()
