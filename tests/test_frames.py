import h5py
import numpy as np
import pytest

from modeground.errors import InputError
from modeground.frames import CHUNK, FrameReader, frames_digest, write_frames


def test_frames_round_trip_chunked_compressed_and_read_in_any_order(tmp_path):
    images = np.random.default_rng(0).integers(0, 256, (700, 8, 8, 3), dtype=np.uint8)
    path = tmp_path / "frames.h5"
    write_frames(path, len(images), (8, 8, 3), lambda a, b: images[a:b], "abc", batch=300)
    with h5py.File(path) as f:
        assert f["pixels"].chunks[0] == CHUNK and f["pixels"].compression == "gzip"
    assert frames_digest(path) == "abc" and frames_digest(tmp_path / "none.h5") is None
    reader = FrameReader(path)
    rows = np.array([699, 3, 300, 3, 0, 511])
    assert np.array_equal(reader.read(rows), images[rows])
    assert len(reader) == 700 and reader.shape == (8, 8, 3)


def test_the_reader_keeps_no_more_chunks_than_its_cache_holds(tmp_path):
    images = np.arange(3 * CHUNK, dtype=np.uint8).reshape(-1, 1, 1, 1).repeat(4, 1)
    path = tmp_path / "frames.h5"
    write_frames(path, len(images), (4, 1, 1), lambda a, b: images[a:b], "x")
    reader = FrameReader(path, cache_bytes=CHUNK * 4)  # one chunk
    for rows in (np.array([0, CHUNK, 2 * CHUNK]), np.arange(0, 3 * CHUNK, 7)):
        assert np.array_equal(reader.read(rows), images[rows])
        assert len(reader.cache) == 1


def test_a_file_that_is_not_a_frame_file_is_refused(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["images"] = np.zeros(3)
    with pytest.raises(InputError, match="'pixels'"):
        FrameReader(path)
