"""`--profile ros2`: the feedforward as standard ROS 2 messages, as a bare MCAP file and as
a rosbag2 bag directory, checked with real readers (rosbags, mcap-ros2-support's decoder,
mcap's reader) against the CSV of the same run bit for bit; the CDR bytes against
mcap-ros2-support's encoder; the message definitions against rosbags' own store; bad
input; batches; and the README's ROS 2 section, run as written."""
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import ejnea_cli
from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ, ROOT
from ejnea_cli.app.cli import main
from ejnea_cli.core.nominal import feedforward_chunks
from ejnea_cli.core.registry import FEEDFORWARD
from ejnea_cli.io import results as outputs
from ejnea_cli.io.ros2 import (FLOAT64_MULTI_ARRAY, FLOAT64_MULTI_ARRAY_MSGDEF, JOINT_STATE,
                               JOINT_STATE_MSGDEF, OFFERED_QOS_PROFILES,
                               float64_multi_array_messages)

# The contract of the issue, written out here rather than taken from the code.
JOINT_STATE_TOPICS = {"/ejnea/joint_states": ("theta_m", "dtheta_m", "tau"),
                      "/ejnea/link_states": ("q", "dq", "tau_e")}
ARRAY_QUANTITIES = ("ddq", "d3q", "d4q", "ddtheta_m", "phi", "dtau_e", "ddtau_e", "tau_rigid",
                    "tau_diff")
TOPICS = {**{t: JOINT_STATE for t in JOINT_STATE_TOPICS},
          **{f"/ejnea/{q}": FLOAT64_MULTI_ARRAY for q in ARRAY_QUANTITIES}}


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, code=1):
    assert r.exit_code == code, r.output
    assert "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


def read_csv(path):
    """t and {quantity: (T, N)} from the CSV, every number parsed by float()."""
    lines = Path(path).read_text().splitlines()
    header = lines[0].split(",")
    rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
    table = np.array(rows)
    cols = {}
    for i, name in enumerate(header[1:], start=1):
        q, _, _ = name.rpartition("_")
        cols.setdefault(q, []).append(i)
    return table[:, 0], {q: table[:, idx] for q, idx in cols.items()}


def same_bits(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.fixture(scope="module", params=[(LWR, LWR_TRAJ), (PLANAR, PLANAR_TRAJ)],
                ids=["lwr", "planar"])
def written(request, tmp_path_factory):
    """One run written three ways by the command line: CSV, a ros2 .mcap, a ros2 bag."""
    robot, traj = request.param
    out = tmp_path_factory.mktemp("ros2")
    for target, extra in ((out / "run.csv", ()), (out / "run.mcap", ("--profile", "ros2")),
                          (f"{out}/bag/", ("--profile", "ros2"))):
        r = run("feedforward", robot, traj, "-o", target, *extra)
        assert r.exit_code == 0, r.output
    robot = ejnea_cli.load_robot(robot)
    t, csv = read_csv(out / "run.csv")
    return {"dir": out, "robot": robot, "t": t, "csv": csv, "file": out / "run.mcap",
            "bag": out / "bag", "inputs": request.param}


# ---- message definitions and CDR ------------------------------------------------------

@pytest.mark.parametrize("store", ["ROS2_HUMBLE", "ROS2_JAZZY"])
def test_message_definitions_are_rosbags_standard_ones(store):
    """The schemas are the full definitions of the standard types, as rosbags' own type
    store (an independent copy of the ROS 2 interfaces) writes them."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(getattr(Stores, store))
    assert ts.generate_msgdef(JOINT_STATE, ros_version=2)[0] == JOINT_STATE_MSGDEF
    assert ts.generate_msgdef(FLOAT64_MULTI_ARRAY, ros_version=2)[0] == FLOAT64_MULTI_ARRAY_MSGDEF


def test_float64_multi_array_messages_equal_the_ros2_encoder(rng):
    """The template filled column-wise equals mcap-ros2-support's encoder message by
    message, for labels of every length modulo the 4- and 8-byte alignments and N = 1..9."""
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic(FLOAT64_MULTI_ARRAY, FLOAT64_MULTI_ARRAY_MSGDEF)[FLOAT64_MULTI_ARRAY]
    for label in ("", "a", "ab", "abc", "joints", "joints_7"):
        for N in range(1, 10):
            values = rng.normal(size=(6, N))
            values[0, 0] = -0.0
            msgs = float64_multi_array_messages(values, label)
            for k in range(len(values)):
                ref = encode({"layout": {"dim": [{"label": label, "size": N, "stride": N}],
                                         "data_offset": 0}, "data": values[k].tolist()})
                assert msgs[k].tobytes() == bytes(ref), (label, N, k)


def reference_ros2_mcap(robot, traj, attachments):
    """The ros2 file as mcap's own Writer writes it one message at a time, every message
    encoded by mcap-ros2-support's encoder, in time order sample by sample."""
    from mcap.writer import CompressionType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    f = io.BytesIO()
    w = Writer(f, compression=CompressionType.ZSTD)
    w.start(profile="ros2", library=f"ejnea {ejnea_cli.__version__}")
    schemas, channels = {}, {}
    for topic, msgtype in TOPICS.items():
        if msgtype not in schemas:
            text = JOINT_STATE_MSGDEF if msgtype == JOINT_STATE else FLOAT64_MULTI_ARRAY_MSGDEF
            schemas[msgtype] = (w.register_schema(msgtype, "ros2msg", text.encode()),
                                serialize_dynamic(msgtype, text)[msgtype])
        channels[topic] = w.register_channel(topic, "cdr", schemas[msgtype][0],
                                             {"offered_qos_profiles": OFFERED_QOS_PROFILES})
    names = list(robot.joint_names)
    res = ejnea_cli.feedforward(robot, traj)
    for k, t in enumerate(res.t.tolist()):
        ns = round(t * 1e9)
        for topic, msgtype in TOPICS.items():
            if msgtype == JOINT_STATE:
                p, v, e = (getattr(res, q)[k].tolist() for q in JOINT_STATE_TOPICS[topic])
                msg = {"header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9},
                                  "frame_id": ""},
                       "name": names, "position": p, "velocity": v, "effort": e}
            else:
                msg = {"layout": {"dim": [{"label": "joints", "size": robot.N,
                                           "stride": robot.N}], "data_offset": 0},
                       "data": getattr(res, topic.rpartition("/")[2])[k].tolist()}
            w.add_message(channels[topic], log_time=ns, data=schemas[msgtype][1](msg),
                          publish_time=ns, sequence=k)
    w.add_metadata("ejnea", outputs.metadata(robot, traj, extra={"profile": "ros2"}))
    for p in attachments:
        stamp = p.stat().st_mtime_ns
        w.add_attachment(stamp, stamp, p.name, "application/yaml", p.read_bytes())
    w.finish()
    return f.getvalue()


@pytest.mark.parametrize("chunk", [97, 100_000])
def test_ros2_file_bytes_equal_mcaps_own_writer_with_the_ros2_encoder(chunk, monkeypatch):
    """With the library's zstd level, the bulk-written file is byte for byte what mcap's
    Writer writes message by message with mcap-ros2-support's encoder, whatever the chunks
    of the result."""
    robot = ejnea_cli.load_robot(LWR)
    traj = ejnea_cli.load_trajectory(LWR_TRAJ)
    monkeypatch.setattr(outputs, "ZSTD_LEVEL", None)
    f = io.BytesIO()
    info = outputs.write_mcap_ros2(f, feedforward_chunks(robot, traj, chunk=chunk), robot, traj,
                                   (LWR, LWR_TRAJ))
    assert f.getvalue() == reference_ros2_mcap(robot, traj, (LWR, LWR_TRAJ))
    assert info.messages_per_topic == 401 and (info.start, info.end) == (0, 4_000_000_000)
    assert dict(info.topics) == TOPICS


# ---- the written files, read back by real readers --------------------------------------

def expected(w, topic):
    """What every message of `topic` must hold, from the CSV: a list of (T, N) arrays."""
    if topic in JOINT_STATE_TOPICS:
        return [w["csv"][q] for q in JOINT_STATE_TOPICS[topic]]
    return [w["csv"][topic.rpartition("/")[2]]]


def check_messages(w, decoded):
    """decoded: (topic, log_time, publish_time or None, msg) with msg as a reader gives it
    (attributes). Every topic has one message per sample, in time order, equal to the CSV
    bit for bit."""
    t_ns = [round(t * 1e9) for t in w["t"].tolist()]
    names = list(w["robot"].joint_names)
    N = w["robot"].N
    by_topic = {}
    for topic, log_time, publish_time, msg in decoded:
        by_topic.setdefault(topic, []).append((log_time, publish_time, msg))
    assert set(by_topic) == set(TOPICS)
    for topic, msgs in by_topic.items():
        assert [m[0] for m in msgs] == t_ns, topic
        assert all(m[1] in (None, m[0]) for m in msgs), topic
        want = expected(w, topic)
        if topic in JOINT_STATE_TOPICS:
            got = [[m.position for _, _, m in msgs], [m.velocity for _, _, m in msgs],
                   [m.effort for _, _, m in msgs]]
            for _, _, m in msgs:
                assert list(m.name) == names
            stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in msgs]
            assert stamps == t_ns
            assert {m.header.frame_id for _, _, m in msgs} == {""}
        else:
            got = [[m.data for _, _, m in msgs]]
            for _, _, m in msgs:
                assert [(d.label, d.size, d.stride) for d in m.layout.dim] == [("joints", N, N)]
                assert m.layout.data_offset == 0
        for g, e in zip(got, want):
            assert same_bits(np.array([list(x) for x in g]), e), topic


@pytest.mark.parametrize("form", ["file", "bag"])
def test_rosbags_reads_every_message_equal_to_the_csv(written, form):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    path = written[form]
    with Reader(path) as plain:     # the storage as rosbags opens it: types, counts, times
        assert {c.topic: c.msgtype for c in plain.connections} == TOPICS
        assert {c.msgcount for c in plain.connections} == {len(written["t"])}
        assert plain.message_count == len(TOPICS) * len(written["t"])
        assert plain.start_time == 0
        assert plain.end_time == round(written["t"][-1] * 1e9) + 1    # rosbags: last + 1
    with AnyReader([path]) as reader:   # types from the file's own message definitions
        decoded = [(c.topic, log_time, None, reader.deserialize(raw, c.msgtype))
                   for c, log_time, raw in reader.messages()]
    check_messages(written, decoded)


@pytest.mark.parametrize("form", ["file", "bag"])
def test_mcap_ros2_decoder_reads_every_message_equal_to_the_csv(written, form):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = written[form]
    path = path / "bag_0.mcap" if form == "bag" else path
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        decoded = [(c.topic, m.log_time, m.publish_time, msg)
                   for _, c, m, msg in reader.iter_decoded_messages(log_time_order=False)]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attached = sorted(a.name for a in reader.iter_attachments())
    check_messages(written, decoded)
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.topic: summary.schemas[c.schema_id].name
            for c in summary.channels.values()} == TOPICS
    assert json.loads(meta["ejnea"]["joint_names"]) == list(written["robot"].joint_names)
    assert meta["ejnea"]["kind"] == "feedforward" and meta["ejnea"]["profile"] == "ros2"
    assert meta["ejnea"]["samples"] == str(len(written["t"]))
    assert attached == sorted(p.name for p in written["inputs"])


def test_the_bag_directory_is_what_rosbag2_records(written):
    """metadata.yaml in rosbag2's format (version 5: every field rosbag2 reads for it) and
    one file named <DIR name>_0.mcap, the same bytes as the bare file."""
    bag = written["bag"]
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    assert (bag / "bag_0.mcap").read_bytes() == written["file"].read_bytes()
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    T, last = len(written["t"]), round(written["t"][-1] * 1e9)
    assert info["version"] == 5 and info["storage_identifier"] == "mcap"
    assert info["duration"] == {"nanoseconds": last}
    assert info["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert info["message_count"] == len(TOPICS) * T
    assert info["relative_file_paths"] == ["bag_0.mcap"]
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["files"] == [{"path": "bag_0.mcap", "starting_time": {"nanoseconds_since_epoch": 0},
                              "duration": {"nanoseconds": last}, "message_count": len(TOPICS) * T}]
    topics = info["topics_with_message_count"]
    assert [x["topic_metadata"]["name"] for x in topics] == list(TOPICS)
    for x in topics:
        md = x["topic_metadata"]
        assert (md["type"], md["serialization_format"], x["message_count"]) == \
            (TOPICS[md["name"]], "cdr", T)
        qos = yaml.safe_load(md["offered_qos_profiles"])
        assert qos[0]["reliability"] == 1 and qos[0]["durability"] == 2   # reliable, volatile
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        assert reader.duration == last + 1 and reader.message_count == len(TOPICS) * T
        assert [c.topic for c in reader.connections] == list(TOPICS)
        assert [c.ext.offered_qos_profiles[0].reliability.name for c in reader.connections] == \
            ["RELIABLE"] * len(TOPICS)


def test_the_default_file_is_unchanged_and_not_a_ros2_bag(tmp_path):
    """--profile default writes today's bytes; rosbags refuses that file's profile (so the
    README must not call it a ROS 2 bag)."""
    from rosbags.rosbag2 import Reader

    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert run("feedforward", LWR, LWR_TRAJ, "-o", a).exit_code == 0
    assert run("feedforward", LWR, LWR_TRAJ, "-o", b, "--profile", "default").exit_code == 0
    assert a.read_bytes() == b.read_bytes()
    with pytest.raises(Exception, match="[Pp]rofile"):
        with Reader(a):
            pass


def test_an_empty_directory_becomes_the_bag_and_reruns_give_the_same_bytes(tmp_path):
    empty = tmp_path / "bag"
    empty.mkdir()
    r = run("feedforward", PLANAR, PLANAR_TRAJ, "-o", f"{empty}/", "--profile", "ROS2")
    assert r.exit_code == 0, r.output
    first = {p.name: p.read_bytes() for p in empty.iterdir()}
    assert sorted(first) == ["bag_0.mcap", "metadata.yaml"]
    again = tmp_path / "again"
    assert run("feedforward", PLANAR, PLANAR_TRAJ, "-o", f"{again}/", "--profile",
               "ros2").exit_code == 0
    assert (again / "again_0.mcap").read_bytes() == first["bag_0.mcap"]
    assert sorted(os.listdir(tmp_path)) == ["again", "bag"]     # no temporary left
    mode = os.stat(again).st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o777 & ~umask


def test_read_result_and_plot_take_both_forms(written, tmp_path):
    """`read_result` (and so `ejnea plot`) reads the ros2 file and the bag directory: the
    values of the CSV bit for bit, t from the ns log times."""
    from ejnea_cli.io.reading import read_result

    for path in (written["file"], written["bag"]):
        t, series, meta = read_result(path)
        assert list(series) == list(FEEDFORWARD.names)
        for q in FEEDFORWARD.names:
            assert same_bits(series[q], written["csv"][q]), q
        assert np.array_equal(t, np.round(written["t"] * 1e9) / 1e9)
        assert meta["joint_names"] == list(written["robot"].joint_names)
        assert meta["file"] == str(path)
    r = run("plot", f"{written['bag']}/", "-o", tmp_path / "bag.pdf", "--figure", "3")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "bag.pdf").read_bytes()[:4] == b"%PDF"


def test_a_foreign_ros2_file_is_one_line(tmp_path):
    """A ros2 MCAP that ejnea did not write (mcap-ros2-support's writer), and a directory
    that is not a bag, are refused in one line."""
    from mcap_ros2.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef(FLOAT64_MULTI_ARRAY, FLOAT64_MULTI_ARRAY_MSGDEF)
        w.write_message("/ejnea/phi", schema, {"layout": {"dim": [], "data_offset": 0},
                                               "data": [1.0]}, log_time=0, publish_time=0)
        w.finish()
    assert "not an ejnea result file" in one_error_line(run("plot", path, "-o", tmp_path / "f"))
    (tmp_path / "nobag").mkdir()
    line = one_error_line(run("plot", tmp_path / "nobag", "-o", tmp_path / "g.pdf"))
    assert "without metadata.yaml" in line, line


# ---- bad input -------------------------------------------------------------------------

PRECIOUS = b"an earlier result that must survive\n"


@pytest.mark.parametrize("args, code, message", [
    (["-o", "{d}/x.csv", "--profile", "ros2"], 1, "profile ros2 is an MCAP profile"),
    (["-o", "{d}/x.mcap", "--format", "csv", "--profile", "ros2"], 1, "MCAP profile"),
    (["-o", "{d}/x.mcap", "--profile", "ros3"], 2, "'ros3' is not one of"),
    (["-o", "{d}/bag/"], 1, "needs the profile ros2"),
    (["-o", "{d}/bag/", "--profile", "default"], 1, "needs the profile ros2"),
    (["-o", "{d}/bag/", "--profile", "ros2", "--format", "csv"], 1, "holds MCAP, not csv"),
    (["-o", "{d}/full/", "--profile", "ros2"], 1, "exists and is not empty"),
    (["-o", "{d}/file/", "--profile", "ros2"], 1, "exists and is not a directory"),
    (["-o", "{d}/missing/bag/", "--profile", "ros2"], 1, "cannot write"),
])
def test_bad_output_is_one_line_and_nothing_is_written(tmp_path, args, code, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_bytes(PRECIOUS)
    (tmp_path / "file").write_bytes(PRECIOUS)
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    r = run("feedforward", LWR, LWR_TRAJ, *[a.format(d=tmp_path) for a in args])
    line = one_error_line(r, code)
    assert message in line, line
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before
    assert (tmp_path / "full" / "keep.txt").read_bytes() == PRECIOUS
    assert (tmp_path / "file").read_bytes() == PRECIOUS


def test_a_failed_bag_leaves_nothing(tmp_path, monkeypatch):
    """A write that fails half way (here: the disk full after the first chunk) leaves no
    directory and no temporary one; so does a bad pair of specs."""
    from ejnea_cli.app import pipeline

    real = outputs.write_mcap_ros2

    def failing(f, chunks, *args):
        def broken():
            for part in chunks:
                yield part
                raise OSError(28, "No space left on device")
        return real(f, broken(), *args)

    monkeypatch.setattr(pipeline, "write_mcap_ros2", failing)
    r = run("feedforward", LWR, LWR_TRAJ, "-o", f"{tmp_path}/bag/", "--profile", "ros2")
    assert r.exit_code == 1 and "No space left on device" in r.stderr, r.output
    assert os.listdir(tmp_path) == []
    r = run("feedforward", PLANAR, LWR_TRAJ, "-o", f"{tmp_path}/bag/", "--profile", "ros2")
    one_error_line(r)
    assert os.listdir(tmp_path) == []


# ---- batches ---------------------------------------------------------------------------

def test_batch_profile_ros2_writes_what_feedforward_writes(tmp_path):
    shutil.copytree(ROOT / "robots", tmp_path / "robots")
    shutil.copytree(ROOT / "trajectories", tmp_path / "trajectories")
    robot, traj = tmp_path / "robots/planar_2r.yaml", tmp_path / "trajectories/planar_2r_waypoints.yaml"
    single = tmp_path / "single.mcap"
    assert run("feedforward", robot, traj, "-o", single, "--profile", "ros2").exit_code == 0
    r = run("batch", "--robot", robot, traj, "-o", tmp_path / "short", "--profile", "ros2")
    assert r.exit_code == 0, r.output
    name = "planar_2r__planar_2r_waypoints.mcap"
    assert (tmp_path / "short" / name).read_bytes() == single.read_bytes()
    (tmp_path / "m.yaml").write_text("output_dir: fromfile\nprofile: ros2\njobs:\n"
                                     "  - {robot: robots/planar_2r.yaml, "
                                     "trajectory: trajectories/planar_2r_waypoints.yaml}\n")
    r = run("batch", tmp_path / "m.yaml")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "fromfile" / name).read_bytes() == single.read_bytes()


@pytest.mark.parametrize("manifest, args, code, message", [
    ("profile: ros2\nformat: csv\n", (), 1, "profile: the profile ros2 is an MCAP profile"),
    ("profile: ros3\n", (), 1, "profile: unknown profile 'ros3'"),
    ("profile: [ros2]\n", (), 1, "profile: unknown profile"),
    ("", ("--profile", "ros2"), 2, "sets output_dir, format and profile"),
    (None, ("--profile", "ros2", "--format", "csv"), 1, "MCAP profile"),
])
def test_bad_batch_profiles_are_one_line(tmp_path, manifest, args, code, message):
    shutil.copytree(ROOT / "robots", tmp_path / "robots")
    shutil.copytree(ROOT / "trajectories", tmp_path / "trajectories")
    if manifest is None:
        cmd = ["--robot", tmp_path / "robots/planar_2r.yaml",
               tmp_path / "trajectories/planar_2r_waypoints.yaml", "-o", tmp_path / "out"]
    else:
        (tmp_path / "m.yaml").write_text(
            "output_dir: out\n" + manifest + "jobs:\n  - {robot: robots/planar_2r.yaml, "
            "trajectory: trajectories/planar_2r_waypoints.yaml}\n")
        cmd = [tmp_path / "m.yaml"]
    line = one_error_line(run("batch", *cmd, *args), code)
    assert message in line, line
    assert not (tmp_path / "out").exists()

