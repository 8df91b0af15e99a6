"""Sampled joint motions: a CSV table, or the joint messages of an MCAP file (ROS 2).

`read_samples` gives the sample times t (n,) and positions (n, N), checked: every value
finite, times strictly increasing.  A problem inside the file names the file and where
(`plan.csv: line 7, column j2: ...`, `run.mcap: /joint_states message 12: ...`); a
choice that does not fit the file (`joints`, `topic`) names the field of whoever chose
it, through `ref.error(field, message)` (a spec's `Node`, or the command line's options).

- CSV: one header row with a time column `t` (s), then one row per sample; the joints
  are the columns named by `joints`, by default every column after `t`, in order.
- MCAP: one topic of `sensor_msgs/msg/JointState` (position by name; t from the header
  stamp, counted from the first message's, as a wall-clock stamp's double would lose
  the microseconds) or `trajectory_msgs/msg/JointTrajectory` (one message: its points,
  t = time_from_start), ROS 2 CDR, decoded by mcap-ros2-support.  Joints: `joints`, else
  the robot's joint names when the messages carry them all, else the messages' order.
"""
from __future__ import annotations

import io
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.errors import SpecError, echo
from .inputs import MAX_SAMPLES_BYTES, read_input, unreadable

JOINT_STATE = "sensor_msgs/msg/JointState"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
SAMPLE_TYPES = (JOINT_STATE, JOINT_TRAJECTORY)
FORMATS = {".csv": "csv", ".mcap": "mcap"}
TIME_COLUMN = "t"
MEDIA_TYPES = {"csv": "text/csv", "mcap": "application/octet-stream"}


class Samples(NamedTuple):
    t: np.ndarray          # (n,) s, strictly increasing
    y: np.ndarray          # (n, N) positions, in the file's unit
    names: tuple           # the N joints' column or joint names
    path: str


def samples_format(path) -> str | None:
    """'csv' or 'mcap' from the file's extension (None: neither)."""
    return FORMATS.get(Path(path).suffix.lower())


def read_samples(path, ref, joints=None, topic=None, robot_joints=None) -> Samples:
    """The samples in `path` (CSV or MCAP, by extension); see the module's docstring."""
    shown = str(path)
    fmt = samples_format(path)
    if fmt is None:
        raise ref.error("samples", f"{shown}: cannot tell the format from the extension "
                                   f"'{Path(path).suffix}' (valid: .csv, .mcap)")
    if topic is not None and fmt != "mcap":
        raise ref.error("topic", "only for MCAP samples")
    for i, j in enumerate(joints or ()):
        if j in joints[:i]:
            raise ref.error(f"joints[{i}]", f"{echo(j)} is named twice")
    try:
        data = read_input(path, MAX_SAMPLES_BYTES, "a samples file")
    except (OSError, ValueError) as e:
        raise ref.error("samples", unreadable(e, shown, "a samples file")) from None
    if fmt == "csv":
        return _read_csv(data, shown, ref, joints)
    return _read_mcap(data, shown, ref, joints, topic, robot_joints)


# ---- CSV -------------------------------------------------------------------------------

def _read_csv(data: bytes, path, ref, joints) -> Samples:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(path, None, "not a text (UTF-8) CSV file") from None
    header, _, body = text.removeprefix("\ufeff").partition("\n")   # a BOM, as Excel writes
    names = [c.strip() for c in header.split(",")]
    if TIME_COLUMN not in names:
        raise SpecError(path, "line 1", f"no time column '{TIME_COLUMN}' (columns: "
                                        f"{', '.join(names)})")
    for i, n in enumerate(names):
        if n in names[:i]:
            raise SpecError(path, "line 1", f"column {echo(n)} appears twice")
    it = names.index(TIME_COLUMN)
    chosen = _chosen_columns(names, it, joints, path, ref)
    blank = re.search(r"(?:^|\n)[ \t\r]*(?:\n|$)", body.rstrip())
    if not body.strip():
        raise SpecError(path, None, "no samples after the header row")
    if blank:
        raise SpecError(path, f"line {body.count(chr(10), 0, blank.start() + 1) + 2}",
                        "empty line")
    try:
        table = np.loadtxt(io.StringIO(body), delimiter=",", dtype=float, ndmin=2,
                           comments=None)
    except ValueError:
        raise _bad_cell(body, names, path) from None
    if table.shape[1] != len(names):
        raise _bad_cell(body, names, path)
    cols = [it] + chosen
    values = table[:, cols]
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise SpecError(path, f"line {r + 2}, column {names[cols[c]]}",
                        f"not finite ({values[r, c]})")
    t = values[:, 0]
    _check_times(t, path, lambda k: f"line {k + 2}, column {TIME_COLUMN}")
    return Samples(t, values[:, 1:], tuple(names[c] for c in chosen), path)


def _chosen_columns(names, it, joints, path, ref) -> list:
    if joints is None:
        chosen = list(range(it + 1, len(names)))
        if not chosen:
            raise SpecError(path, "line 1", f"no joint columns after '{TIME_COLUMN}'")
        return chosen
    out = []
    for i, j in enumerate(joints):
        if j == TIME_COLUMN or j not in names:
            raise ref.error(f"joints[{i}]", f"no joint column {echo(j)} in {path} (columns: "
                                            f"{', '.join(n for n in names if n != TIME_COLUMN)})")
        out.append(names.index(j))
    return out


def _bad_cell(body, names, path) -> SpecError:
    """The first cell that is not a number, or row of the wrong length (only when the
    fast reader has refused the table: a loop over lines on the error path only)."""
    for k, line in enumerate(body.split("\n")):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(names):
            return SpecError(path, f"line {k + 2}", f"{len(cells)} values, but the header "
                                                    f"has {len(names)} columns")
        for name, cell in zip(names, cells):
            try:
                float(cell)
            except ValueError:
                return SpecError(path, f"line {k + 2}, column {name}",
                                 f"not a number: {echo(cell.strip())}")
    return SpecError(path, None, "cannot read the table")


def _check_times(t, path, where):
    """Times must strictly increase; `where(k)` names sample k for the error."""
    d = np.diff(t)
    if (d <= 0).any():
        k = int(np.flatnonzero(d <= 0)[0]) + 1
        what = "repeats" if d[k - 1] == 0 else "is before"
        raise SpecError(path, where(k), f"time {float(t[k])!r} s {what} the one before "
                                        f"({float(t[k - 1])!r} s): times must strictly "
                                        "increase")


# ---- MCAP ------------------------------------------------------------------------------

def _read_mcap(data: bytes, path, ref, joints, topic, robot_joints) -> Samples:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    try:
        reader = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
        types = _topic_types(reader)
        topic = _chosen_topic(types, topic, path, ref)
        messages = [m for _, _, _, m in reader.iter_decoded_messages(topics=[topic])]
    except (McapError, ValueError, EOFError, KeyError, IndexError, TypeError) as e:
        if isinstance(e, SpecError):
            raise
        raise SpecError(path, None, f"not a readable MCAP file: {e}") from None
    if not messages:
        raise SpecError(path, f"topic {topic}", "holds no messages")
    read = _joint_states if types[topic] == JOINT_STATE else _joint_trajectory
    try:
        ns, rows, names = read(messages, path, topic, ref, joints, robot_joints)
    except (AttributeError, TypeError) as e:      # a schema named so, of other fields
        raise SpecError(path, f"topic {topic}", f"its messages are not {types[topic]} as "
                                                f"ROS 2 defines it ({e})") from None
    if types[topic] == JOINT_STATE:
        ns = ns - ns[0]
    t = ns * 1e-9
    y = np.array(rows, dtype=float).reshape(len(t), len(names))
    bad = ~np.isfinite(y)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise SpecError(path, f"{topic} {_item(types[topic], k)}",
                        f"position of {echo(names[j])} is not finite ({y[k, j]})")
    _check_times(t, path, lambda k: f"{topic} {_item(types[topic], k)}")
    return Samples(t, y, names, path)


def _item(msgtype, k) -> str:
    return f"message {k}" if msgtype == JOINT_STATE else f"points[{k}]"


def _topic_types(reader) -> dict:
    """{topic: schema name} of the file's CDR channels."""
    summary = reader.get_summary()
    if summary is None:
        channels = {c.id: (c, s) for s, c, _ in reader.iter_messages()}.values()
    else:
        channels = [(c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()]
    return {c.topic: (s.name if s is not None else "") for c, s in channels
            if c.message_encoding == "cdr"}


def _chosen_topic(types, topic, path, ref) -> str:
    usable = sorted(t for t, name in types.items() if name in SAMPLE_TYPES)
    kinds = f"{JOINT_STATE} or {JOINT_TRAJECTORY}"
    if topic is None:
        if not usable:
            listed = ", ".join(f"{t} ({n or 'no schema'})" for t, n in sorted(types.items()))
            raise SpecError(path, None, f"no topic of type {kinds} (CDR)"
                                        + (f"; topics: {listed}" if listed else ""))
        if len(usable) > 1:
            raise ref.error("topic", f"{path} has several joint topics ({', '.join(usable)}): "
                                     "name one")
        return usable[0]
    if topic not in types:
        raise ref.error("topic", f"no topic {echo(topic)} in {path}"
                                 + (f" (joint topics: {', '.join(usable)})" if usable else ""))
    if topic not in usable:
        raise ref.error("topic", f"{topic} in {path} is of type {types[topic] or 'unknown'}, "
                                 f"not {kinds}")
    return topic


def _picked(available, joints, robot_joints, path, where, ref) -> tuple:
    """The joint names to read: `joints`, else the robot's when all are available, else
    all available, in their order.  A name given twice in the messages is an error."""
    twice = next((n for i, n in enumerate(available) if n in available[:i]), None)
    if twice is not None:
        raise SpecError(path, where, f"names joint {echo(twice)} twice")
    if joints is not None:
        for i, j in enumerate(joints):
            if j not in available:
                raise ref.error(f"joints[{i}]", f"no joint {echo(j)} in {where} of {path} "
                                                f"(joints: {', '.join(available)})")
        return tuple(joints)
    if robot_joints and set(robot_joints) <= set(available):
        return tuple(robot_joints)
    return tuple(available)


def _joint_states(messages, path, topic, ref, joints, robot_joints):
    """(stamps ns (n,), positions row by row, names) of JointState messages.  Messages
    that name no joints are read in position order (then every message must be so)."""
    first = list(messages[0].name)
    if first:
        names = _picked(first, joints, robot_joints, path, f"{topic} message 0", ref)
    elif joints is not None:
        raise ref.error("joints", f"the messages of {topic} in {path} name no joints")
    else:
        names = tuple(f"joint {i + 1}" for i in range(len(messages[0].position)))
    index = {(): list(range(len(names)))} if not first else {}   # name list -> positions
    rows, ns = [], np.empty(len(messages), np.int64)
    for k, m in enumerate(messages):
        key = tuple(m.name)
        if len(m.position) != len(key or names):
            raise SpecError(path, f"{topic} message {k}",
                            f"{len(m.position)} positions for {len(key or names)} joints")
        at = index.get(key)
        if at is None:
            missing = [n for n in names if n not in key]
            if missing:
                raise SpecError(path, f"{topic} message {k}", f"lacks joint {echo(missing[0])}")
            at = index[key] = [key.index(n) for n in names]
        rows.extend(m.position[i] for i in at)
        ns[k] = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
    return ns, rows, names


def _joint_trajectory(messages, path, topic, ref, joints, robot_joints):
    """(times ns (n,), positions row by row, names) of the one JointTrajectory message."""
    if len(messages) != 1:
        raise SpecError(path, f"topic {topic}", f"holds {len(messages)} JointTrajectory "
                                                "messages; samples are one trajectory")
    msg = messages[0]
    available = list(msg.joint_names)
    names = _picked(available, joints, robot_joints, path, topic, ref)
    at = [available.index(n) for n in names]
    rows, ns = [], np.empty(len(msg.points), np.int64)
    for k, p in enumerate(msg.points):
        if len(p.positions) != len(available):
            raise SpecError(path, f"{topic} points[{k}]", f"{len(p.positions)} positions for "
                                                          f"{len(available)} joint names")
        rows.extend(p.positions[i] for i in at)
        ns[k] = p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec
    return ns, rows, names
