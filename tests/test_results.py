"""Reading a parquet file while another thread keeps replacing it atomically."""

import threading

import numpy as np
import pandas as pd

from jaxcur.results import read_parquet, write_atomic


def test_read_parquet_sees_whole_versions_while_a_writer_replaces_the_file(tmp_path):
    path = tmp_path / "log.parquet"
    stop = threading.Event()

    def frame(n):
        return pd.DataFrame({"a": np.arange(n), "s": [str(i) * (i % 7) for i in range(n)]})

    def writer():
        n = 1
        while not stop.is_set():
            write_atomic(path, lambda tmp, n=n: frame(n).to_parquet(tmp, index=False))
            n += 1

    write_atomic(path, lambda tmp: frame(1).to_parquet(tmp, index=False))
    thread = threading.Thread(target=writer, daemon=True)
    thread.start()
    try:
        for _ in range(300):  # a plain pd.read_parquet(path) fails here within a few hundred
            got = read_parquet(path)
            pd.testing.assert_frame_equal(got, frame(len(got)))
    finally:
        stop.set()
        thread.join()


def test_read_parquet_selects_columns(tmp_path):
    path = tmp_path / "t.parquet"
    pd.DataFrame({"a": [1, 2], "b": [3, 4]}).to_parquet(path, index=False)
    assert list(read_parquet(path, columns=["b"]).columns) == ["b"]
