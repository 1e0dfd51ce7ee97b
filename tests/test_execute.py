"""The replay executor: slices in order, pools, and a pool that cannot start saying why."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from modeground.data import TrajectorySet
from modeground.domain import TrajectoryDomain
from modeground.errors import InputError
from modeground.execute import Executor, chunks, draws_digest, replay_to_file


class Squares(TrajectoryDomain):
    """Replays a draw x as the states (x, x^2); succeeds where x > 0."""

    def demonstrations(self, count, seed):
        return self.replay(None, np.ones((count, 3)))

    def draw_replays(self, demos, count, rng):
        return rng.normal(size=(count, 3))

    def replay(self, demos, draws):
        return TrajectorySet(np.stack([draws, draws ** 2], -1).astype(np.float32), draws[:, -1] > 0)


def test_pools_give_the_records_of_serial_execution_in_order():
    draws = np.random.default_rng(0).normal(size=(10, 3))
    parts = chunks(draws, 3)
    assert [len(p) for p in parts] == [3, 3, 3, 1]
    serial = Squares().join(list(Executor(1).map(Squares(), None, parts)))
    pooled = Squares().join(list(Executor(2).map(Squares(), None, parts)))
    assert np.array_equal(serial.states, pooled.states) and np.array_equal(serial.success, draws[:, -1] > 0)
    with pytest.raises(InputError, match="at least 1"):
        Executor(0)


def test_a_stage_file_is_the_same_whatever_the_part_size_and_parts_of_other_draws_are_refused(tmp_path):
    draws = np.random.default_rng(1).normal(size=(7, 3))
    a = replay_to_file(Squares(), None, draws, tmp_path / "a.npz", Executor(1), part_size=2)
    b = replay_to_file(Squares(), None, draws, tmp_path / "b.npz", Executor(1), part_size=5)
    assert np.array_equal(a.states, b.states) and not (tmp_path / "a.npz.parts").exists()
    assert draws_digest(draws) != draws_digest(draws[::-1])
    (tmp_path / "c.npz.parts").mkdir()
    (tmp_path / "c.npz.parts" / "manifest.json").write_text('{"count": 7}')
    with pytest.raises(InputError, match="unfinished replays of other draws"):
        replay_to_file(Squares(), None, draws, tmp_path / "c.npz", Executor(1), part_size=2)


def test_a_script_without_the_main_guard_is_told_why_its_pool_failed(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(textwrap.dedent("""
        import numpy as np
        from modeground.execute import Executor, chunks
        from tests_squares import Squares

        list(Executor(2).map(Squares(), None, chunks(np.ones((4, 3)), 2)))
    """))
    (tmp_path / "tests_squares.py").write_text(textwrap.dedent('''
        import numpy as np
        from modeground.data import TrajectorySet
        from modeground.domain import TrajectoryDomain


        class Squares(TrajectoryDomain):
            def demonstrations(self, count, seed): ...
            def draw_replays(self, demos, count, rng): ...
            def replay(self, demos, draws):
                return TrajectorySet(np.stack([draws, draws ** 2], -1).astype(np.float32), draws[:, -1] > 0)
    '''))
    done = subprocess.run([sys.executable, script.name], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "must guard its code with 'if __name__ == \"__main__\":'" in done.stderr
