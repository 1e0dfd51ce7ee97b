"""The paper's Table 1 on generated 2D tasks: BC, GLiDE+BC and GLiDE+Planning, with and
without external perturbations, 1000 episodes x 10 training seeds each. Run on demand:

    python benchmarks/nav_policies.py run --modes 3 4 5 --seeds 0 --out bench/policies.json
    python benchmarks/nav_policies.py table --out bench/policies.json

For each (modes, task seed) it trains the grounding classifier with `modeground run nav`
(skipped when the run directory already has a model) and then times the policy part
alone: training 10 seeds of each policy and the 60,000 episodes. Rows already in --out
are skipped, so an interrupted benchmark resumes.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import time
from pathlib import Path

from modeground.data import TrajectorySet
from modeground.domains.nav.policies import METHODS, PolicyEvalConfig, evaluate_policies
from modeground.domains.nav.task import PolygonTask
from modeground.grounding.fit import load_segmenter
from modeground.io import write_json_atomic

NAMES = {"bc": "BC", "glide_bc": "GLiDE+BC", "glide_planning": "GLiDE+Planning"}


def run(args) -> None:
    rows = json.loads(args.out.read_text()) if args.out.is_file() else []
    done = {(r["modes"], r["seed"]) for r in rows}
    for modes in args.modes:
        for seed in args.seeds:
            if (modes, seed) in done:
                continue
            run_dir = args.out.parent / f"run_{modes}_{seed}"
            if not (run_dir / "model" / "model.json").is_file():
                subprocess.run(["modeground", "run", "nav", "--modes", str(modes), "--seed", str(seed),
                                "--out", str(run_dir)], check=True, capture_output=True)
            task = PolygonTask.load(run_dir / "task.json")
            model, spec = load_segmenter(run_dir / "model")
            demos = TrajectorySet.load(run_dir / "demos.npz").states
            grounding = json.loads((run_dir / "results.json").read_text())
            config = PolicyEvalConfig(episodes=args.episodes, seeds=args.policy_seeds)
            started = time.perf_counter()
            block, _ = evaluate_policies(task, model, spec, demos, config, seed=seed)
            seconds = time.perf_counter() - started
            rows.append({"modes": modes, "seed": seed, "mode_overlap": grounding["mode_overlap"],
                         "policy_seconds": seconds, "peak_memory_mb": _peak_mb(),
                         **{name: {k: block[name][k] for k in ("success", "success_perturbed", "stderr",
                                                               "stderr_perturbed", "episodes", "seeds",
                                                               "train_seconds", "rollout_seconds")}
                            for name in METHODS}})
            write_json_atomic(args.out, rows)
            print(json.dumps(rows[-1]), flush=True)
    table(args)


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def table(args) -> None:
    """Markdown: the paper's layout (methods x K modes, mean over task seeds), then per task."""
    rows = json.loads(args.out.read_text())
    modes = sorted({r["modes"] for r in rows})
    print("| method | " + " | ".join(f"{k} modes | {k} modes, perturbed" for k in modes) + " |")
    print("|---" * (1 + 2 * len(modes)) + "|")
    for name in METHODS:
        cells = []
        for k in modes:
            sel = [r[name] for r in rows if r["modes"] == k]
            cells += [f"{statistics.mean(b['success'] for b in sel):.3f}",
                      f"{statistics.mean(b['success_perturbed'] for b in sel):.3f}"]
        print(f"| {NAMES[name]} | " + " | ".join(cells) + " |")
    print()
    print("| modes | seed | overlap | " + " | ".join(f"{NAMES[n]} | {NAMES[n]}, pert." for n in METHODS)
          + " | policy s | peak MB |")
    print("|---" * (5 + 2 * len(METHODS)) + "|")
    for r in sorted(rows, key=lambda r: (r["modes"], r["seed"])):
        cells = [f"{r[n][key]:.3f} ± {r[n]['stderr' + key[7:]]:.3f}" for n in METHODS
                 for key in ("success", "success_perturbed")]
        print(f"| {r['modes']} | {r['seed']} | {r['mode_overlap']:.3f} | " + " | ".join(cells)
              + f" | {r['policy_seconds']:.0f} | {r['peak_memory_mb']:.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["run", "table"])
    parser.add_argument("--modes", type=int, nargs="+", default=[3, 4, 5])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--policy-seeds", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("bench/policies.json"))
    args = parser.parse_args()
    {"run": run, "table": table}[args.command](args)


if __name__ == "__main__":
    main()
