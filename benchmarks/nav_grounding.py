"""Grounding quality and speed on 2D navigation: generated tasks over seeds, and the
paper authors' released tasks.  Run on demand, not as a test:

    python benchmarks/nav_grounding.py generated --modes 3 4 5 --seeds 0 1 2 3 4 --out bench/generated.json
    python benchmarks/nav_grounding.py generated --observations image --out bench/pixels.json   # from pixels
    python benchmarks/nav_grounding.py pixels --generated bench/pixels.json   # docs/pixels.md's table
    python benchmarks/nav_grounding.py render-speed   # top-down images per second
    python benchmarks/nav_grounding.py reference --out bench/reference.json
    python benchmarks/nav_grounding.py augment
    python benchmarks/nav_grounding.py train-speed   # distinct-state batches against plain ones
    python benchmarks/nav_grounding.py versions --baseline REV   # run nav: commit REV against the working tree
    python benchmarks/nav_grounding.py table      # the tables of history/nav-measurements.md

Each row is measured in this process; results are written atomically after every row,
and rows already in --out are skipped, so an interrupted benchmark resumes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from modeground.domains.nav.demos import scripted_demos
from modeground.domains.nav.domain import augment
from modeground.domains.nav.generator import generate_task
from modeground.io import write_json_atomic

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "glide-official"


def _rows(out: Path) -> list[dict]:
    return json.loads(out.read_text()) if out.is_file() else []


def generated(args) -> None:
    rows = _rows(args.out)
    done = {(r["modes"], r["seed"]) for r in rows}
    for modes in args.modes:
        for seed in args.seeds:
            if (modes, seed) in done:
                continue
            run_dir = args.out.parent / f"run_{modes}_{seed}{'' if args.observations == 'state' else '_image'}"
            started = time.perf_counter()
            cmd = ["modeground", "run", "nav", "--modes", str(modes), "--seed", str(seed),
                   "--observations", args.observations, "--out", str(run_dir)]
            subprocess.run(cmd, check=True, capture_output=True)
            wall = time.perf_counter() - started
            res = json.loads((run_dir / "results.json").read_text())
            # a run on images trains the state classifier beside the CNN: its 'states' ablation
            states = {f"state_{k}": v for k, v in res.get("ablations", {}).get("states", {}).items()}
            rows.append({"modes": modes, "seed": seed, "mode_overlap": res["mode_overlap"], "mode_miou": res["mode_miou"],
                         "label_accuracy": res["label_accuracy"], "train_seconds": res["train_seconds"],
                         "refine_seconds": res.get("refine_seconds", 0.0), "run_seconds": wall,
                         "peak_memory_mb": res["peak_memory_mb"], "oracle_calls": res.get("oracle_calls"),
                         "replays": res["replays"], **states})
            write_json_atomic(args.out, rows)
            print(json.dumps(rows[-1]), flush=True)
    for modes in args.modes:
        sel = [r for r in rows if r["modes"] == modes]
        print(f"{modes} modes: median overlap {statistics.median(r['mode_overlap'] for r in sel):.3f} "
              f"(min {min(r['mode_overlap'] for r in sel):.3f}), median mIoU "
              f"{statistics.median(r['mode_miou'] for r in sel):.3f} (min {min(r['mode_miou'] for r in sel):.3f})")


def pixels(args) -> None:
    """docs/pixels.md's table from a ``generated --observations image`` file: the CNN and
    the state classifier trained beside it on the same replays."""
    rows = _rows(args.generated)
    print("| modes | pixels: overlap, median (min) | pixels: mIoU | states: overlap | states: mIoU "
          "| CNN training s | run s | peak MB | seeds |\n|---|---|---|---|---|---|---|---|---|")
    for modes in sorted({r["modes"] for r in rows}):
        cell = [r for r in rows if r["modes"] == modes]

        def stat(key: str) -> str:
            return f"{statistics.median(r[key] for r in cell):.3f} ({min(r[key] for r in cell):.3f})"

        seconds, wall = [r["train_seconds"] for r in cell], [r["run_seconds"] for r in cell]
        print(f"| {modes} | {stat('mode_overlap')} | {stat('mode_miou')} | {stat('state_mode_overlap')} | "
              f"{stat('state_mode_miou')} | {min(seconds):.0f}-{max(seconds):.0f} | {min(wall):.0f}-{max(wall):.0f} "
              f"| {max(r['peak_memory_mb'] for r in cell):.0f} | {', '.join(str(r['seed']) for r in cell)} |")


def render_speed(args) -> None:
    """Milliseconds per 1000 top-down 64 x 64 images, rendered 100,000 at a time."""
    from modeground.domains.nav.render import TopDownCamera

    camera = TopDownCamera(generate_task(5, 0))
    states = np.random.default_rng(0).uniform(-8, 8, (100_000, 2))
    camera.render(states[:1000])  # warm-up
    started = time.perf_counter()
    camera.render(states)
    print(f"{(time.perf_counter() - started) * 10:.1f} ms per 1000 images of {camera.shape}")


def reference(args) -> None:
    rows = _rows(args.out)
    done = {r["task"] for r in rows}
    for name in ("polygon_2", "polygon_3", "polygon_4"):
        if name in done:
            continue
        root = REFERENCE / name
        model = args.out.parent / f"ref_{name}"
        train = subprocess.run(["modeground", "train", "--task", str(root / "task.json"), "--data",
                                str(root / "data.npz"), "--seed", "0", "--out", str(model)],
                               check=True, capture_output=True, text=True)
        ev = subprocess.run(["modeground", "evaluate", "--task", str(root / "task.json"), "--model", str(model)],
                            check=True, capture_output=True, text=True)
        rows.append({"task": name, **json.loads(ev.stdout), "train_seconds": json.loads(train.stdout)["train_seconds"]})
        write_json_atomic(args.out, rows)
        print(json.dumps(rows[-1]), flush=True)


def augment_speed(args) -> None:
    """1000 labelled perturbed trajectories (T = 100), per perturbation kind."""
    for modes in (3, 5):
        task = generate_task(modes, 0)
        demos = scripted_demos(task, 6, seed=0)
        for kind in ("detour", "impulse", "mixed"):
            times = []
            for repeat in range(5):
                started = time.perf_counter()
                _, report = augment(task, demos, 500, 500, seed=repeat, kind=kind)
                times.append(time.perf_counter() - started)
            print(f"{modes} modes {kind}: median {statistics.median(times):.3f} s per 1000 "
                  f"(raw success {report.raw_success_fraction:.2f})")


def train_speed(args) -> None:
    """Seconds per training step of the race (8 hypotheses) and after it (1), with the
    classifier run once per distinct state of a batch (the trainer) against once per
    step (plain), in this process on the same batches."""
    import torch

    from modeground.grounding.losses import total_loss
    from modeground.grounding.train import TrainConfig, Trainer

    task = generate_task(5, 0)
    data, _ = augment(task, scripted_demos(task, 6, seed=0), 500, 500, seed=0)
    states = torch.from_numpy(data.states)
    for heads in (8, 1):
        trainer = Trainer(data, task.spec().feasibility_matrix(), TrainConfig(hypotheses=heads))
        batch = trainer.data
        ways = {"distinct": lambda index: batch.log_beliefs(trainer.model, index),
                "plain": lambda index: torch.log_softmax(trainer.model(states[index]), -1)}
        seconds = {}
        for name, log_beliefs in ways.items():
            times = []
            for step in range(60):
                index = torch.randperm(len(batch), generator=torch.Generator().manual_seed(step))[:100]
                started = time.perf_counter()
                loss = total_loss(log_beliefs(index), trainer.feasibility, batch.mask[index], batch.success[index],
                                  batch.lengths[index], trainer.config.weights)["total"].sum()
                trainer.optimizer.zero_grad()
                loss.backward()
                trainer.optimizer.step()
                times.append(time.perf_counter() - started)
            seconds[name] = statistics.median(times[10:])
        print(f"{heads} hypotheses: distinct {seconds['distinct'] * 1000:.1f} ms, plain {seconds['plain'] * 1000:.1f} ms "
              f"per step of 100 trajectories: {seconds['plain'] / seconds['distinct']:.2f}x")


def versions(args) -> None:
    """``run nav`` with commit ``--baseline``'s ``src`` and with the working tree's,
    alternating per seed so that both see the same hour of the machine: training seconds,
    their ratio, and whether the two give the same overlap and mIoU."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(root), "archive", args.baseline, "src"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        trees = {"baseline": Path(tmp) / "src", "working": root / "src"}
        for seed in args.seeds:
            results = {}
            for name, src in trees.items():
                run_dir = Path(tmp) / f"{name}_{args.modes}_{seed}"
                env = {**os.environ, "PYTHONPATH": str(src)}
                subprocess.run([sys.executable, "-m", "modeground", "run", "nav", "--modes", str(args.modes), "--seed",
                                str(seed), "--out", str(run_dir)], check=True, capture_output=True, env=env)
                results[name] = json.loads((run_dir / "results.json").read_text())
            base, work = results["baseline"], results["working"]
            same = all(base[k] == work[k] for k in ("mode_overlap", "mode_miou"))
            print(f"{args.modes} modes seed {seed}: train {base['train_seconds']:.1f} s ({args.baseline}) against "
                  f"{work['train_seconds']:.1f} s (working tree), ratio {work['train_seconds'] / base['train_seconds']:.2f}; "
                  f"overlap / mIoU {'identical' if same else 'DIFFER'}: {work['mode_overlap']:.4f} / {work['mode_miou']:.4f}"
                  + ("" if same else f" against {base['mode_overlap']:.4f} / {base['mode_miou']:.4f}"), flush=True)


def table(args) -> None:
    """The tables of history/nav-measurements.md, in Markdown, from the files the other commands wrote."""
    print("| task | overlap | mIoU | train s |\n|---|---|---|---|")
    for r in _rows(args.reference):
        print(f"| {r['task']} | {r['mode_overlap']:.3f} | {r['mode_miou']:.3f} | {r['train_seconds']:.0f} |")
    print("\n| modes | seed | overlap | mIoU | label acc. | train s (refine) | run s | peak MB |\n"
          "|---|---|---|---|---|---|---|---|")
    rows = _rows(args.generated)
    for r in rows:
        print(f"| {r['modes']} | {r['seed']} | {r['mode_overlap']:.3f} | {r['mode_miou']:.3f} | {r['label_accuracy']:.3f} "
              f"| {r['train_seconds']:.0f} ({r.get('refine_seconds', 0.0):.0f}) | {r['run_seconds']:.0f} "
              f"| {r['peak_memory_mb']:.0f} |")
    for modes in sorted({r["modes"] for r in rows}):
        sel = [r for r in rows if r["modes"] == modes]
        print(f"| {modes} | median | {statistics.median(r['mode_overlap'] for r in sel):.3f} "
              f"| {statistics.median(r['mode_miou'] for r in sel):.3f} | | | | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    g = sub.add_parser("generated")
    g.add_argument("--modes", type=int, nargs="+", default=[3, 4, 5])
    g.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    g.add_argument("--out", type=Path, default=Path("bench/generated.json"))
    g.add_argument("--observations", choices=("state", "image"), default="state")
    p = sub.add_parser("pixels")
    p.add_argument("--generated", type=Path, default=Path("bench/pixels.json"))
    sub.add_parser("render-speed")
    r = sub.add_parser("reference")
    r.add_argument("--out", type=Path, default=Path("bench/reference.json"))
    sub.add_parser("augment")
    sub.add_parser("train-speed")
    v = sub.add_parser("versions")
    v.add_argument("--baseline", required=True, help="a git revision")
    v.add_argument("--modes", type=int, default=5)
    v.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    t = sub.add_parser("table")
    t.add_argument("--reference", type=Path, default=Path("bench/reference.json"))
    t.add_argument("--generated", type=Path, default=Path("bench/generated.json"))
    args = parser.parse_args()
    {"generated": generated, "reference": reference, "augment": augment_speed, "train-speed": train_speed,
     "versions": versions, "table": table, "pixels": pixels, "render-speed": render_speed}[args.what](args)


if __name__ == "__main__":
    sys.exit(main())
