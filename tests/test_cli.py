"""`ejnea feedforward` and `ejnea validate` end to end: the files they write, read back
with the file formats' own readers."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

import ejnea_cli
from ejnea_cli.app.cli import main
from ejnea_cli.core.nominal import NAMES

from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ


@pytest.fixture(scope="module")
def lwr_result():
    return ejnea_cli.feedforward(ejnea_cli.load_robot(LWR), ejnea_cli.load_trajectory(LWR_TRAJ))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_csv_has_the_contract_columns_and_round_trips_doubles(tmp_path, lwr_result):
    out = tmp_path / "lwr.csv"
    r = run("feedforward", LWR, LWR_TRAJ, "-o", out)
    assert r.exit_code == 0, r.output
    assert "401 samples" in r.stdout
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header == ["t"] + [f"{q}_{i}" for q in NAMES for i in range(1, 8)]
    assert all(" " not in h for h in header)
    data = np.array(rows[1:], float)
    assert data.shape == (401, 1 + 15 * 7)
    np.testing.assert_array_equal(data, lwr_result.table())   # bit-exact round trip
    assert data[0, 0] == 0.0 and data[-1, 0] == 4.0


def test_mcap_opens_with_the_mcap_reader(tmp_path, lwr_result):
    out = tmp_path / "lwr.mcap"
    r = run("feedforward", LWR, LWR_TRAJ, "-o", out)
    assert r.exit_code == 0, r.output
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 2 * 401
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {"/ejnea/feedforward", "/ejnea/joint_states"}
        channel = channels["/ejnea/feedforward"]
        schema = summary.schemas[channel.schema_id]
        assert channel.topic == "/ejnea/feedforward" and channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        js = json.loads(schema.data)
        assert js["type"] == "object" and set(js["properties"]) == {"t", *NAMES}
        msgs = list(reader.iter_messages(topics=["/ejnea/feedforward"]))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = {a.name: a.data for a in reader.iter_attachments()}
    assert len(msgs) == 401
    for k, (_, _, m) in enumerate(msgs):
        body = json.loads(m.data)
        assert m.log_time == m.publish_time == round(lwr_result.t[k] * 1e9)
        assert body["t"] == lwr_result.t[k]
        for q in NAMES:
            assert body[q] == getattr(lwr_result, q)[k].tolist()
    e = meta["ejnea"]
    assert e["robot"] == "kuka-lwr" and e["trajectory"] == "lwr-rest-to-rest"
    assert e["version"] == ejnea_cli.__version__
    assert json.loads(e["joint_names"]) == [f"j{i}" for i in range(1, 8)]
    assert json.loads(e["units"])["tau"] == ["N m"] * 7
    assert atts == {"kuka_lwr.yaml": LWR.read_bytes(), "lwr_rest_to_rest.yaml": LWR_TRAJ.read_bytes()}


def test_format_option_overrides_the_extension(tmp_path):
    out = tmp_path / "result.dat"
    assert run("feedforward", PLANAR, PLANAR_TRAJ, "-o", out, "--format", "mcap").exit_code == 0
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_successful_run_replaces_an_existing_file(tmp_path):
    out = tmp_path / "r.csv"
    out.write_text("old")
    assert run("feedforward", PLANAR, PLANAR_TRAJ, "-o", out).exit_code == 0
    assert out.read_text().startswith("t,q_1,q_2,")
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_bundled_lwr_run_shows_the_seed_magnitudes(lwr_result):
    """Seed Sec. V: deflections of a few degrees, and the elastic-minus-rigid torque a few
    percent of the peak elastic torque on the main joints."""
    phi_deg = np.degrees(np.abs(lwr_result.phi).max(axis=0))
    assert 1.0 < phi_deg.max() < 5.0
    peak = np.abs(lwr_result.tau).max(axis=0)
    pct = 100 * np.abs(lwr_result.tau - lwr_result.tau_rigid).max(axis=0) / peak
    assert np.all((pct[:4] > 1.0) & (pct[:4] < 8.0)), pct


def test_validate_prints_one_summary_line_per_file():
    r = run("validate", LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ)
    assert r.exit_code == 0, r.output
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 4 and all(": ok: " in line for line in lines)
    assert "7 joints" in lines[0] and "401 samples" in lines[1]


def installed_ejnea():
    exe = Path(sys.executable).with_name("ejnea")
    if not exe.exists():
        pytest.skip("the ejnea console script is not installed next to this Python")
    return str(exe)


def test_installed_command_runs_as_a_subprocess(tmp_path, lwr_result):
    out = tmp_path / "lwr.csv"
    p = subprocess.run([installed_ejnea(), "feedforward", str(LWR), str(LWR_TRAJ), "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"wrote {out}")
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=",", skiprows=1), lwr_result.table())
    help_ = subprocess.run([installed_ejnea(), "--help"], capture_output=True, text=True)
    assert help_.returncode == 0 and "feedforward" in help_.stdout


def test_python_dash_m_entry_point():
    p = subprocess.run([sys.executable, "-m", "ejnea_cli", "--version"], capture_output=True,
                       text=True)
    assert p.returncode == 0 and ejnea_cli.__version__ in p.stdout


class _CountingSink:
    def __init__(self):
        self.bytes = 0

    def write(self, b):
        self.bytes += len(b)


def test_long_runs_are_computed_and_written_in_bounded_memory():
    """A 30 s run at 1 kHz streamed to CSV in chunks of 2000 samples: the text is ~60 MB
    and a full result table ~25 MB, but peak traced memory stays at a few chunks' worth
    (the 1-hour run of the README peaks at ~350 MB with the default chunks)."""
    import itertools
    import tracemalloc
    from ejnea_cli.core.nominal import feedforward_chunks
    from ejnea_cli.io.results import write_csv

    robot = ejnea_cli.load_robot(LWR)
    traj = ejnea_cli.load_trajectory({"unit": "deg", "duration": 30.0, "sample_time": 0.001,
                                      "start": [0] * 7, "goal": [90, -60, 45, 80, -30, 60, 90]})
    # load (or compile) the code of this very path first: its first chunk, untraced
    write_csv(_CountingSink(), itertools.islice(feedforward_chunks(robot, traj, chunk=2000), 1), 7)
    sink = _CountingSink()
    tracemalloc.start()
    write_csv(sink, feedforward_chunks(robot, traj, chunk=2000), robot.N)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert sink.bytes > 50e6
    assert peak < 20e6, f"peak {peak / 1e6:.0f} MB"
