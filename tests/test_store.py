import threading

import h5py
import pytest

from granflow.errors import InputError
from granflow.parallel import Cancelled, map_threads
from granflow.store import Provenance, open_result, put, write_result

PROV = Provenance(command_line="granflow test", config_toml="", threads=1)


def test_a_failed_write_leaves_no_file_and_keeps_the_previous_one(tmp_path):
    path = tmp_path / "x.h5"
    with write_result(path, "simulate", PROV) as f:
        put(f, "a", [1, 2], "1")
    with pytest.raises(RuntimeError), write_result(path, "simulate", PROV) as f:
        put(f, "a", [3, 4, 5], "1")
        raise RuntimeError("crash mid-write")
    with h5py.File(path) as f:
        assert list(f["a"][()]) == [1, 2]
    assert [p.name for p in tmp_path.iterdir()] == ["x.h5"]  # no temporary left behind


def test_open_result_refuses_what_is_not_a_granflow_result(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_result(tmp_path / "none.h5")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(InputError, match="not a readable HDF5"):
        open_result(tmp_path / "junk.h5")
    with h5py.File(tmp_path / "plain.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(InputError, match="not a granflow result"):
        open_result(tmp_path / "plain.h5")
    with write_result(tmp_path / "s.h5", "simulate", PROV):
        pass
    with pytest.raises(InputError, match="expected 'phase'"):
        open_result(tmp_path / "s.h5", "phase")


def test_map_threads_keeps_order_and_stops_the_others_on_failure():
    assert map_threads(lambda x, stop: x * x, [3, 1, 2], threads=2) == [9, 1, 4]
    seen, started = [], threading.Event()

    def task(x, stop: threading.Event):
        if x == 0:
            started.wait(timeout=10)
            raise ValueError("boom")
        started.set()
        if stop.wait(timeout=10):
            seen.append(x)
            raise Cancelled
        return x

    with pytest.raises(ValueError, match="boom"):
        map_threads(task, [0, 1], threads=2)
    assert seen == [1]


def test_map_threads_with_a_cost_still_returns_results_in_order():
    started = []

    def task(x, stop):
        started.append(x)
        return -x

    assert map_threads(task, [1, 5, 3], threads=1, cost=lambda x: x) == [-1, -5, -3]
    assert started == [5, 3, 1]  # dearest first


def test_progress_without_a_known_total_counts_and_never_claims_100_percent():
    import io

    from granflow.progress import Progress

    out = io.StringIO()
    bar = Progress(None, "piv", "frames", stream=out)
    for _ in range(5):
        bar.advance()
    bar.close()
    assert "piv 5 frames" in out.getvalue() and "%" not in out.getvalue()
    out = io.StringIO()
    bar = Progress(4, "sim", "slips", stream=out)
    bar.advance(10)
    bar.close()
    assert "100.0% 4/4" in out.getvalue()
