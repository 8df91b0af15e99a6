"""A long run overlaps its stages: the next chunk is computed, the next rows formatted
and the last data written to the file while the current chunk is handled.  Each overlap
must give what doing one thing after the other gives, deliver errors where they happened
and leave no thread behind."""
import io
import threading

import numpy as np
import pytest

import ejnea_cli
from ejnea_cli.app import pipeline
from ejnea_cli.app.pipeline import computed_ahead, write_result, written_behind
from ejnea_cli.core import cores as engine
from ejnea_cli.core.errors import OutputError
from ejnea_cli.core.nominal import feedforward_chunks
from ejnea_cli.core.registry import CHUNK, FEEDFORWARD
from ejnea_cli.io.results import format_rows, write_csv

from conftest import LWR, LWR_TRAJ


def _threads(prefix):
    return [t for t in threading.enumerate() if t.name.startswith(prefix) and t.is_alive()]


def test_computed_ahead_yields_the_items_in_order_and_keeps_the_core_limit():
    seen = []

    def source():
        for k in range(7):
            seen.append(engine.cores())
            yield k

    old = engine.set_cores(1)
    try:
        assert list(computed_ahead(source())) == list(range(7))
    finally:
        engine.set_cores(old)
    assert seen == [1] * 7                      # the caller's limit, in the computing thread
    assert not _threads("ejnea-ahead")


def test_computed_ahead_raises_the_error_after_the_items_before_it():
    def source():
        yield 1
        yield 2
        raise ValueError("bad chunk")

    got = []
    with pytest.raises(ValueError, match="bad chunk"):
        for item in computed_ahead(source()):
            got.append(item)
    assert got == [1, 2]
    assert not _threads("ejnea-ahead")


def test_computed_ahead_stops_computing_when_the_caller_stops():
    made = []

    def source():
        for k in range(1000):
            made.append(k)
            yield k

    items = computed_ahead(source())
    assert next(items) == 0
    items.close()
    assert not _threads("ejnea-ahead")
    assert len(made) <= 4                       # one handed over, one waiting, one computed


class _File:
    """A binary file that records its writes and can fail at the n-th."""

    def __init__(self, fail_at=None):
        self.data, self.writes, self.fail_at = bytearray(), 0, fail_at

    def tell(self):
        return len(self.data)

    def write(self, b):
        self.writes += 1
        if self.writes == self.fail_at:
            raise OSError(28, "No space left on device")
        self.data += b
        return len(b)


def test_written_behind_writes_the_same_bytes_in_order(rng):
    pieces = [rng.integers(0, 256, n, dtype=np.uint8) for n in
              rng.choice([1, 17, 5000, 3 << 20, pipeline._GATHER_BYTES], 60)]
    f = _File()
    with written_behind(f) as out:
        for k, p in enumerate(pieces):
            out.write(p.tobytes() if k % 2 else p.data)
            assert out.tell() == sum(len(q) for q in pieces[:k + 1])
    assert bytes(f.data) == b"".join(p.tobytes() for p in pieces)
    assert not _threads("ejnea-write")
    small = _File()
    with written_behind(small) as out:       # under one gathered piece: no thread at all
        out.write(b"header\n")
        out.write(bytes(1000))
        assert not _threads("ejnea-write") and small.data == b""
    assert small.data == b"header\n" + bytes(1000)


def test_written_behind_raises_the_writing_error_and_stops():
    f = _File(fail_at=2)
    with pytest.raises(OSError, match="No space left"):
        with written_behind(f) as out:
            for _ in range(50):
                out.write(bytes(pipeline._GATHER_BYTES))
    assert len(f.data) == pipeline._GATHER_BYTES   # nothing after the failed write
    assert not _threads("ejnea-write")


def test_a_failed_run_leaves_no_file_and_no_thread(tmp_path):
    robot = ejnea_cli.load_robot(LWR)
    traj = ejnea_cli.load_trajectory(LWR_TRAJ)

    def chunks():
        yield from feedforward_chunks(robot, traj, chunk=100)
        raise ValueError("stopped")

    for fmt in ("csv", "mcap"):
        out = tmp_path / f"r.{fmt}"
        out.write_bytes(b"keep")
        with pytest.raises(ValueError, match="stopped"):
            write_result(out, fmt, computed_ahead(chunks()), robot, traj)
        assert out.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "r.mcap"]
    assert not _threads("ejnea-")


def test_text_formatted_on_all_cores_equals_one_core(rng, monkeypatch):
    """Rows cut into one part per core (and parts of bounded size) give the text of one
    compiled call on one core, and the CSV of the run is the same either way."""
    import numba  # noqa: F401  (threads are used once numba is loaded)

    table = rng.normal(size=(4001, 23)) * 10.0 ** rng.integers(-6, 6, (4001, 23))
    pieces = [b""] + [b","] * 22 + [b"\n"]
    monkeypatch.setattr(engine, "CORES", 3)
    spread = format_rows(table, pieces)
    old = engine.set_cores(1)
    try:
        one = format_rows(table, pieces)
        robot = ejnea_cli.load_robot(LWR)
        traj = ejnea_cli.load_trajectory(LWR_TRAJ)
        f_one = io.BytesIO()
        write_csv(f_one, feedforward_chunks(robot, traj), robot.N, FEEDFORWARD.names)
    finally:
        engine.set_cores(old)
    np.testing.assert_array_equal(spread[0], one[0])
    np.testing.assert_array_equal(spread[1], one[1])
    f_all = io.BytesIO()
    write_csv(f_all, feedforward_chunks(robot, traj), robot.N, FEEDFORWARD.names)
    assert f_all.getvalue() == f_one.getvalue()
    rows = one[0].tobytes().splitlines(keepends=True)
    assert rows[:50] == [(",".join(repr(v) for v in r) + "\n").encode() for r in table[:50].tolist()]


def test_work_on_all_cores_keeps_to_the_core_limit(monkeypatch):
    """However many parts there are, at most the thread's limit of them run at once, and
    the results come back in order."""
    import time

    monkeypatch.setattr(engine, "CORES", 8)
    monkeypatch.setattr(engine, "_POOL", [])          # a pool with a thread for each core
    running, most, lock = [0], [0], threading.Lock()

    def part(k):
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        time.sleep(0.01)                              # releases the GIL, as the kernels do
        with lock:
            running[0] -= 1
        return k

    old = engine.set_cores(3)
    try:
        assert engine.on_all_cores([lambda k=k: part(k) for k in range(11)]) == list(range(11))
    finally:
        engine.set_cores(old)
        engine._POOL[0].shutdown()
    assert most[0] == 3


def test_a_failed_write_stops_the_computing_at_once(tmp_path, monkeypatch):
    """When writing fails, the chunk computed ahead is dropped and its thread ends even
    while the error is still held (no wait for the garbage collector)."""
    robot = ejnea_cli.load_robot(LWR)
    traj = ejnea_cli.load_trajectory({"duration": 3, "sample_time": 0.0001,
                                      "start": [0] * 7, "goal": [1] * 7})
    assert traj.num_samples > CHUNK

    def failing_csv(f, chunks, N, names):
        next(iter(chunks))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pipeline, "write_csv", failing_csv)
    with pytest.raises(OutputError, match="No space left") as failure:
        pipeline.feedforward_to_file(robot, traj, tmp_path / "r.csv", "csv")
    assert failure.value is not None and not _threads("ejnea-ahead")
    assert list(tmp_path.iterdir()) == []
