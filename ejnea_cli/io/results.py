"""Result files: CSV and MCAP, written in chunks and atomically.

A file is written under a temporary name beside its destination and renamed
into place only when complete, so a failed or killed run never leaves a
half-written file and never touches an existing one.
"""
from __future__ import annotations

import json
import os
import struct
import tempfile
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np

from ..core.cores import cores, on_all_cores
from ..core.errors import OutputError
from ..core.registry import FEEDFORWARD, RESULT_FORMATS, TRACK, VERSION, column_names, kind_of
from .compiled import format_kernel


def output_format(path, fmt=None) -> str:
    """The format from --format or from the file's extension."""
    if fmt:
        fmt = fmt.lower()
        if fmt not in RESULT_FORMATS:
            raise OutputError(f"{path}: unknown format {fmt!r} (valid: {', '.join(RESULT_FORMATS)})")
        return fmt
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in RESULT_FORMATS:
        raise OutputError(f"{path}: cannot tell the format from the extension "
                          f"'{Path(path).suffix}' (use .csv or .mcap, or --format)")
    return ext


@contextmanager
def atomic_file(path):
    """A binary file object that becomes `path` only if the block completes."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent or ".")
    except OSError as e:
        raise OutputError(f"{path}: cannot write: {e.strerror or e}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and e.filename in (None, tmp, str(path)):
            raise OutputError(f"{path}: cannot write: {e.strerror or e}") from None
        raise


def _read_umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()   # once, at import: os.umask is process-wide (threads)


def units(robot, kind=FEEDFORWARD):
    """Unit of every quantity per joint, e.g. {'q': ['rad', ..., 'm'], ...}."""
    return {q.name: [q.unit_of(p) for p in robot.prismatic] for q in kind.quantities}


# ---- numbers as text: repr's digits, formatted in compiled code (`textfmt`) -----------

_ROWS = 2000    # rows formatted at a time by a writer (bounds the text held in memory)
MAX_VALUE_CHARS = 24      # "-1.2345678901234567e-308"
_BLOCK_BYTES = 1 << 23    # most text cells (MAX_VALUE_CHARS a value) per compiled call
_CALL_BYTES = 1 << 30     # most text cells formatted at once by format_rows (all cores)


def _piece_arrays(pieces, C):
    """The C+1 pieces as one uint8 array and their (C+2,) start offsets."""
    pieces = [p.encode() if isinstance(p, str) else bytes(p) for p in pieces]
    if len(pieces) != C + 1:
        raise ValueError(f"need {C + 1} pieces for {C} columns, got {len(pieces)}")
    starts = np.zeros(C + 2, np.int64)
    starts[1:] = np.cumsum([len(p) for p in pieces])
    return np.frombuffer(b"".join(pieces), np.uint8).copy(), starts


def _format_call(bits, piece_bytes, starts, slot):
    """One compiled call: (buf, ends) for the rows of `bits`.  The buffer comes from
    numpy, which backs large ones with huge pages (far fewer page faults); it has the
    largest possible size and only its front, returned, is touched."""
    T = bits.shape[0]
    buf = np.empty(T * slot, np.uint8)
    ends = np.empty(T, np.int64)
    format_kernel(bits, piece_bytes, starts, buf, ends)
    return buf[:ends[-1] if T else 0], ends


def _text_parts(table, pieces, rows_at_once=None):
    """The rows of a (T, C) float table as text, (buf, ends) for consecutive parts of
    them (see `format_rows`): rows_at_once rows (at most, and by default, as many as
    _CALL_BYTES of cells allow) are cut into one part per core, of at most _BLOCK_BYTES
    of cells each, and formatted at once."""
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"table must be 2-D (T, C), got shape {table.shape}")
    T, C = table.shape
    piece_bytes, starts = _piece_arrays(pieces, C)
    bits = np.ascontiguousarray(table).view(np.uint64)
    slot = MAX_VALUE_CHARS * C + int(starts[-1])
    most = max(1, _CALL_BYTES // max(slot, 1))
    rows_at_once = min(rows_at_once or most, most)
    n = cores()
    for lo in range(0, T, rows_at_once):
        rows = min(rows_at_once, T - lo)
        parts = max(min(n, rows), -(-rows * slot // _BLOCK_BYTES))
        cuts = [lo + rows * k // parts for k in range(parts + 1)]
        yield from on_all_cores([partial(_format_call, bits[a:b], piece_bytes, starts, slot)
                                 for a, b in zip(cuts, cuts[1:])])


def format_rows(table, pieces) -> tuple[np.ndarray, np.ndarray]:
    """Format a (T, C) float table as text rows, in compiled code over all cores.

    Row r is pieces[0] + fmt(table[r, 0]) + pieces[1] + ... + fmt(table[r, C-1]) + pieces[C],
    fmt giving repr's text (see `kernels`).  `pieces` is a sequence of C+1
    bytes (str is encoded as UTF-8).  Returns (buf, ends): buf a 1-D uint8 array with all
    rows back to back, ends (T,) int64 with row r = buf[ends[r-1]:ends[r]] and
    ends[-1] == len(buf).
    """
    parts = list(_text_parts(table, pieces))
    if len(parts) == 1:
        return parts[0]
    offsets = np.cumsum([0] + [len(buf) for buf, _ in parts[:-1]])
    return (np.concatenate([np.empty(0, np.uint8)] + [buf for buf, _ in parts]),
            np.concatenate([np.empty(0, np.int64)]
                           + [ends + off for (_, ends), off in zip(parts, offsets)]))


def format_bytes(table, pieces) -> bytes:
    """All rows of `format_rows(table, pieces)` joined, as bytes."""
    return format_rows(table, pieces)[0].tobytes()


def format_float(x) -> str:
    """One value as `format_rows` writes it: repr(float(x))."""
    return format_bytes(np.array([[x]], dtype=np.float64), (b"", b"")).decode("ascii")


# ---- CSV -------------------------------------------------------------------------------

def write_csv(f, chunks, N: int, names=FEEDFORWARD.names):
    """One header row, t first; every number as Python's repr writes it (the shortest text
    that reads back as the same double), formatted in compiled code."""
    f.write((",".join(column_names(N, names)) + "\n").encode())
    pieces = [b""] + [b","] * (len(names) * N) + [b"\n"]
    for part in chunks:
        for buf, _ in _text_parts(part.table(), pieces, _ROWS):
            f.write(buf.data)


# ---- MCAP ------------------------------------------------------------------------------

def message_schema(robot, kind=FEEDFORWARD) -> dict:
    N = robot.N
    u = units(robot, kind)
    props = {"t": {"type": "number", "description": "time, s"}}
    for q in kind.quantities:
        props[q.name] = {"type": "array", "items": {"type": "number"}, "minItems": N,
                         "maxItems": N,
                         "description": f"{q.description}; per joint, units {', '.join(u[q.name])}"}
    return {"title": kind.schema_name, "type": "object", "properties": props,
            "required": list(props)}


def metadata(robot, traj, kind=FEEDFORWARD, extra=None) -> dict:
    meta = {"version": VERSION, "kind": kind.name, "robot": robot.name,
            "trajectory": traj.name,
            # file names only: the same inputs give the same bytes from any directory
            "robot_file": Path(str(robot.source.get("file", ""))).name,
            "trajectory_file": Path(str(traj.source.get("file", ""))).name,
            "joint_names": json.dumps(list(robot.joint_names)),
            "joint_types": json.dumps(["prismatic" if p else "revolute" for p in robot.prismatic]),
            "units": json.dumps(units(robot, kind)),
            "samples": str(traj.num_samples), "sample_time": repr(traj.sample_time)}
    meta.update({k: str(v) for k, v in (extra or {}).items()})
    return meta


JOINT_STATES_TOPIC = "/ejnea/joint_states"
JOINT_STATE = "sensor_msgs/msg/JointState"
# The full ROS 2 definition, dependencies after a line of 80 '=' (the ros2msg convention).
JOINT_STATE_MSGDEF = "\n".join([
    "std_msgs/Header header", "string[] name", "float64[] position", "float64[] velocity",
    "float64[] effort", "=" * 80, "MSG: std_msgs/Header",
    "builtin_interfaces/Time stamp", "string frame_id", "=" * 80,
    "MSG: builtin_interfaces/Time", "int32 sec", "uint32 nanosec", ""])


def joint_state_messages(names, t, position, velocity, effort):
    """sensor_msgs/msg/JointState in ROS 2 CDR (little endian), one message per sample,
    as one (T, size) uint8 array: every message has the same layout (the names and N are
    fixed), so a template is filled column-wise, with no loop over samples.

    Layout (alignment counted from the end of the 4-byte encapsulation header):
    int32 sec, uint32 nanosec, string frame_id "", uint32 count + each name as uint32
    length + bytes + NUL (aligned to 4), then position, velocity, effort: uint32 count,
    padding to 8, float64 x N."""
    N = len(names)
    body = bytearray(8) + struct.pack("<I", 1) + b"\0"        # stamp, frame_id ""

    def align(n):
        body.extend(bytes(-len(body) % n))

    align(4)
    body += struct.pack("<I", N)
    for name in names:
        align(4)
        text = name.encode() + b"\0"
        body += struct.pack("<I", len(text)) + text
    starts = []
    for _ in range(3):
        align(4)
        body += struct.pack("<I", N)
        align(8)
        starts.append(4 + len(body))
        body += bytes(8 * N)
    template = np.frombuffer(b"\x00\x01\x00\x00" + bytes(body), np.uint8)
    T = len(t)
    msgs = np.tile(template, (T, 1))
    ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
    msgs[:, 4:8] = (ns // 1_000_000_000).astype("<i4").view(np.uint8).reshape(T, 4)
    msgs[:, 8:12] = (ns % 1_000_000_000).astype("<u4").view(np.uint8).reshape(T, 4)
    for start, x in zip(starts, (position, velocity, effort)):
        msgs[:, start:start + 8 * N] = np.asarray(x, "<f8").view(np.uint8).reshape(T, 8 * N)
    return msgs


# zstd level 1, not the library's default 3, with a 2^17-byte window (a chunk is 2^20)
# and a 2^12-entry hash table: on these messages it compresses 2.9 times as fast as
# level 3, and the file is 11 % smaller.
ZSTD_LEVEL = 1
ZSTD_PARAMS = {"window_log": 17, "hash_log": 12}


def json_pieces(N: int, names):
    """The literal text around the numbers of a JSON message {"t":..,"q":[..],...}."""
    pieces = [b'{"t":']
    for j, q in enumerate(names):
        pieces.append(("]," if j else ",").encode() + f'"{q}":['.encode())
        pieces += [b","] * (N - 1)
    return pieces + [b"]}"]


def write_mcap(f, chunks, robot, traj, attachments=(), kind=FEEDFORWARD, extra=None):
    """One JSON message per sample on the layout's topic, with a jsonschema schema,
    log_time = publish_time = t in ns; metadata 'ejnea'; the input files attached.
    Messages go to the file in bulk: text formatted in compiled code, records and chunks
    built with arrays (`mcapw`, the same bytes as mcap's own Writer)."""
    from .mcapw import BulkWriter    # the mcap library loads for MCAP files only (~0.1 s)

    N = robot.N
    w = BulkWriter(f, zstd_level=ZSTD_LEVEL, zstd_params=ZSTD_PARAMS, threads=cores())
    w.start(profile="", library=f"ejnea {VERSION}")
    schema = w.register_schema(kind.schema_name, "jsonschema",
                               json.dumps(message_schema(robot, kind)).encode())
    channel = w.register_channel(kind.topic, "json", schema)
    joint_states = None
    if kind is FEEDFORWARD:
        js_schema = w.register_schema(JOINT_STATE, "ros2msg", JOINT_STATE_MSGDEF.encode())
        joint_states = w.register_channel(JOINT_STATES_TOPIC, "cdr", js_schema)
    pieces = json_pieces(N, kind.names)
    seq = 0
    for part in chunks:
        T = len(part.t)
        ns = np.round(part.t * 1e9).astype(np.int64)
        seqs = np.arange(seq, seq + T, dtype=np.uint32)
        if joint_states is not None:
            msgs = joint_state_messages(robot.joint_names, part.t, part.theta_m, part.dtheta_m,
                                        part.tau)
            w.add_messages(joint_states, ns, ns, seqs, msgs.reshape(-1),
                           np.arange(1, T + 1) * msgs.shape[1])
        lo = 0
        for buf, ends in _text_parts(part.table(), pieces, _ROWS):
            hi = lo + len(ends)
            w.add_messages(channel, ns[lo:hi], ns[lo:hi], seqs[lo:hi], buf, ends)
            lo = hi
        seq += T
    w.add_metadata("ejnea", metadata(robot, traj, kind, extra))
    urdf = robot.source.get("urdf")
    for path in list(attachments) + ([urdf] if urdf else []):
        if isinstance(path, (str, os.PathLike)):
            p = Path(path)
            kind = "application/xml" if p.suffix.lower() in (".urdf", ".xml") else "application/yaml"
            stamp = p.stat().st_mtime_ns       # the file's own time: reruns give the same bytes
            w.add_attachment(create_time=stamp, log_time=stamp, name=p.name, media_type=kind,
                             data=p.read_bytes())
    w.finish()


# ---- reading back ----------------------------------------------------------------------

def read_result(path):
    """(t, {quantity: (T, N)}, metadata) from an ejnea CSV or MCAP file."""
    path = Path(path)
    fmt = output_format(path)
    if not path.is_file():
        raise OutputError(f"{path}: no such file")
    try:
        return _read_csv(path) if fmt == "csv" else _read_mcap(path)
    except OutputError:
        raise
    except Exception as e:  # a damaged or foreign file: say so in one line
        raise OutputError(f"{path}: not an ejnea result file ({type(e).__name__}: {e})") from None


def _read_csv(path):
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    if not header or header[0] != "t" or len(header) < 2:
        raise OutputError(f"{path}: not an ejnea result file (the header must start with 't')")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    groups = {}
    for i, name in enumerate(header[1:], start=1):
        q, _, j = name.rpartition("_")
        if not q or not j.isdigit():
            raise OutputError(f"{path}: not an ejnea result file (column '{name}')")
        groups.setdefault(q, []).append(i)
    series = {q: data[:, idx] for q, idx in groups.items()}
    kind = kind_of(None, series).name
    return data[:, 0], series, {"kind": kind, "robot": "", "trajectory": "", "file": str(path)}


def _read_mcap(path):
    from mcap.reader import make_reader    # for MCAP files only, as in write_mcap

    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {}
        for m in reader.iter_metadata():
            if m.name == "ejnea":
                meta = dict(m.metadata)
        topics = [FEEDFORWARD.topic, TRACK.topic]
        rows = [json.loads(msg.data) for _, _, msg in reader.iter_messages(topics=topics)]
    if not rows:
        raise OutputError(f"{path}: not an ejnea result file (no messages on {' or '.join(topics)})")
    t = np.array([r["t"] for r in rows])
    series = {k: np.array([r[k] for r in rows], float) for k in rows[0] if k != "t"}
    for k in ("joint_names", "joint_types", "units"):
        if k in meta:
            meta[k] = json.loads(meta[k])
    meta["file"] = str(path)
    return t, series, meta
