"""Where the PIV stops working: RMS error of omega/Omega against the synthetic truth as each
camera effect grows, one at a time, on the default scene (0.2 mm/px, 60 frames), measured
by the shipped measurement (granflow.piv.measure). Also the displacement per frame
(through the frame rate) and an axis given wrong and used as given (piv.refine_center =
false). Where the stage refuses the recording (its checks), the point is marked "refused".
Writes piv_stability.{json,png} into benchmarks/results (or --out); --quick (make all's
report): 30 frames, two values a sweep.
"""

from __future__ import annotations

import dataclasses
import functools
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import options  # noqa: E402
from bench_piv import granflow_piv, rms_against_truth  # noqa: E402

from granflow import config  # noqa: E402
from granflow.errors import InputError  # noqa: E402
from granflow.synthetic.scene import Renderer, build_scene  # noqa: E402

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


# what changes the scene itself (its texture, hence its truth): built again for each value;
# every other effect is the camera's, drawn over one scene built once
SCENE_KEYS = ("synth.contrast",)


@functools.cache
def base_scene(frames: int):
    return build_scene(config.load(None, ("camera.mm_per_px=0.2", f"synth.frames={frames}")))


@functools.cache
def base_frames(frames: int) -> tuple:
    """The base scene's frames with no effect changed: every axis-error point measures
    these same frames (told another axis), rendered once."""
    cfg = config.load(None, ("camera.mm_per_px=0.2", f"synth.frames={frames}"))
    renderer = Renderer(base_scene(frames), cfg)
    return tuple(renderer.frame(k) for k in range(frames))


def run_point(key: str, value: float, frames: int = 60) -> tuple[float, int, str]:
    overrides = ["camera.mm_per_px=0.2", f"synth.frames={frames}"]
    offset = 0.0
    if key.startswith("axis"):
        offset = value
        overrides.append("piv.refine_center=false")  # the axis as given: how wrong it may be
    else:
        overrides.append(f"{key}={value}")
    cfg = config.load(None, tuple(overrides))
    scene = build_scene(cfg) if key in SCENE_KEYS else base_scene(frames)
    if key == "camera.fps":
        scene = dataclasses.replace(scene, fps=float(value))
    if key.startswith("axis"):
        images = list(base_frames(frames))
    else:
        renderer = Renderer(scene, cfg)
        images = [renderer.frame(k) for k in range(frames)]
    told = (scene.centre[0] + offset, scene.centre[1])  # the axis the PIV is told
    try:
        res, omega, _, _ = granflow_piv(cfg, scene, images, centre=told)
    except InputError as exc:  # the stage refuses the recording: charted as refused
        return float("nan"), -1, str(exc)
    return (*rms_against_truth(scene, res.ring_edges, omega), "")


def main():
    args = options(__doc__)
    frames = 30 if args.quick else 60
    results = {}
    for key, values in SWEEPS.items():
        rows = []
        for v in ([values[1], values[-1]] if args.quick else values):
            rms, flagged, refused = run_point(key, v, frames)
            rows.append({"value": v, "rms": rms, "flagged": flagged, "refused": refused})
            print(f"{key:18s} {v:>6}: " + (f"refused ({refused})" if refused else
                                            f"RMS {rms:.4f}, {flagged} rings flagged"))
        results[key] = rows
    (args.out / "piv_stability.json").write_text(json.dumps(results, indent=1))
    fig, axes = plt.subplots(2, 4, figsize=(13, 6), constrained_layout=True)
    for ax, (key, rows) in zip(axes.ravel(), results.items(), strict=True):
        ax.semilogy([r["value"] for r in rows], [max(r["rms"], 1e-5) for r in rows], "o-")
        for r in rows:
            if r["refused"]:
                ax.plot(r["value"], 2 * LIMIT, "ks", mfc="none")
                ax.annotate("refused", (r["value"], 2 * LIMIT), fontsize=7)
            elif r["flagged"]:
                # a ring flagged is not measured: marked, at the limit if nothing is left
                y = r["rms"] if np.isfinite(r["rms"]) else 2 * LIMIT
                ax.plot(r["value"], y, "rx")
                ax.annotate(f"{r['flagged']} flagged", (r["value"], y), fontsize=7)
        ax.axhline(LIMIT, color="r", lw=0.8, ls="--")
        ax.set(xlabel=key, ylabel="RMS error of ω/Ω")
    fig.suptitle("granflow piv: error against the truth as one effect grows "
                 f"(dashed: 0.005; {frames} frames{', quick' if args.quick else ''})",
                 fontsize=10)
    fig.savefig(args.out / "piv_stability.png", dpi=110)


if __name__ == "__main__":
    main()
