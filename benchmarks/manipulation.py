"""Manipulation benchmarks (the [robosuite] extra). Run on demand, not as a test:

    python benchmarks/manipulation.py table --tasks lift can square --out bench/robosuite.json
    python benchmarks/manipulation.py table --observations image --tasks lift can --out bench/pixels.json
    python benchmarks/manipulation.py pixels --out bench/pixels.json   # docs/pixels.md's robosuite table
    python benchmarks/manipulation.py throughput --task lift --replays 40
    python benchmarks/manipulation.py show --out bench/robosuite.json   # the README's Table 2
    python benchmarks/manipulation.py step --run bench/robosuite_square_0
    python benchmarks/manipulation.py image-step --run bench/robosuite_can_image_0
    python benchmarks/manipulation.py retrain --run bench/robosuite_square_0 --out bench/retrain/square_0_d5 \
        --set weights.dynamics=5.0 [--extra more_replays.hdf5] [--seed S]

``table`` runs ``modeground run robosuite`` per task (defaults: 10 demos, 200 replays,
2 workers) into bench/robosuite_<task>_<seed>/ (``robosuite_<task>_<observations>_<seed>``
from images or masks) and records its results and wall time; rows already in --out are
skipped. ``pixels`` shows the image and mask rows beside the state classifier trained on
the same replays. ``throughput`` compares, in one process, the step rate of
one simulator with that of the worker pool. ``step`` times, in one process, the forward
and backward pass of one race batch's losses (all hypotheses; the outcome loss, the prior
and the optimizer step left out) on a run directory's demos and replays, with and without
the dynamics loss: psi's share of training. ``image-step`` times one CNN training step
on an image or mask run's frame file, with this process's peak memory. ``retrain`` trains GLiDE alone on a run
directory's demos, replays and, where the run made them, push releases (plus ``--extra``
files in the same layout) with ``--set`` changes to the run's training settings (those
of its push releases), and appends its accuracy and
per-sample confusion to ``--log``: how the levers of history/manipulation-measurements.md
were measured.
"""

from __future__ import annotations

import argparse
import ast
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from modeground.domains.robosuite.domain import ABLATIONS
from modeground.io import write_json_atomic

METHODS = ("GLiDE", *ABLATIONS)


def table(args) -> None:
    rows = json.loads(args.out.read_text()) if args.out.is_file() else []
    seen = args.observations
    for task in args.tasks:
        if any(r["task"] == task and r["seed"] == args.seed and r.get("observations", "state") == seen for r in rows):
            continue
        run = args.out.parent / (f"robosuite_{task}_{args.seed}" if seen == "state" else
                                 f"robosuite_{task}_{seen}_{args.seed}")
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "modeground", "run", "robosuite", "--task", task, "--seed",
                        str(args.seed), "--replays", str(args.replays), "--workers", str(args.workers),
                        "--observations", seen, "--out", str(run)], check=True)
        results = json.loads((run / "results.json").read_text())
        rows.append({**results, "wall_seconds": time.perf_counter() - started})
        write_json_atomic(args.out, rows)
    pixels(args) if seen != "state" else show(args)


def pixels(args) -> None:
    """One line per image or mask run: its CNN's mode accuracy beside the state classifier's
    and k-means' on the same replays, and what the run cost."""
    rows = sorted((r for r in json.loads(args.out.read_text()) if r.get("observations", "state") != "state"),
                  key=lambda r: (r["task"], r["observations"], r["seed"]))
    print("| Task | Seed | Reads | CNN | States | k-means | Rendering (s / 1000 images) | CNN training | "
          "Whole run | Peak: run process / with its workers |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        a = r["ablations"]
        print(f"| {r['task']} | {r['seed']} | {r['observations']} | {r['mode_accuracy']:.3f} | "
              f"{a['states']['mode_accuracy']:.3f} | {a['kmeans']['mode_accuracy']:.3f} | "
              f"{r.get('rendered_images', 0)} images, {_amount(r, 'render_seconds_per_1000', 's')} | "
              f"{_amount(r, 'train_seconds', 's')} | {_amount(r, 'wall_seconds', 's')} | "
              f"{_amount(r, 'peak_memory_mb', 'MB')} / {_amount(r, 'peak_memory_with_workers_mb', 'MB')} |")


def show(args) -> None:
    """The table with one cell per task, its seeds' accuracies joined by " / " in seed order."""
    rows = sorted(json.loads(args.out.read_text()), key=lambda r: (r["task"], r["seed"]))
    tasks = [t for t in ("can", "lift", "square") if any(r["task"] == t for r in rows)]
    print("| Method | " + " | ".join(t.capitalize() for t in tasks) + " |")
    print("|---|" + "---|" * len(tasks))
    for method in METHODS:
        cells = [" / ".join(_accuracy(r, method) for r in rows if r["task"] == t) for t in tasks]
        print(f"| {method} | " + " | ".join(cells) + " |")
    for r in rows:
        replays = f"{r['replays']} replays in {_amount(r, 'replay_seconds', 's')}"
        if r.get("replay_seconds"):
            replays += f" ({60 * r['replays'] / r['replay_seconds']:.1f}/min)"
        print(f"{r['task']} seed {r['seed']}: {replays}, {r['replay_success_fraction']:.0%} successful, "
              f"training {_amount(r, 'train_seconds', 's')}, whole run {_amount(r, 'wall_seconds', 's')}, "
              f"peak {_amount(r, 'peak_memory_mb', 'MB')}")


def _amount(row: dict, key: str, unit: str) -> str:
    """``row[key]`` rounded, with its unit; "-" where the row lacks it (one built from a
    run's results.json rather than by ``table``, which adds ``wall_seconds``)."""
    return f"{row[key]:.0f} {unit}" if row.get(key) is not None else "-"


def _accuracy(row: dict, method: str) -> str:
    """The cell of one run; "-" for an ablation its version did not have."""
    if method == "GLiDE":
        return f"{row['mode_accuracy']:.3f}"
    return f"{row['ablations'][method]['mode_accuracy']:.3f}" if method in row["ablations"] else "-"


def throughput(args) -> None:
    import numpy as np

    from modeground.domains.robosuite.domain import RobosuiteDomain, RobosuiteSettings
    from modeground.domains.robosuite.scripted import scripted_demo
    from modeground.execute import Executor, replay_to_file

    domain = RobosuiteDomain(RobosuiteSettings(task=args.task))
    demos = [scripted_demo(domain.sim, seed) for seed in range(4)]
    draws = domain.draw_replays(demos, args.replays, np.random.default_rng(0))
    rates, steady = {}, {}
    for workers in (1, args.workers):
        out = Path(f"bench/throughput_{args.task}_{workers}.hdf5")
        out.unlink(missing_ok=True)
        finished: list[tuple[float, int]] = []  # (when, steps) per part of replays, in plan order
        started = time.perf_counter()
        episodes = replay_to_file(domain, demos, draws, out, Executor(workers), part_size=args.part_size,
                                  progress=lambda part: finished.append((time.perf_counter(), sum(map(len, part)))))
        seconds = time.perf_counter() - started
        steps = sum(len(e) for e in episodes)
        rates[workers] = steps / seconds
        # after the first `workers` parts, once every worker has started
        later = finished[workers:]
        steady[workers] = sum(n for _, n in later) / (finished[-1][0] - finished[workers - 1][0])
        print(f"{workers} worker(s): {args.replays} replays, {steps} steps in {seconds:.1f} s: "
              f"{60 * args.replays / seconds:.1f} replays/min, {steps / seconds:.0f} steps/s "
              f"({steady[workers]:.0f} steps/s after the first {workers})")
    print(f"pool / (one simulator x {args.workers}) = {rates[args.workers] / (args.workers * rates[1]):.2f}, "
          f"start-up left out {steady[args.workers] / (args.workers * steady[1]):.2f}")


def step(args) -> None:
    import torch

    from modeground.domains.robosuite.dataset import load_episodes, to_trajectory_set
    from modeground.domains.robosuite.tasks import get_task
    from modeground.grounding.train import Trainer
    from modeground.manipulation.grounding import manipulation_train_config
    from modeground.spec import TaskSpec

    task = get_task(json.loads((args.run / "config.json").read_text())["domain_settings"]["task"])
    spec = TaskSpec.load(args.run / "spec.json")
    episodes = load_episodes(task, args.run / "demos.hdf5") + load_episodes(task, args.run / "replays.hdf5")
    data = to_trajectory_set(task, episodes).select_features(spec.features)
    config = manipulation_train_config()
    trainer = Trainer(data, spec.feasibility_matrix(), config)
    batch = torch.arange(config.batch_size)

    def seconds(dynamics) -> float:
        def once():
            trainer.optimizer.zero_grad()
            trainer.data.losses(trainer.model, trainer.feasibility, config.weights, batch, dynamics,
                                config.failures_keep_final)["total"].sum().backward()
        once()  # warm-up
        started = time.perf_counter()
        for _ in range(args.repeats):
            once()
        return (time.perf_counter() - started) / args.repeats

    without, with_psi = seconds(None), seconds(trainer.dynamics)
    print(f"{task.name}: {len(data)} trajectories, {config.hypotheses} hypotheses, batch {config.batch_size}, "
          f"{torch.get_num_threads()} threads: step {1000 * without:.0f} ms without psi, "
          f"{1000 * with_psi:.0f} ms with it ({with_psi / without:.2f}x)")


def image_step(args) -> None:
    """One CNN training step (the race's losses on the first 50 trajectories, backward
    included) on an image or mask run's demos, replays and frame file: its time and this
    process's peak memory after set-up and after the steps."""
    import resource

    import torch

    from modeground.domains.robosuite.domain import RobosuiteDomain, RobosuiteSettings
    from modeground.grounding.fit import training_with_camera
    from modeground.grounding.train import Trainer
    from modeground.spec import TaskSpec

    saved = json.loads((args.run / "config.json").read_text())
    settings, encoder = saved["domain_settings"], saved["train"]["image_encoder"]
    domain = RobosuiteDomain(RobosuiteSettings(task=settings["task"], observations=settings["observations"]))
    data = domain.trajectories(domain.load_records(args.run / "demos.hdf5") +
                               domain.load_records(args.run / "replays.hdf5"))
    spec = TaskSpec.load(args.run / "spec.json")
    camera = domain.camera()
    config = training_with_camera(domain.run_config(settings["task"], observations=settings["observations"],
                                                    image_encoder=encoder).train,
                                  spec, camera)
    trainer = Trainer(data, spec.feasibility_matrix(), config, camera=camera, frames=args.run / "model" / "frames.h5")
    peak = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # noqa: E731
    set_up, times = peak(), []
    for _ in range(args.repeats):
        started = time.perf_counter()
        trainer.optimizer.zero_grad()
        trainer._losses(config.weights, torch.arange(50))["total"].sum().backward()
        times.append(time.perf_counter() - started)
    print(json.dumps({"run": str(args.run), "set_up_peak_mb": round(set_up), "peak_mb": round(peak()),
                      "step_seconds": [round(t, 2) for t in times]}))


def retrain(args) -> None:
    import numpy as np

    from modeground.domains.robosuite.dataset import load_episodes, to_trajectory_set, true_modes
    from modeground.domains.robosuite.sim import ManipulationSim
    from modeground.domains.robosuite.tasks import get_task
    from modeground.grounding.fit import fit_grounding
    from modeground.manipulation.grounding import manipulation_train_config
    from modeground.metrics import mode_accuracy
    from modeground.spec import TaskSpec

    run_config = json.loads((args.run / "config.json").read_text())
    task = get_task(run_config["domain_settings"]["task"])
    sim = ManipulationSim(task)
    spec = TaskSpec.load(args.run / "spec.json")
    demos = load_episodes(task, args.run / "demos.hdf5")
    push = run_config["domain_settings"]["probes"]["push_releases"]  # the run's own, trained on as the run loop does
    files = [args.run / "replays.hdf5", *([args.run / "probes" / "push_release.hdf5"] if push else []), *args.extra]
    replays = [e for f in files for e in load_episodes(task, f)]
    seed = run_config["seed"] if args.seed is None else args.seed
    config = _with_settings(replace(manipulation_train_config(push), seed=seed), args.set)
    started = time.perf_counter()
    model, summary = fit_grounding(spec, to_trajectory_set(task, demos + replays), config, args.out, resume=True)
    demo_set = to_trajectory_set(task, demos).select_features(spec.features)
    predicted, truth = model.model.predict(demo_set.states), true_modes(task, sim.scene, demos)
    confusion = np.zeros((task.num_modes, task.num_modes), dtype=int)  # rows: the appendix's modes
    np.add.at(confusion, (truth[demo_set.mask], predicted[demo_set.mask]), 1)
    row = {"run": str(args.run), "out": str(args.out), "seed": seed, "set": args.set,
           "extra": [str(f) for f in args.extra], "replays": len(replays),
           "mode_accuracy": round(mode_accuracy(predicted, truth, demo_set.lengths), 4),
           "confusion": confusion.tolist(), "final_loss": summary["final_losses"]["total"],
           "restarts": summary.get("restarts"), "kept_restart": summary.get("kept_restart"),
           "seconds": round(time.perf_counter() - started, 1)}
    print(json.dumps(row))
    rows = json.loads(args.log.read_text()) if args.log.is_file() else []
    write_json_atomic(args.log, [*rows, row])


def _with_settings(config, settings: list[str]):
    """``config`` with each ``field=value`` (``weights.field=value`` for a loss weight)
    set; values are Python literals."""
    for setting in settings:
        name, _, text = setting.partition("=")
        value = ast.literal_eval(text)
        if name.startswith("weights."):
            config = replace(config, weights=replace(config.weights, **{name[len("weights."):]: value}))
        else:
            config = replace(config, **{name: value})
    return config


def main() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("table")
    t.add_argument("--tasks", nargs="+", default=["lift", "can", "square"])
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--replays", type=int, default=200)
    t.add_argument("--workers", type=int, default=2)
    t.add_argument("--observations", default="state", choices=["state", "image", "mask"])
    t.add_argument("--out", type=Path, default=Path("bench/robosuite.json"))
    s = sub.add_parser("show")
    s.add_argument("--out", type=Path, default=Path("bench/robosuite.json"))
    x = sub.add_parser("pixels")
    x.add_argument("--out", type=Path, default=Path("bench/pixels.json"))
    p = sub.add_parser("throughput")
    p.add_argument("--task", default="lift")
    p.add_argument("--replays", type=int, default=40)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--part-size", type=int, default=4)
    r = sub.add_parser("step")
    r.add_argument("--run", type=Path, required=True)
    r.add_argument("--repeats", type=int, default=5)
    i = sub.add_parser("image-step")
    i.add_argument("--run", type=Path, required=True)
    i.add_argument("--repeats", type=int, default=3)
    g = sub.add_parser("retrain")
    g.add_argument("--run", type=Path, required=True)
    g.add_argument("--out", type=Path, required=True, help="the model's folder (resumable)")
    g.add_argument("--seed", type=int, default=None, help="training seed (default: the run's)")
    g.add_argument("--set", nargs="*", default=[], help="field=value or weights.field=value")
    g.add_argument("--extra", nargs="*", type=Path, default=[], help="more replay files, same layout")
    g.add_argument("--log", type=Path, default=Path("bench/retrain.json"))
    args = parser.parse_args()
    {"table": table, "show": show, "pixels": pixels, "throughput": throughput, "step": step,
     "image-step": image_step, "retrain": retrain}[args.command](args)


if __name__ == "__main__":
    main()
