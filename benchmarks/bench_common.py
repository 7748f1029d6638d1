"""What the benchmark scripts share: where their charts go, and the quick versions.

Every script takes `--quick` (a reduced version that `make all` runs for its report, stated
on each chart) and `--out DIR` (default benchmarks/results, where `make bench` writes the
full versions; the report prefers those when present).
"""

from __future__ import annotations

import argparse
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
# the last commit before the padded-lattice band kernel and the block-mean PIV frame: what
# bench_band and bench_piv measure their speed-ups against, in the same run
BASELINE_COMMIT = "7720709"


def options(doc: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="the reduced version make all runs for its report")
    parser.add_argument("--out", type=Path, default=RESULTS, help="where the charts go")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    return args
