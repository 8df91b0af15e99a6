"""The bulk writers of result files against the plain way of writing the same files:
'%r' per number, mcap's own Writer and mcap-ros2-support's CDR encoder per message."""
import io
import json

import numpy as np
import pytest

import ejnea_cli
from ejnea_cli.io import results as outputs
from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ
from ejnea_cli.core.nominal import feedforward_chunks
from ejnea_cli.core.registry import FEEDFORWARD, column_names as columns
from ejnea_cli.io.results import (JOINT_STATE, JOINT_STATE_MSGDEF, JOINT_STATES_TOPIC,
                                  joint_state_messages, message_schema, metadata, write_csv,
                                  write_mcap)


def reference_csv(chunks, N, names=FEEDFORWARD.names):
    row = ",".join(["%r"] * (1 + len(names) * N)) + "\n"
    text = ",".join(columns(N, names)) + "\n"
    for part in chunks:
        text += "".join(row % tuple(r) for r in part.table().tolist())
    return text.encode()


def reference_mcap(chunks, robot, traj):
    """The feedforward MCAP as mcap's Writer writes it one message at a time."""
    from mcap.writer import CompressionType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    f = io.BytesIO()
    N = robot.N
    w = Writer(f, compression=CompressionType.ZSTD)
    w.start(profile="", library=f"ejnea {ejnea_cli.__version__}")
    schema = w.register_schema(FEEDFORWARD.schema_name, "jsonschema",
                               json.dumps(message_schema(robot)).encode())
    channel = w.register_channel(FEEDFORWARD.topic, "json", schema)
    js_schema = w.register_schema(JOINT_STATE, "ros2msg", JOINT_STATE_MSGDEF.encode())
    js = w.register_channel(JOINT_STATES_TOPIC, "cdr", js_schema)
    encode = serialize_dynamic(JOINT_STATE, JOINT_STATE_MSGDEF)[JOINT_STATE]
    arr = "[" + ",".join(["%r"] * N) + "]"
    template = "{" + ",".join(['"t":%r'] + [f'"{q}":{arr}' for q in FEEDFORWARD.names]) + "}"
    seq = 0
    for part in chunks:
        for k, (t, th, dth, tau) in enumerate(zip(part.t.tolist(), part.theta_m.tolist(),
                                                  part.dtheta_m.tolist(), part.tau.tolist())):
            ns = round(t * 1e9)
            msg = {"header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9},
                              "frame_id": ""},
                   "name": list(robot.joint_names), "position": th, "velocity": dth,
                   "effort": tau}
            w.add_message(js, log_time=ns, data=encode(msg), publish_time=ns, sequence=seq + k)
        for r in part.table().tolist():
            ns = round(r[0] * 1e9)
            w.add_message(channel, log_time=ns, data=(template % tuple(r)).encode(),
                          publish_time=ns, sequence=seq)
            seq += 1
    w.add_metadata("ejnea", metadata(robot, traj))
    w.finish()
    return f.getvalue()


CASES = [(LWR, LWR_TRAJ, 97), (PLANAR, PLANAR_TRAJ, 50)]


@pytest.mark.parametrize("robot_file, traj_file, chunk", CASES)
def test_csv_bytes_equal_percent_r_formatting(robot_file, traj_file, chunk):
    robot = ejnea_cli.load_robot(robot_file)
    traj = ejnea_cli.load_trajectory(traj_file)
    f = io.BytesIO()
    write_csv(f, feedforward_chunks(robot, traj, chunk=chunk), robot.N)
    assert f.getvalue() == reference_csv(feedforward_chunks(robot, traj, chunk=chunk), robot.N)


@pytest.mark.parametrize("robot_file, traj_file, chunk", CASES)
def test_mcap_bytes_equal_mcaps_own_writer(robot_file, traj_file, chunk, monkeypatch):
    """With the library's zstd level, the file is byte for byte what mcap's Writer writes.
    Chunks of the result (the CLI's are 10000 samples) and the writer's 1 MiB chunks fall
    at different places; the bytes are the same anyway."""
    robot = ejnea_cli.load_robot(robot_file)
    traj = ejnea_cli.load_trajectory(traj_file)
    monkeypatch.setattr(outputs, "ZSTD_LEVEL", None)
    f = io.BytesIO()
    write_mcap(f, feedforward_chunks(robot, traj, chunk=chunk), robot, traj)
    assert f.getvalue() == reference_mcap(feedforward_chunks(robot, traj, chunk=chunk), robot, traj)


def records(data):
    """Everything an MCAP holds but its compressed bytes: messages, schemas, channels,
    metadata, statistics (chunk CRCs checked on the way)."""
    from mcap.reader import make_reader

    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    msgs = [(c.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False)]
    summary = reader.get_summary()
    meta = [(m.name, m.metadata) for m in reader.iter_metadata()]
    return msgs, summary.schemas, summary.channels, summary.statistics, meta


def test_mcap_at_zstd_level_1_holds_the_same_records(monkeypatch):
    """The written file (zstd level 1) holds exactly the reference's records."""
    robot = ejnea_cli.load_robot(LWR)
    traj = ejnea_cli.load_trajectory(LWR_TRAJ)
    f = io.BytesIO()
    write_mcap(f, feedforward_chunks(robot, traj, chunk=97), robot, traj)
    assert records(f.getvalue()) == records(reference_mcap(feedforward_chunks(robot, traj, chunk=97),
                                                           robot, traj))


def test_joint_state_messages_equal_the_ros2_encoder(rng):
    """CDR filled column-wise equals mcap-ros2-support's encoder message by message, for
    names of every length modulo the 4- and 8-byte alignments."""
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic(JOINT_STATE, JOINT_STATE_MSGDEF)[JOINT_STATE]
    for names in (["a"], ["ab", "c"], ["", "xyz", "joint"], [f"lwr_joint_{i}" for i in range(7)]):
        T, N = 40, len(names)
        t = np.sort(rng.uniform(0, 5000, T))
        p, v, e = rng.normal(size=(3, T, N))
        msgs = joint_state_messages(names, t, p, v, e)
        for k in range(T):
            ns = round(t[k] * 1e9)
            ref = encode({"header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9},
                                     "frame_id": ""}, "name": names, "position": p[k].tolist(),
                          "velocity": v[k].tolist(), "effort": e[k].tolist()})
            assert msgs[k].tobytes() == bytes(ref)
