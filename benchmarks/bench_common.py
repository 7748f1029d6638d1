"""What the benchmark scripts share: where their charts go, and the quick versions.

Every script takes `--quick` (a reduced version that `make all` runs for its report, stated
on each chart) and `--out DIR` (default benchmarks/results, where `make bench` writes the
full versions; the report prefers those when present).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
REPO = Path(__file__).resolve().parents[1]
# the last commit before the padded-lattice band kernel and the block-mean PIV frame: what
# bench_band and bench_piv measure their speed-ups against, in the same run
BASELINE_COMMIT = "7720709"


@contextlib.contextmanager
def baseline_tree(rev: str = BASELINE_COMMIT):
    """A temporary git worktree of `rev` (None where there is none to make)."""
    with tempfile.TemporaryDirectory(prefix="granflow-baseline-") as tmp:
        tree = Path(tmp) / "baseline"
        made = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach",
                               str(tree), rev], capture_output=True, text=True)
        if made.returncode:
            print(f"no worktree of {rev} ({made.stderr.strip()}): no baseline",
                  flush=True)
            yield None
            return
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                            str(tree)], capture_output=True)


def timed_in(tree: Path | None, script: Path, args: list[str]) -> dict:
    """Run the timing `script` (it prints a JSON line last, with the `granflow` it
    imported) with this tree's granflow (tree None) or with the one in `tree` (first on
    PYTHONPATH), so that both versions are measured alike; its JSON, checked to come from
    the granflow asked for."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree)] + env.get("PYTHONPATH", "").split(
            os.pathsep)).rstrip(os.pathsep)
    out = subprocess.run([sys.executable, str(script), *args], env=env,
                         cwd=tempfile.gettempdir(), capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    expected = (tree or REPO).resolve()
    if not Path(r["granflow"]).resolve().is_relative_to(expected):
        raise RuntimeError(f"measured {r['granflow']}, not the granflow of {expected}")
    return r


def write_truth_csv(path: Path, point, omega: float) -> Path:
    """A band-model point's profile as the table synth.profile reads (r_mm, omega,
    omega_err at drive `omega`): synth draws it and records its error as the flow's own."""
    import numpy as np

    np.savetxt(path, np.column_stack([point.lattice.r, omega * point.omega_norm,
                                      omega * point.omega_norm_err]),
               delimiter=",", header="r_mm,omega,omega_err", comments="")
    return path


def series_recording(truth_csv: Path, fill_height: float, mu_rel: float, seed: int,
                     frames_dir: Path, piv_dir: Path) -> Path:
    """The profile of truth_csv drawn by granflow synth as make all's series draws its
    recordings (configs/series-scene.toml) into frames_dir, and measured by granflow piv
    (default settings) into piv_dir: its piv.h5."""
    import granflow
    from granflow import config

    cfg = config.load(str(REPO / "configs/series-scene.toml"),
                      (f"synth.profile='{truth_csv}'", f"cell.fill_height={fill_height}",
                       f"model.mu_rel={mu_rel}", f"synth.seed={seed}"))
    frames = granflow.synth(frames_dir, cfg, progress=False)
    granflow.measure(frames, piv_dir, config.load(), progress=False)
    return Path(piv_dir) / "piv.h5"


def options(doc: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="the reduced version make all runs for its report")
    parser.add_argument("--out", type=Path, default=RESULTS, help="where the charts go")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    return args
