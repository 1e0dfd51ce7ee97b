"""The paper's Table 3 on robosuite (the [robosuite] extra). Run on demand, not as a test:

    python benchmarks/robosuite_policies.py table --tasks lift can square --episodes 50 --policy-seeds 3 \
        --out bench/policies.json
    python benchmarks/robosuite_policies.py show --out bench/policies.json
    python benchmarks/robosuite_policies.py steprate --task lift
    python benchmarks/robosuite_policies.py variants --run RUN --setting perturbed --episodes 20 \
        --variant '{"method": "bc"}' '{"conditioning": "input"}' --log bench/variants.jsonl

``table`` runs ``modeground run robosuite --policies`` per task into bench/robosuite_<task>_<seed>/
(the folder ``benchmarks/manipulation.py table`` makes: a grounding already there is
reused, the policies are added) and records the ``policies`` block, the wall time and the
simulator's bare step rate; ``show`` prints the table beside the paper's; ``steprate``
times bare simulator steps in one process, what rollout throughput is compared with;
``variants`` plays one setting of a ``run robosuite`` folder (its grounding, and
``--policy-demos`` policy demonstrations made once and kept under ``RUN/policies/variants/``)
for policy settings other than the defaults: each variant is JSON, ``method`` (default
glide_bc) and fields of ``ActionBCConfig`` (``bc``: of its ``BCConfig``), set over
``ActionBCConfig``'s own defaults (split, chunk 1: the paper's form), not the task's, and
prints (and logs) its success, events, failures and seconds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from modeground.io import write_json_atomic

PAPER = {"can": {"bc": (0.93, 0.20), "glide_bc": (0.85, 0.40)}, "lift": {"bc": (0.99, 0.18), "glide_bc": (0.99, 0.39)},
         "square": {"bc": (0.38, 0.03), "glide_bc": (0.25, 0.15)}}


def step_rate(task: str, steps: int = 300) -> float:
    from modeground.domains.robosuite.sim import ManipulationSim
    from modeground.domains.robosuite.tasks import get_task

    sim = ManipulationSim(get_task(task))
    sim.reset(0)
    started = time.perf_counter()
    for _ in range(steps):
        sim.step(np.zeros(7))
    return steps / (time.perf_counter() - started)


def table(args) -> None:
    rows = json.loads(args.out.read_text()) if args.out.is_file() else []
    for task in args.tasks:
        if any(r["task"] == task and r["seed"] == args.seed for r in rows):
            continue
        run = args.out.parent / f"robosuite_{task}_{args.seed}"
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "modeground", "run", "robosuite", "--task", task, "--seed",
                        str(args.seed), "--workers", str(args.workers), "--ablations", "none", "--policies",
                        "--episodes", str(args.episodes), "--policy-seeds", str(args.policy_seeds),
                        "--policy-demos", str(args.policy_demos), "--out", str(run)], check=True)
        results = json.loads((run / "results.json").read_text())
        rows.append({"task": task, "seed": args.seed, "mode_accuracy": results["mode_accuracy"],
                     "policies": results["policies"], "wall_seconds": time.perf_counter() - started,
                     "bare_steps_per_second": step_rate(task), "workers": args.workers})
        write_json_atomic(args.out, rows)
    show(args)


def show(args) -> None:
    rows = sorted(json.loads(args.out.read_text()), key=lambda r: (r["task"], r["seed"]))
    print("| task | method | clean | perturbed | drop recovery (dropped) | paper clean / perturbed |")
    print("|---|---|---|---|---|---|")
    def cell(block: dict, key: str) -> str:
        return f"{block[key]:.2f} [{block[key + '_ci95'][0]:.2f}, {block[key + '_ci95'][1]:.2f}]"

    for r in rows:
        for method in ("bc", "glide_bc"):
            b = r["policies"][method]
            recovery = "n/a" if b["drop_recovery"] is None else cell(b, "drop_recovery")
            paper = PAPER[r["task"]][method]
            print(f"| {r['task']} {r['seed']} | {method} | {cell(b, 'success')} | {cell(b, 'success_perturbed')} | "
                  f"{recovery} ({b['dropped']}) | {paper[0]:.2f} / {paper[1]:.2f} |")
    for r in rows:
        p = r["policies"]
        print(f"{r['task']} {r['seed']}: {p['bc']['episodes']} episodes x "
              f"{p['bc']['seeds']} seeds per cell, {p['demos']} demos; rollouts {p['rollout_steps']} steps in "
              f"{p['rollout_seconds']:.0f} s = {p['steps_per_second']:.1f} steps/s with {r['workers']} workers "
              f"(bare simulator {r['bare_steps_per_second']:.1f} steps/s in one process); "
              f"wall {r['wall_seconds']:.0f} s")


def variants(args) -> None:
    from dataclasses import replace

    from modeground.domains.robosuite.policies import (
        PolicySettings,
        make_policies,
        policy_demonstrations,
        summarise_cell,
    )
    from modeground.domains.robosuite.rollout_command import play_cell, read_policy_run
    from modeground.execute import Executor

    run = read_policy_run(args.run)
    executor = Executor(args.workers)
    demos_file = args.run / "policies" / "variants" / f"demos_{args.policy_demos}.hdf5"
    if demos_file.is_file():
        demos = run.domain.load_records(demos_file)
    else:
        demos = policy_demonstrations(run.domain, args.policy_demos, run.seed, executor)
        run.domain.save_records(demos, demos_file)
    base = PolicySettings(demos=len(demos), episodes=args.episodes, seeds=args.policy_seeds)
    for text in args.variant:
        variant = json.loads(text)
        fields = {k: v for k, v in variant.items() if k not in ("method", "bc")}
        method = variant.get("method", "glide_bc")
        bc = replace(base.model.bc, **variant.get("bc", {}))
        settings = replace(base, model=replace(base.model, bc=bc, **fields))
        started = time.perf_counter()
        policies = make_policies(run.domain, run.grounding, run.spec, demos, settings, run.seed, run.llm, (method,))
        episodes, _ = play_cell(run, policies, method, args.setting, settings, executor)
        cell = summarise_cell(episodes, settings.seeds, args.failures)
        line = {"run": str(args.run), "variant": variant, "demos": len(demos), "setting": args.setting,
                "episodes": args.episodes, "seeds": args.policy_seeds, "success": cell["success"],
                "recovery": cell.get("recovery"), "events": cell["events"],
                "failures": [f["text"] for f in cell["failures"]],
                "seconds": round(time.perf_counter() - started, 1)}
        print(json.dumps(line), flush=True)
        if args.log:
            with args.log.open("a") as log:
                log.write(json.dumps(line) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("table")
    t.add_argument("--tasks", nargs="+", default=["lift", "can", "square"])
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--episodes", type=int, default=50)
    t.add_argument("--policy-seeds", type=int, default=3)
    t.add_argument("--policy-demos", type=int, default=100)
    t.add_argument("--workers", type=int, default=2)
    t.add_argument("--out", type=Path, default=Path("bench/policies.json"))
    s = sub.add_parser("show")
    s.add_argument("--out", type=Path, default=Path("bench/policies.json"))
    v = sub.add_parser("variants")
    v.add_argument("--run", type=Path, required=True)
    v.add_argument("--setting", default="perturbed", choices=["clean", "perturbed", "drop"])
    v.add_argument("--episodes", type=int, default=20)
    v.add_argument("--policy-seeds", type=int, default=1)
    v.add_argument("--policy-demos", type=int, default=100)
    v.add_argument("--workers", type=int, default=2)
    v.add_argument("--variant", nargs="+", default=['{"method": "bc"}', "{}"])
    v.add_argument("--failures", type=int, default=5, help="failure explanations printed per variant")
    v.add_argument("--log", type=Path)
    r = sub.add_parser("steprate")
    r.add_argument("--task", default="lift")
    args = parser.parse_args()
    if args.command == "steprate":
        print(f"{step_rate(args.task):.1f} steps/s")
    else:
        {"table": table, "show": show, "variants": variants}[args.command](args)


if __name__ == "__main__":
    main()
