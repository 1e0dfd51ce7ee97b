"""Grounding from pixels against grounding from states, on the same replays. Run on demand,
not as a test:

    python benchmarks/pixels.py nav --modes 3 4 5 --seeds 0 1 2 3 4 --out bench/pixels.json
    python benchmarks/pixels.py table --out bench/pixels.json      # the docs' table
    python benchmarks/pixels.py render                             # rendering time per 1000 images

Every row is ``modeground run nav --modes K --seed S --observations image`` at its
defaults; the run trains the state classifier beside the CNN on the same replays (its
``states`` ablation), so each row compares the two on one set of labels. Rows are
written atomically after each run, and rows already in --out are skipped, so an
interrupted benchmark resumes. A row's wall time and peak memory are the whole run's,
measured from outside it (``/usr/bin/time``'s maximum resident set).
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from modeground.io import write_json_atomic


def _rows(out: Path) -> list[dict]:
    return json.loads(out.read_text()) if out.is_file() else []


def nav(args) -> None:
    rows = _rows(args.out)
    done = {(r["modes"], r["seed"]) for r in rows}
    for modes in args.modes:
        for seed in args.seeds:
            if (modes, seed) in done:
                continue
            run_dir = args.out.parent / f"pixels_{modes}_{seed}"
            started = time.perf_counter()
            cmd = ["/usr/bin/time", "-v", "modeground", "run", "nav", "--modes", str(modes), "--seed", str(seed),
                   "--observations", "image", "--out", str(run_dir)]
            done_run = subprocess.run(cmd, check=True, capture_output=True, text=True)
            peak_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", done_run.stderr).group(1))
            res = json.loads((run_dir / "results.json").read_text())
            states = res["ablations"]["states"]
            rows.append({"modes": modes, "seed": seed, "image_overlap": res["mode_overlap"],
                         "image_miou": res["mode_miou"], "image_label_accuracy": res["label_accuracy"],
                         "state_overlap": states["mode_overlap"], "state_miou": states["mode_miou"],
                         "state_label_accuracy": states["label_accuracy"], "replays": res["replays"],
                         "oracle_calls": res["oracle_calls"], "image_train_seconds": res["train_seconds"],
                         "state_train_seconds": states["train_seconds"],
                         "run_seconds": time.perf_counter() - started, "peak_memory_mb": peak_kb / 1024})
            write_json_atomic(args.out, rows)
            print(json.dumps(rows[-1]), flush=True)


def table(args) -> None:
    rows = _rows(args.out)
    print("| modes | pixels: overlap, median (min) | pixels: mIoU, median (min) | states: overlap | states: mIoU "
          "| CNN training s | peak MB | seeds |")
    print("|---|---|---|---|---|---|---|---|")
    for modes in sorted({r["modes"] for r in rows}):
        cell = [r for r in rows if r["modes"] == modes]

        def stat(key: str) -> str:
            values = [r[key] for r in cell]
            return f"{statistics.median(values):.3f} ({min(values):.3f})"

        seconds = [r["image_train_seconds"] for r in cell]
        memory = max(r["peak_memory_mb"] for r in cell)
        print(f"| {modes} | {stat('image_overlap')} | {stat('image_miou')} | {stat('state_overlap')} | "
              f"{stat('state_miou')} | {min(seconds):.0f}-{max(seconds):.0f} | {memory:.0f} | "
              f"{','.join(str(r['seed']) for r in cell)} |")


def render(args) -> None:
    from modeground.domains.nav.generator import generate_task
    from modeground.domains.nav.render import TopDownCamera

    camera = TopDownCamera(generate_task(5, 0), size=args.size)
    states = np.random.default_rng(0).uniform(-8, 8, (args.images, 2))
    camera.render(states[:1000])  # warm-up
    started = time.perf_counter()
    camera.render(states)
    seconds = time.perf_counter() - started
    print(json.dumps({"images": args.images, "size": args.size, "ms_per_1000": 1000 * seconds / args.images * 1000}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("nav")
    p.add_argument("--modes", type=int, nargs="+", default=[3, 4, 5])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(fn=nav)
    p = sub.add_parser("table")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(fn=table)
    p = sub.add_parser("render")
    p.add_argument("--images", type=int, default=100_000)
    p.add_argument("--size", type=int, default=64)
    p.set_defaults(fn=render)
    args = parser.parse_args()
    args.fn(args)


if __name__ == "__main__":
    main()
