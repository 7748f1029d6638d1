"""A benchmark's quick version for make all's report, measured once per machine and code.

    python benchmarks/quick.py NAME --out runs/bench-quick

runs `benchmarks/NAME.py --quick` into a temporary folder and moves its files into --out;
they are kept in the stage cache (granflow.stage_cache, run.cache's folder, by default
$XDG_CACHE_HOME/granflow) under a key of the benchmarks' sources, granflow's source, the
dependencies' versions and this machine (host name, cores, processor): a second make all on
the same machine, with nothing of that changed, reads the charts back instead of measuring
them again. --cache (a folder, or "off") moves the cache or switches it off, as run.cache
does for the stages.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from granflow.stage_cache import ENTRY_FORMAT, StageCache, code_digest, dependency_versions

HERE = Path(__file__).resolve().parent


def machine() -> dict:
    """What the timings depend on besides the code: the host, its cores and processor."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.partition(":")[2].strip()
                break
    except OSError:
        pass
    return {"host": platform.node(), "cores": os.cpu_count(), "processor": model,
            "system": platform.platform()}


def bench_key(name: str) -> str:
    sources = hashlib.sha256()
    for path in sorted(HERE.glob("*.py")):
        sources.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return json.dumps({"entry_format": ENTRY_FORMAT, "bench": name, "args": ["--quick"],
                       "benchmarks": sources.hexdigest(), "code": code_digest(),
                       "versions": dependency_versions(), "machine": machine()},
                      sort_keys=True, separators=(",", ":"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="a benchmark of this folder with a --quick version")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--cache", default="", help='as run.cache: "" the user\'s cache '
                        'folder, a folder, or "off"')
    args = parser.parse_args()
    cache = StageCache.of(args.cache)
    key = bench_key(args.name)
    if cache.restore(key, args.out) is not None:
        print(f"{args.name}: the quick charts are read back from the stage cache "
              f"({cache.path(key)}), measured on this machine by this code", flush=True)
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{args.name}-", dir=args.out.parent) as tmp:
        subprocess.run([sys.executable, str(HERE / f"{args.name}.py"), "--quick", "--out",
                        tmp], check=True)
        files = sorted(p.name for p in Path(tmp).iterdir() if p.is_file())
        if not files:
            sys.exit(f"{args.name} wrote nothing")
        cache.keep(key, Path(tmp), files, files)
        if cache.restore(key, args.out) is None:  # cache off or unwritable: copy them over
            args.out.mkdir(parents=True, exist_ok=True)
            for name in files:
                os.replace(Path(tmp) / name, args.out / name)


if __name__ == "__main__":
    main()
