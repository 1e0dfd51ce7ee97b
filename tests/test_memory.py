import multiprocessing
import time

import numpy as np
import pytest

from modeground.memory import MemorySampler


def _hold(megabytes: int, seconds: float) -> None:
    block = np.ones(megabytes << 17)  # 8 bytes each: megabytes MB, touched
    time.sleep(seconds)
    block.sum()


def test_the_sampled_peak_counts_a_worker_beside_this_process():
    sampler = MemorySampler(interval=0.05)
    if not sampler.available:
        pytest.skip("no /proc to sample")
    with sampler:
        time.sleep(0.2)
        alone = sampler.peak_mb
        worker = multiprocessing.get_context("spawn").Process(target=_hold, args=(300, 1.5))
        worker.start()
        worker.join()
    assert alone > 0
    assert sampler.peak_mb > alone + 250  # the worker's 300 MB, sampled while it held them
