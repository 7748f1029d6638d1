#!/usr/bin/env bash
# Regenerates data-samples/cell-sample.mkv and its truth table from cell-sample.toml.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$here/../.venv/bin/granflow" synth -q -c "$here/cell-sample.toml" -o "$tmp"
cp "$tmp/frames.mkv" "$here/cell-sample.mkv"
"$here/../.venv/bin/python" - "$tmp/frames.h5" "$here/cell-sample-truth.csv" <<'PY'
import sys
import h5py
import pandas as pd
with h5py.File(sys.argv[1]) as f:
    t = f["truth"]
    pd.DataFrame({"r_mm": t["r"][()], "omega": t["omega"][()], "weight": t["weight"][()],
                  "omega_continuum": t["omega_continuum"][()]}).to_csv(
        sys.argv[2], index=False, float_format="%.8g")
PY
