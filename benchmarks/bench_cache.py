"""What the band-model result cache saves (run by `make bench`).

Each stage run twice on one fresh cache folder (run.cache), each time into a fresh output
folder, with the second run's wall time as a ratio to the first (cold: every point
computed and kept; warm: every point read back):

1. `granflow fit` of two different profiles at H = 60 mm, one after the other (a lab's
   second recording at a tabled height): the default table (14 values, refined, 4
   replicas of 20 000 slips);
2. `granflow simulate` of configs/simulate-sweep.toml;
3. `granflow phase-diagram` of configs/phase-quick.toml;
4. with run.stage_cache (granflow.stage_cache), `granflow synth` of a recording of make
   all's series (configs/series-scene.toml, an erf profile) and `granflow piv` of it: the
   second run restores the files.

The warm results are checked to be those of the cold run, bit for bit (the stage cache's:
byte for byte). Results: benchmarks/results/cache.json (or --out).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
from bench_common import options

import granflow
from granflow import config
from granflow.band import Lattice, simulate_point

ROOT = Path(__file__).parents[1]


def profile(path: Path, mu: float, seed: int) -> str:
    """A band-model profile of 20 000 slips at H = 60 mm as a CSV, for `granflow fit`."""
    lat = Lattice(57.0, 99.0, 60.0, 2.0, mu, 16)
    p = simulate_point(lat, slips=20_000, transient=500, batches=20, seed=seed)
    pd.DataFrame({"r_mm": lat.r, "omega": 0.15 * p.omega_norm,
                  "omega_err": 0.15 * p.omega_norm_err}).to_csv(path, index=False)
    return f"{path}@H=60"


def fit(cfg, specs, out: Path) -> Path:
    return granflow.fit(specs, out, cfg, progress=False)


def simulate(cfg, _, out: Path) -> Path:
    return granflow.simulate(out, cfg, progress=False)


def phase(cfg, _, out: Path) -> Path:
    return granflow.phase_diagram(out, cfg, progress=False)


def timed(stage, cfg, inputs, out: Path) -> tuple[float, dict, dict]:
    """`stage` (one of the library calls above) timed, with its datasets and cache counts."""
    start = time.perf_counter()
    path = stage(cfg, inputs, out)
    seconds = time.perf_counter() - start
    with h5py.File(path) as f:
        data = {}
        f.visititems(lambda name, obj: data.update({name: obj[()]})
                     if isinstance(obj, h5py.Dataset) else None)
        prov = {k: int(f["provenance"].attrs[k]) for k in ("cached_results",
                                                            "computed_results")}
    return seconds, data, prov


def same(a: dict, b: dict, skip=("point_seconds",)) -> bool:
    return all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
               for k in a if k not in skip and k.rpartition("/")[2] not in skip)


def main() -> None:
    args = options(__doc__)
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = f"run.cache={tmp / 'cache'}"
        specs = [profile(tmp / "a.csv", 0.45, 101), profile(tmp / "b.csv", 0.95, 102)]
        cfg = config.load(None, (cache,))
        cold, _, p1 = timed(fit, cfg, [specs[0]], tmp / "fit-a")
        warm, _, p2 = timed(fit, cfg, [specs[1]], tmp / "fit-b")
        _, ref, _ = timed(fit, cfg.updated({"run.cache": "off"}), [specs[1]], tmp / "fit-c")
        _, again, _ = timed(fit, cfg, [specs[1]], tmp / "fit-d")
        result["fit_H60"] = {"first_s": cold, "second_s": warm, "ratio": warm / cold,
                             "first": p1, "second": p2,
                             "second_identical_to_uncached": same(again, ref,
                                                                  skip=("point_seconds",
                                                                        "seconds"))}
        for name, stage, path in (("simulate", simulate, "configs/simulate-sweep.toml"),
                                  ("phase", phase, "configs/phase-quick.toml")):
            cfg = config.load(ROOT / path, (cache,))
            cold, a, p1 = timed(stage, cfg, (), tmp / f"{name}-1")
            warm, b, p2 = timed(stage, cfg, (), tmp / f"{name}-2")
            result[name] = {"first_s": cold, "second_s": warm, "ratio": warm / cold,
                            "first": p1, "second": p2,
                            "identical": same(a, b, skip=("point_seconds", "seconds"))}
        cfg = config.load(ROOT / "configs/series-scene.toml",
                          (cache, "run.stage_cache=true", 'synth.profile="erf"'))
        for name, stage, source in (("stage_synth", "synth", None),
                                    ("stage_piv", "piv", tmp / "synth-1" / "frames.h5")):
            seconds, files = [], []
            for k in (1, 2):
                out = tmp / f"{stage}-{k}"
                start = time.perf_counter()
                path = (granflow.synth(out, cfg, progress=False) if source is None
                        else granflow.measure(source, out, cfg, progress=False))
                seconds.append(time.perf_counter() - start)
                files.append(path.read_bytes())
            result[name] = {"first_s": seconds[0], "second_s": seconds[1],
                            "ratio": seconds[1] / seconds[0], "first": "computed",
                            "second": "restored", "identical": files[0] == files[1]}
    for name, r in result.items():
        print(f"{name}: first {r['first_s']:.1f} s ({r['first']}), second {r['second_s']:.2f} s "
              f"({r['second']}), ratio {r['ratio']:.3f}", flush=True)
    (args.out / "cache.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
