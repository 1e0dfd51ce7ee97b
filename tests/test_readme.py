"""The README's Python blocks run as written, each saved as a script and run in one folder in order."""

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
pytestmark = pytest.mark.slow


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def shown_after(marker: str) -> str:
    """The first code block after ``marker`` in the README."""
    text = README.read_text()
    return re.search(r"```\n(.*?)```", text[text.index(marker):], flags=re.S).group(1).strip()


def test_every_python_block_runs_as_a_script(tmp_path):
    blocks = python_blocks()
    assert len(blocks) >= 4
    outputs = []
    for n, block in enumerate(blocks):
        if "robosuite" in block and importlib.util.find_spec("robosuite") is None:
            continue
        script = tmp_path / ("corridor.py" if "class Corridor" in block else f"block_{n}.py")
        script.write_text(block)
        done = subprocess.run([sys.executable, script.name], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"README block {n} failed:\n{block}\n{done.stderr[-3000:]}"
        outputs.append((block, done.stdout.strip()))
    corridor = next(out for block, out in outputs if "class Corridor" in block)
    printed, shown = (json.loads(text.replace("'", '"')) for text in (corridor, shown_after("Saved as `corridor.py`")))
    assert printed["oracle_calls"] == shown["oracle_calls"] == 4000  # 2000 for training, 2000 held out
    assert abs(printed["mode_accuracy"] - shown["mode_accuracy"]) < 0.02 and printed["mode_accuracy"] > 0.9
    # the own-domain example's module works from the command line by its import path
    (tmp_path / "spec.json").write_text(json.dumps({"modes": [{"name": "fetch_key"}, {"name": "carry_key"},
                                                              {"name": "pass_door"}],
                                                    "transitions": [[0, 1], [1, 2]], "allow_reversal": False,
                                                    "features": ["x", "key"]}))
    done = subprocess.run([sys.executable, "-m", "modeground", "run", "domain", "corridor:Corridor", "--spec",
                           "spec.json", "--replays", "200", "--epochs", "2", "--hypotheses", "2", "--out", "cli_run"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout)["out"] == "cli_run" and (tmp_path / "cli_run" / "results.json").is_file()
