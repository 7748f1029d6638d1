"""Where `make all`'s time goes: the per-target table and the critical path of one run.

    make all TIMES=/tmp/times.log            # each chain command appends one line
    python benchmarks/make_times.py /tmp/times.log [--other /tmp/warm.log] [--json OUT]

A line of the log is `TARGET START WALL USER SYSTEM COMMAND...` (the Makefile's TIMED
prefix: /usr/bin/time). A target with two commands (a recording: synth, then piv) sums
them. The critical path is walked back from the report: each target's predecessor is the
prerequisite (from `make -pq`'s rule database of this checkout) that finished last. With
--other, a second run's log (the warm one) is put beside the first, target by target.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FINAL = "runs/report/index.html"


def read_log(path: Path) -> dict[str, dict]:
    """{target: {start, end, wall, cpu, commands}} of one run's log."""
    rows: dict[str, dict] = {}
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if len(parts) < 5 or not parts[0].startswith("runs/"):
            continue  # a command's own failure message, which time writes first
        target, start, wall, user, system = parts[0], *map(float, parts[1:5])
        command = " ".join(parts[6:8]) if len(parts) > 7 else " ".join(parts[5:])
        row = rows.setdefault(target, {"start": start, "end": start, "wall": 0.0,
                                       "cpu": 0.0, "commands": []})
        row["start"] = min(row["start"], start)
        row["end"] = max(row["end"], start + wall)
        row["wall"] += wall
        row["cpu"] += user + system
        row["commands"].append(command)
    return rows


def prerequisites(directory: Path) -> dict[str, list[str]]:
    """Every runs/ target's prerequisites, from make's printed rule database."""
    text = subprocess.run(["make", "-C", str(directory), "-pq", "chain"], capture_output=True,
                          text=True).stdout
    graph = defaultdict(list)
    for line in text.splitlines():
        if line.startswith("runs/") and ":" in line and not line.startswith("runs/bench-quick/%"):
            target, _, deps = line.partition(":")
            graph[target.strip()] += [d for d in deps.split() if d.startswith("runs/")]
    return graph


def critical_path(rows: dict[str, dict], graph: dict[str, list[str]]) -> list[str]:
    # an unfinished run: from the target that finished last
    path, target = [], FINAL if FINAL in rows else max(rows, key=lambda t: rows[t]["end"])
    while target in rows:
        path.append(target)
        timed = [d for d in graph.get(target, []) if d in rows]
        if not timed:
            break
        target = max(timed, key=lambda d: rows[d]["end"])
    return path[::-1]


def summary(rows: dict[str, dict], graph) -> dict:
    first = min(r["start"] for r in rows.values())
    last = max(r["end"] for r in rows.values())
    path = critical_path(rows, graph)
    return {"span_s": last - first, "cpu_s": sum(r["cpu"] for r in rows.values()),
            "critical_path": path,
            "critical_path_wall_s": sum(rows[t]["wall"] for t in path),
            "targets": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path)
    parser.add_argument("--other", type=Path, help="a second run's log, shown beside")
    parser.add_argument("--dir", type=Path, default=ROOT, help="the checkout that ran it")
    parser.add_argument("--json", type=Path, help="write the figures here too")
    args = parser.parse_args()
    graph = prerequisites(args.dir)
    runs = [summary(read_log(args.log), graph)]
    if args.other:
        runs.append(summary(read_log(args.other), graph))
    targets = sorted(runs[0]["targets"], key=lambda t: -runs[0]["targets"][t]["cpu"])
    head = "| target | wall s | cpu s |" + (" warm wall s | warm cpu s |" if args.other else "")
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for t in targets:
        cells = []
        for run in runs:
            r = run["targets"].get(t)
            cells += [f"{r['wall']:.1f}", f"{r['cpu']:.1f}"] if r else ["-", "-"]
        print(f"| {t} | " + " | ".join(cells) + " |")
    for name, run in zip(("first", "other"), runs, strict=False):
        print(f"{name}: chain span {run['span_s']:.0f} s, cpu {run['cpu_s']:.0f} s "
              f"(busy cores {run['cpu_s'] / run['span_s']:.2f}); critical path "
              f"{run['critical_path_wall_s']:.0f} s: " + " -> ".join(run["critical_path"]))
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
