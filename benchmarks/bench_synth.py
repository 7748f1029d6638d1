"""synth's cost, this tree against a baseline version, with the outputs compared.

    python benchmarks/bench_synth.py [--against REV]

For make all's series scene (0.25 mm/px, 60 frames) and the tests' default scene (0.2 mm/px,
1 Mpx): the CPU of building the scene (its truth: the grains' weights) and of a frame, each
version in its own subprocess (synth_timed.py), alternately, the lower of two runs, with
the result cache off (the weights computed); and this tree's scene again with the weights
in a result cache a first run filled (granflow.synthetic.weights: every recording of a
layout after its first, as make all's series). A digest of the frames and the truth must
be equal in all three (the kernels keep numpy's and scipy's order of operations, the cache
the kernel's sums). Writes bench_synth.json into benchmarks/results.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from bench_common import RESULTS as OUT
from bench_common import baseline_tree, timed_in

HERE = Path(__file__).resolve().parent
SCENES = {"series 0.25 mm/px": ("camera.mm_per_px=0.25", "synth.noise=3.0"),
          "default 0.2 mm/px": ("camera.mm_per_px=0.2",)}
FRAMES = 12


def timed(tree: Path | None, overrides) -> dict:
    return timed_in(tree, HERE / "synth_timed.py", [str(FRAMES), *overrides])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", default="main", metavar="REV")
    rev = parser.parse_args().against
    results = {"against": rev}
    with baseline_tree(rev) as tree, tempfile.TemporaryDirectory() as cache:
        if tree is None:
            sys.exit(f"no baseline tree of {rev}")
        off, warm = ('run.cache="off"',), (f'run.cache="{cache}"',)
        for name, overrides in SCENES.items():
            timed(None, (*overrides, *warm))  # fills the cache with the layout's weights
            best: dict = {}
            for _ in range(2):
                for version, where, cached in (("baseline", tree, off), ("this", None, off),
                                               ("warm", None, warm)):
                    r = timed(where, (*overrides, *cached))
                    old = best.setdefault(version, r)
                    for key in ("scene_cpu", "frame_cpu"):
                        old[key] = min(old[key], r[key])
            b, t, w = best["baseline"], best["this"], best["warm"]
            row = {"grains": t["grains"],
                   "identical": b["digest"] == t["digest"] == w["digest"],
                   **{f"{v}_{k}": best[v][k] for v in best for k in ("scene_cpu", "frame_cpu")},
                   "scene_speedup": b["scene_cpu"] / t["scene_cpu"],
                   "warm_scene_speedup": b["scene_cpu"] / w["scene_cpu"],
                   "frame_speedup": b["frame_cpu"] / t["frame_cpu"]}
            results[name] = row
            print(f"{name}, {row['grains']} beads: scene {b['scene_cpu']:.2f} -> "
                  f"{t['scene_cpu']:.2f} CPU s ({row['scene_speedup']:.2f} x), its weights "
                  f"from the cache {w['scene_cpu']:.2f} ({row['warm_scene_speedup']:.1f} x), "
                  f"frame {1e3 * b['frame_cpu']:.1f} -> {1e3 * t['frame_cpu']:.1f} CPU ms "
                  f"({row['frame_speedup']:.2f} x); frames and truth "
                  f"{'identical' if row['identical'] else 'DIFFER'} to {rev}'s", flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "bench_synth.json").write_text(json.dumps(results, indent=1))
    if not all(r["identical"] for k, r in results.items() if k != "against"):
        sys.exit(1)


if __name__ == "__main__":
    main()
