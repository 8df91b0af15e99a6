"""Results read back (`ejnea_cli.read_result`, `io.reading`) and plotted from long files in
bounded memory (`ejnea plot` decimating while it reads): the readers against each other
and against the arrays the API computes, the chunked reading against one piece, the
decimated figures against a brute-force min/max over the whole file."""
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import ejnea_cli
from ejnea_cli.app.cli import main
from ejnea_cli.io import plot, reading

from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ
from test_plot import brute_envelope


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The LWR's motion at 1 kHz (4001 samples) as CSV, MCAP and ros2 MCAP, and a
    tracking result of the planar arm as CSV and MCAP."""
    d = tmp_path_factory.mktemp("results")
    traj = d / "lwr_1khz.yaml"
    traj.write_text(Path(LWR_TRAJ).read_text().replace("sample_time: 0.01", "sample_time: 0.001"))
    files = {}
    for name, extra in (("csv", []), ("mcap", []), ("ros2", ["--profile", "ros2"])):
        out = d / f"lwr.{'csv' if name == 'csv' else 'mcap'}"
        out = out.with_name(f"lwr_{name}{out.suffix}")
        r = run("feedforward", LWR, traj, "-o", out, *extra)
        assert r.exit_code == 0, r.output
        files[name] = out
    for fmt in ("csv", "mcap"):
        out = d / f"track.{fmt}"
        r = run("track", PLANAR, PLANAR_TRAJ, "-o", out, "--initial-error", "0.01",
                "--max-step", "5e-4")
        assert r.exit_code == 0, r.output
        files[f"track_{fmt}"] = out
    files["traj"] = traj
    return files


def test_read_result_gives_the_api_result_from_every_format(written):
    robot = ejnea_cli.load_robot(LWR)
    res = ejnea_cli.feedforward(robot, ejnea_cli.load_trajectory(written["traj"]))
    for name in ("csv", "mcap", "ros2"):
        back = ejnea_cli.read_result(written[name])
        assert isinstance(back, ejnea_cli.Result) and back.kind == "feedforward"
        assert list(back.series) == [q.name for q in ejnea_cli.QUANTITIES]
        if name == "ros2":        # t from integer ns log times
            np.testing.assert_allclose(back.t, res.t, rtol=0, atol=1e-9)
        else:
            np.testing.assert_array_equal(back.t, res.t)
        for q in back.series:
            np.testing.assert_array_equal(back.series[q], getattr(res, q), err_msg=(name, q))
        np.testing.assert_array_equal(back.tau, res.tau)             # attribute access
        t, series, meta = back                                      # and unpacking
        assert series is back.series and meta["file"] == str(written[name])
        if name != "csv":
            assert meta["joint_names"] == list(robot.joint_names)
            assert meta["robot"] == "kuka-lwr"
    with pytest.raises(AttributeError, match="no quantity 'nope'"):
        back.nope


def test_read_result_of_a_tracking_result_csv_equals_mcap(written):
    a, b = (ejnea_cli.read_result(written[k]) for k in ("track_csv", "track_mcap"))
    assert a.kind == b.kind == "track" and b.meta["mode"] == "closed loop"
    np.testing.assert_array_equal(a.t, b.t)
    assert list(a.series) == list(b.series)
    for q in a.series:
        np.testing.assert_array_equal(a.series[q], b.series[q], err_msg=q)


@pytest.mark.parametrize("name", ["csv", "mcap", "ros2", "track_csv", "track_mcap"])
def test_chunks_are_the_file_in_pieces(written, name, monkeypatch):
    monkeypatch.setattr(reading, "_CSV_BLOCK", 1 << 16)          # many CSV blocks too
    whole = ejnea_cli.read_result(written[name])
    f = reading.open_result(written[name])
    assert f.N == whole.series[next(iter(whole.series))].shape[1]
    assert f.span() == pytest.approx((whole.t[0], whole.t[-1]), abs=1e-9)
    wanted = list(whole.series)[::3]
    parts = list(f.chunks(wanted, rows=200))
    assert all(len(t) <= 200 for t, _ in parts) and len(parts) > 3
    np.testing.assert_array_equal(np.concatenate([t for t, _ in parts]), whole.t)
    for q in wanted:
        np.testing.assert_array_equal(np.concatenate([v[q] for _, v in parts]), whole.series[q])


def test_a_bad_cell_far_into_a_csv_is_named_by_its_line(written, tmp_path, monkeypatch):
    monkeypatch.setattr(reading, "_CSV_BLOCK", 1 << 16)
    lines = written["csv"].read_text().splitlines(keepends=True)
    cells = lines[3000].split(",")
    cells[40] = "oops"
    lines[3000] = ",".join(cells)
    bad = tmp_path / "bad.csv"
    bad.write_text("".join(lines))
    header = lines[0].split(",")
    for call in (lambda: ejnea_cli.read_result(bad), lambda: plot.load(bad)):
        with pytest.raises(ejnea_cli.OutputError,
                           match=rf"line 3001, {header[40]}: not a number: .?oops"):
            call()


def test_a_json_message_of_another_layout_is_read_message_by_message(tmp_path):
    """The fast path (a block of messages parsed as CSV text) is taken only when every
    message has the first one's layout; otherwise each message is parsed as JSON."""
    from mcap.writer import Writer
    path = tmp_path / "mixed.mcap"
    rows = [{"t": 0.0, "q": [1.0, 2.0], "tau": [3.0, 4.0]},
            {"tau": [30.0, 40.0], "t": 1.0, "q": [10.0, 20.0]},      # keys in another order
            {"t": 2.0, "q": [1e-300, -2.5], "tau": [3.25, 4.0]}]
    import json
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("ejnea.Feedforward", "jsonschema", b"{}")
        cid = w.register_channel("/ejnea/feedforward", "json", sid)
        for k, r in enumerate(rows):
            w.add_message(cid, log_time=k * 10 ** 9, publish_time=k * 10 ** 9,
                          data=json.dumps(r).encode())
        w.finish()
    back = ejnea_cli.read_result(path)
    np.testing.assert_array_equal(back.t, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(back.q, [[1.0, 2.0], [10.0, 20.0], [1e-300, -2.5]])
    np.testing.assert_array_equal(back.tau, [[3.0, 4.0], [30.0, 40.0], [3.25, 4.0]])


# ---- plotting long files: decimated while read, the same figures from every reader --------

@pytest.mark.parametrize("name", ["csv", "mcap", "ros2"])
def test_plot_load_of_a_long_file_is_the_brute_force_envelope(written, name, monkeypatch):
    monkeypatch.setattr(plot, "MAX_POINTS", 1000)
    monkeypatch.setattr(reading, "ROWS", 700)                    # the envelope across chunks
    whole = ejnea_cli.read_result(written[name])
    t, series, meta = plot.load(written[name])
    assert len(t) <= 1000
    for q in plot.FEEDFORWARD_DRAWN:
        want_t, want = brute_envelope(whole.t, whole.series[q], 250)
        np.testing.assert_allclose(t, want_t, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(series[q], want, err_msg=q)
        assert series[q].max() == whole.series[q].max()         # no peak lost
        assert series[q].min() == whole.series[q].min()


def test_the_log_figure_draws_the_envelope_of_abs_e(written, monkeypatch):
    monkeypatch.setattr(plot, "MAX_POINTS", 100)
    whole = ejnea_cli.read_result(written["track_mcap"])
    t, series, meta = plot.load(written["track_mcap"])
    want_t, want = brute_envelope(whole.t, np.abs(whole.e), 25)
    np.testing.assert_array_equal(series["|e|"], want)
    fig = plot.figures(t, series, meta, (2,))[0]
    floor = plot.log_floor(np.degrees(want))
    for i, line in enumerate(fig.axes[0].get_lines()):
        np.testing.assert_array_equal(line.get_ydata(), np.maximum(np.degrees(want[:, i]), floor))


def test_reading_on_every_core_gives_what_one_piece_gives(written, monkeypatch):
    from ejnea_cli.core.cores import CORES
    if CORES < 2:
        pytest.skip("one core: `ejnea plot` reads in one piece")
    monkeypatch.setattr(plot, "MAX_POINTS", 1000)
    monkeypatch.setattr(plot, "PARALLEL_SAMPLES", 1000)
    calls = []
    real = plot.parallel
    monkeypatch.setattr(plot, "parallel", lambda *a: calls.append(a) or real(*a))
    serial = plot.load(written["mcap"])
    assert not calls
    both = plot.load(written["mcap"], processes=True)
    assert len(calls) == 1
    np.testing.assert_array_equal(both[0], serial[0])
    for q in serial[1]:
        np.testing.assert_array_equal(both[1][q], serial[1][q], err_msg=q)
    assert both[2] == serial[2]


def test_reading_on_every_core_leaves_errors_to_the_one_piece_reader(written, tmp_path,
                                                                     monkeypatch):
    """A bad value found by a part is reported as the one-piece reader reports it."""
    monkeypatch.setattr(plot, "MAX_POINTS", 1000)
    monkeypatch.setattr(plot, "PARALLEL_SAMPLES", 1000)
    from ejnea_cli.io.decimate import parallel
    assert parallel(written["mcap"], ("q", "tau"), 1000, (0.0, 4.0), 7, 2) is not None
    monkeypatch.setattr(plot, "parallel", lambda *a: None)      # as when a part finds one
    t, series, _ = plot.load(written["mcap"], processes=True)
    assert len(t) <= 1000
