"""Oracle calls against grounding quality, uniform against active sampling. Run on demand,
not as a test:

    python benchmarks/label_efficiency.py nav --modes 3 4 5 --seeds 0 1 2 3 4 \\
        --budgets 250 500 1000 2000 4000 12000 --out bench/label_nav.json
    python benchmarks/label_efficiency.py robosuite --tasks can square --seeds 0 \\
        --budgets 50 100 200 400 --out bench/label_robosuite.json
    python benchmarks/label_efficiency.py nav --modes 3 4 5 --budgets 300 1000 --strategies boundary \\
        --extra "--initial-mode-prior 1.0" --out bench/label_nav.json
    python benchmarks/label_efficiency.py table --out bench/label_nav.json   # the README's table
    python benchmarks/label_efficiency.py plot --out bench/label_nav.json --figure docs/label_efficiency_nav.png

Every row is ``modeground run ... --budget B --sampling S`` plus ``--extra``'s options, with the domain's other
defaults; a row's ``training_oracle_calls`` are every oracle call but the held-out test
replays' (which measure label accuracy and teach nothing). Rows are written atomically
after each run, and rows already in --out are skipped, so an interrupted benchmark resumes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import statistics
import subprocess
import time
from pathlib import Path

from modeground.io import write_json_atomic

STRATEGIES = ("uniform", "active", "boundary")


def _rows(out: Path) -> list[dict]:
    return json.loads(out.read_text()) if out.is_file() else []


def _run(cmd: list[str], run_dir: Path, key: dict, rows: list[dict], out: Path, quality: str) -> None:
    started = time.perf_counter()
    subprocess.run(cmd + ["--out", str(run_dir)], check=True, capture_output=True)
    res = json.loads((run_dir / "results.json").read_text())
    calls = res["oracle_calls_by_stage"]
    rows.append({**key, quality: res[quality], "training_oracle_calls": sum(v for k, v in calls.items() if k != "test"),
                 "oracle_calls": res["oracle_calls"], "oracle_seconds": res["oracle_seconds"],
                 "train_seconds": res["train_seconds"], "run_seconds": time.perf_counter() - started,
                 "peak_memory_mb": res["peak_memory_mb"],
                 **({"mode_overlap": res["mode_overlap"]} if "mode_overlap" in res else {})})
    write_json_atomic(out, rows)
    print(json.dumps(rows[-1]), flush=True)


def _sweep(args, group: str, names: list, command, quality: str) -> None:
    """Every (budget, name, seed, sampling) row not yet in ``args.out``; ``command(name, seed)``
    is the run's command line before its budget and sampling."""
    rows = _rows(args.out)
    done = {(r[group], r["seed"], r["budget"], r["sampling"], r.get("extra", "")) for r in rows}
    for budget in args.budgets:
        for name in names:
            for seed in args.seeds:
                for sampling in args.strategies:
                    key = {group: name, "seed": seed, "budget": budget, "sampling": sampling, "extra": args.extra}
                    if tuple(key.values()) in done:
                        continue
                    cmd = [*command(name, seed), "--budget", str(budget), "--sampling", sampling,
                           *shlex.split(args.extra)]
                    suffix = "_" + hashlib.sha256(args.extra.encode()).hexdigest()[:8] if args.extra else ""
                    _run(cmd, args.out.parent / f"label_{name}_{seed}_{budget}_{sampling}{suffix}", key, rows,
                         args.out, quality)


def nav(args) -> None:
    _sweep(args, "modes", args.modes,
           lambda modes, seed: ["modeground", "run", "nav", "--modes", str(modes), "--seed", str(seed)], "mode_miou")


def robosuite(args) -> None:
    _sweep(args, "task", args.tasks, lambda task, seed: ["modeground", "run", "robosuite", "--task", task, "--seed",
                                                         str(seed), "--ablations", "none"], "mode_accuracy")


def _columns(rows: list[dict]) -> list[tuple[str, str]]:
    """The (sampling, extra options) pairs the rows hold, in STRATEGIES' order."""
    return sorted({(r["sampling"], r.get("extra", "")) for r in rows}, key=lambda c: (STRATEGIES.index(c[0]), c[1]))


def _label(column: tuple[str, str]) -> str:
    return " ".join(column).strip()


def table(args) -> None:
    rows = _rows(args.out)
    group, quality = ("modes", "mode_miou") if rows and "modes" in rows[0] else ("task", "mode_accuracy")
    columns = _columns(rows)
    print(f"| {group} | budget | " + " | ".join(f"{_label(c)}: median (min)" for c in columns) + " | seeds |")
    print("|---|---|" + "---|" * len(columns) + "---|")
    for name in sorted({r[group] for r in rows}):
        for budget in sorted({r["budget"] for r in rows if r[group] == name}):
            cells, seeds = [], set()
            for column in columns:
                found = [r for r in rows if (r[group], r["budget"], r["sampling"], r.get("extra", "")) ==
                         (name, budget, *column)]
                seeds |= {r["seed"] for r in found}
                values = [r[quality] for r in found]
                cells.append(f"{statistics.median(values):.3f} ({min(values):.3f})" if values else "")
            print(f"| {name} | {budget} | " + " | ".join(cells) + f" | {len(seeds)} |")


def plot(args) -> None:
    """Median quality against training oracle calls per group and strategy, the seeds'
    range shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _rows(args.out)
    group, quality = ("modes", "mode_miou") if "modes" in rows[0] else ("task", "mode_accuracy")
    names = sorted({r[group] for r in rows})
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        for column, colour in zip(_columns(rows), ("tab:gray", "tab:blue", "tab:orange", "tab:green", "tab:red")):
            mine = [r for r in rows if (r[group], r["sampling"], r.get("extra", "")) == (name, *column)]
            budgets = sorted({r["budget"] for r in mine})
            values = [[r[quality] for r in mine if r["budget"] == b] for b in budgets]
            if not budgets:
                continue
            ax.plot(budgets, [statistics.median(v) for v in values], "o-", color=colour, label=_label(column))
            ax.fill_between(budgets, [min(v) for v in values], [max(v) for v in values], color=colour, alpha=0.15)
        ax.set_xscale("log")
        ticks = sorted({r["budget"] for r in rows if r[group] == name})
        ax.minorticks_off()
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.set_xlabel("oracle calls (training replays)")
        ax.set_ylabel(quality.replace("_", " "))
        ax.set_title(f"{group} {name}")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=120)


def _sweep_options(p: argparse.ArgumentParser, func) -> None:
    """The options a sweep's subcommand shares with the other domain's."""
    p.add_argument("--strategies", nargs="+", default=["uniform", "active"], choices=STRATEGIES)
    p.add_argument("--extra", default="", help="more options for every run, e.g. '--restarts 4'")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=func)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("nav")
    p.add_argument("--modes", type=int, nargs="+", default=[3, 4, 5])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--budgets", type=int, nargs="+", default=[250, 500, 1000, 2000, 4000, 12000])
    _sweep_options(p, nav)
    p = sub.add_parser("robosuite")
    p.add_argument("--tasks", nargs="+", default=["can", "square"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--budgets", type=int, nargs="+", default=[50, 100, 200, 400])
    _sweep_options(p, robosuite)
    p = sub.add_parser("table")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=table)
    p = sub.add_parser("plot")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--figure", type=Path, required=True)
    p.set_defaults(func=plot)
    args = parser.parse_args()
    if getattr(args, "out", None):
        args.out.parent.mkdir(parents=True, exist_ok=True)
    args.func(args)


if __name__ == "__main__":
    main()
