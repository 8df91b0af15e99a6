"""BulkWriter against mcap.writer.Writer: the same bytes for the same calls, for random call
sequences, all three compressions and several chunk sizes; and files that read back."""
import io
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor

import lz4.frame
import numpy as np
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Footer, MessageIndex
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from ejnea_cli.io import mcapw
from ejnea_cli.io.mcapw import BulkWriter

CODECS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
MB = 1024 * 1024


def payload_source():
    """3 MB of JSON-like numeric text followed by 3 MB of random bytes to slice payloads from."""
    rng = np.random.default_rng(0)
    text = ",".join(f"{x!r}" for x in rng.normal(size=200_000)).encode()[:3 * MB]
    return np.frombuffer(text + rng.bytes(3 * MB), np.uint8)


SOURCE = payload_source()


def random_batch(rng, n, channels, large):
    """n messages on channels 1..channels: (channel_ids, log_times, publish_times,
    sequences, payloads); sizes mostly 0..3000 bytes, some 1-3 MB if `large`."""
    sizes = rng.integers(0, 3000, n)
    sizes[rng.random(n) < 0.05] = 0
    if large:
        sizes[rng.random(n) < 0.02] = rng.integers(MB, 3 * MB)
    starts = rng.integers(0, len(SOURCE) - sizes + 1)
    payloads = [SOURCE[s:s + k].tobytes() for s, k in zip(starts, sizes)]
    top = 2**64 if rng.random() < 0.3 else 10**12
    log_times = rng.integers(0, top, n, dtype=np.uint64)
    return (rng.integers(1, channels + 1, n), log_times,
            rng.integers(0, top, n, dtype=np.uint64),
            rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32), payloads)


def random_calls(rng, large):
    """A random sequence of writer calls as (name, args) tuples; 'messages' carries a batch
    and the points at which the bulk writer splits it into add_messages calls."""
    calls = [("start", ("", "test-library"))]
    schemas = channels = 0
    for _ in range(rng.integers(0, 12)):
        kind = rng.choice(["schema", "channel", "messages", "metadata", "attachment"],
                          p=[0.1, 0.15, 0.5, 0.1, 0.15])
        if kind == "messages" and channels == 0:
            kind = "channel"
        if kind == "channel" and channels == 3:
            kind = "schema"
        if kind == "schema":
            schemas += 1
            calls.append(("register_schema", (f"s{schemas}", "jsonschema",
                                              rng.bytes(rng.integers(0, 5000)))))
        elif kind == "channel":
            channels += 1
            meta = {"k": "v" * int(rng.integers(0, 50))} if rng.random() < 0.5 else {}
            calls.append(("register_channel", (f"/t{channels}", "json",
                                               int(rng.integers(0, schemas + 1)), meta)))
        elif kind == "messages":
            n = int(rng.integers(0, 400))
            cuts = np.sort(rng.integers(0, n + 1, rng.integers(0, 5)))
            calls.append(("messages", (random_batch(rng, n, channels, large), cuts)))
        elif kind == "metadata":
            calls.append(("add_metadata", ("m", {"a": "1", "b": "x" * int(rng.integers(0, 100))})))
        else:
            calls.append(("add_attachment", (1, 2, "a.yaml", "application/yaml",
                                             rng.bytes(rng.integers(0, 3000)))))
    return calls + [("finish", ())]


def write_reference(calls, compression, chunk_size):
    """The file from mcap.writer.Writer, one add_message per message."""
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=CODECS[compression])
    for name, args in calls:
        if name == "messages":
            for c, lt, pt, seq, data in zip(*args[0]):
                w.add_message(int(c), int(lt), data, int(pt), int(seq))
        else:
            getattr(w, name)(*args)
    return out.getvalue()


def write_bulk(calls, compression, chunk_size):
    """The file from BulkWriter, each batch split into several add_messages calls (a single
    message through add_message); checks that at most one chunk stays buffered."""
    out = io.BytesIO()
    w = BulkWriter(out, chunk_size=chunk_size, compression=compression)
    for name, args in calls:
        if name != "messages":
            getattr(w, name)(*args)
            continue
        (channels, log_times, publish_times, sequences, payloads), cuts = args
        for a, b in zip([0, *cuts], [*cuts, len(payloads)]):
            if b - a == 1:
                w.add_message(channels[a], log_times[a], payloads[a], publish_times[a],
                              sequences[a])
            else:
                part = payloads[a:b]
                w.add_messages(channels[a:b], log_times[a:b], publish_times[a:b],
                               sequences[a:b], np.frombuffer(b"".join(part), np.uint8),
                               np.cumsum([len(p) for p in part], dtype=np.int64))
            assert not w._open.has_messages or len(w._open) <= chunk_size
    return out.getvalue()


@pytest.mark.parametrize("compression", list(CODECS))
@pytest.mark.parametrize("chunk_size, seeds, large", [
    (100, range(4), False), (4096, range(4), False), (64 * 1024, range(3), False),
    (MB, range(3), True)])
def test_same_bytes_as_reference(compression, chunk_size, seeds, large):
    for seed in seeds:
        rng = np.random.default_rng([seed, chunk_size])
        calls = random_calls(rng, large)
        expected = write_reference(calls, compression, chunk_size)
        assert write_bulk(calls, compression, chunk_size) == expected, seed


@pytest.mark.parametrize("compression", list(CODECS))
def test_same_bytes_without_messages(compression):
    calls = [("start", ()), ("register_schema", ("s", "jsonschema", b"{}")),
             ("register_channel", ("/t", "json", 1)),
             ("messages", ((np.zeros(0, int),) * 4 + ([],), [])),
             ("add_metadata", ("m", {"a": "b"})),
             ("add_attachment", (0, 0, "x", "text/plain", b"xyz")), ("finish", ())]
    for chunk_size in (10, MB):
        assert (write_bulk(calls, compression, chunk_size)
                == write_reference(calls, compression, chunk_size))


def fixed_batch(sizes, channel=1):
    """Messages of the given sizes on one channel, log time = publish time = sequence = k."""
    k = np.arange(len(sizes))
    return (np.full(len(sizes), channel), k, k, k,
            [bytes([j % 256]) * n for j, n in enumerate(sizes)])


@pytest.mark.parametrize("compression", list(CODECS))
def test_same_bytes_when_records_fill_the_chunk(compression):
    """A schema that takes a chunk holding messages past chunk_size closes it; schemas alone
    past chunk_size do not (the chunk stays open for the next messages); records after the
    last message are only in the summary."""
    calls = [("start", ()), ("register_schema", ("big", "x", bytes(5000))),
             ("register_channel", ("/a", "json", 1)), ("messages", (fixed_batch([1000]), [])),
             ("register_schema", ("s2", "x", bytes(3000))),
             ("messages", (fixed_batch([10, 3000, 0, 20]), [1, 2])),
             ("register_channel", ("/b", "json", 2)), ("register_channel", ("/c", "json", 2)),
             ("messages", (fixed_batch([500, 500], 3), [])),
             ("register_schema", ("late", "x", bytes(9000))),
             ("register_channel", ("/d", "json", 0)), ("finish", ())]
    assert write_bulk(calls, compression, 4096) == write_reference(calls, compression, 4096)


def test_same_bytes_for_a_long_run(monkeypatch):
    """Many full default-size chunks per call, compressed in parallel batches; the first
    message is on the second channel (the statistics list channels by first message)."""
    monkeypatch.setattr(mcapw, "_BATCH_BYTES", 3 * MB)
    rng = np.random.default_rng(7)
    batch = random_batch(rng, 6000, 2, False)
    batch[0][0] = 2
    calls = [("start", ()), ("register_schema", ("s", "jsonschema", b"{}")),
             ("register_channel", ("/a", "json", 1)), ("register_channel", ("/b", "json", 1)),
             ("messages", (batch, [2500])), ("finish", ())]
    assert write_bulk(calls, "zstd", MB) == write_reference(calls, "zstd", MB)


@pytest.mark.parametrize("pending", [1, 2 * MB])
def test_same_bytes_whatever_waits_for_compression(monkeypatch, pending):
    """Chunks compressed in the background are written in order whether every call
    waits for them all (a cap of 1 byte) or several calls leave some waiting; metadata
    and attachments come after all of them."""
    monkeypatch.setattr(mcapw, "_PENDING_BYTES", pending)
    rng = np.random.default_rng(8)
    calls = [("start", ()), ("register_schema", ("s", "jsonschema", b"{}")),
             ("register_channel", ("/a", "json", 1))]
    for k in range(12):
        calls.append(("messages", (random_batch(rng, 700, 1, False), [])))
        if k == 5:
            calls.append(("add_metadata", ("m", {"k": str(k)})))
    calls += [("add_attachment", (1, 2, "a.yaml", "application/yaml", b"x: 1\n")),
              ("finish", ())]
    assert write_bulk(calls, "zstd", 64 * 1024) == write_reference(calls, "zstd", 64 * 1024)


def test_compressors_match_in_threads():
    """Compression in worker threads gives the bytes of the reference's one-shot calls."""
    data = [SOURCE[i:i + MB].tobytes() for i in range(0, 6 * MB, MB)]
    with ThreadPoolExecutor(2) as pool:
        for compress in (zstandard.compress, lz4.frame.compress):
            assert list(pool.map(compress, data)) == [compress(d) for d in data]


@pytest.mark.parametrize("compression", list(CODECS))
def test_reads_back(compression):
    """mcap.reader gives back the messages, statistics and chunk indexes; the CRCs and the
    message indexes are right."""
    calls = random_calls(np.random.default_rng(15), False)  # 783 messages on 3 channels
    data = write_bulk(calls, compression, 8192)
    sent = [m for name, args in calls if name == "messages" for m in zip(*args[0])]
    assert len(sent) > 500 and len({int(m[0]) for m in sent}) == 3

    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    got = [(ch.id, m.log_time, m.publish_time, m.sequence, m.data)
           for _, ch, m in reader.iter_messages(log_time_order=False)]
    assert got == [(int(c), int(lt), int(pt), int(seq), p) for c, lt, pt, seq, p in sent]

    summary = reader.get_summary()
    stats = summary.statistics
    assert stats.message_count == len(sent)
    counts = {}
    for c, *_ in sent:
        counts[int(c)] = counts.get(int(c), 0) + 1
    assert list(stats.channel_message_counts.items()) == list(counts.items())
    if sent:
        assert stats.message_start_time == min(int(m[1]) for m in sent)
        assert stats.message_end_time == max(int(m[1]) for m in sent)
    assert stats.chunk_count == len(summary.chunk_indexes)
    for index in summary.chunk_indexes:
        record = data[index.chunk_start_offset:index.chunk_start_offset + index.chunk_length]
        assert record[0] == 0x06 and struct.unpack_from("<Q", record, 1)[0] + 9 == len(record)
        assert index.compression == compression
    check_message_indexes(data)
    check_footer_crc(data)


def check_message_indexes(data):
    """Each MessageIndex entry after a chunk points at a Message record of that channel and
    log time in the decompressed chunk; every message is indexed once. Reading all records
    with validate_crcs also checks the chunk CRCs."""
    chunk = seen = None
    for record in StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records:
        if isinstance(record, Chunk):
            assert seen is None or seen == messages
            chunk, seen = decompress(record), 0
            messages = count_messages(chunk)
        elif isinstance(record, MessageIndex):
            for log_time, offset in record.records:
                opcode, _, channel, _, stamp = struct.unpack_from("<BQHIQ", chunk, offset)
                assert (opcode, channel, stamp) == (0x05, record.channel_id, log_time)
            seen += len(record.records)
    assert seen is None or seen == messages


def decompress(chunk):
    """The records of a Chunk record."""
    if chunk.compression == "zstd":
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    return lz4.frame.decompress(chunk.data) if chunk.compression == "lz4" else chunk.data


def count_messages(chunk):
    """The number of Message records among the records of a decompressed chunk."""
    pos = count = 0
    while pos < len(chunk):
        opcode, length = struct.unpack_from("<BQ", chunk, pos)
        count += opcode == 0x05
        pos += 9 + length
    return count


def check_footer_crc(data):
    """The Footer's summary CRC covers the summary section and the Footer's first fields."""
    footer = Footer.read(ReadDataStream(io.BytesIO(data[-8 - 20:-8])))
    summary = data[footer.summary_start:len(data) - 8 - 29]
    fields = struct.pack("<BQQQ", 0x02, 20, footer.summary_start, footer.summary_offset_start)
    assert footer.summary_crc == zlib.crc32(fields, zlib.crc32(summary))


@pytest.mark.parametrize("args, error", [
    (([1], [0], [0], [0], b"ab", [1]), ValueError),          # ends[-1] != len(buf)
    (([1, 1], [0, 0], [0, 0], [0, 0], b"ab", [2, 1]), ValueError),  # decreasing ends
    (([1], [-1], [0], [0], b"a", [1]), ValueError),          # negative time
    (([70000], [0], [0], [0], b"a", [1]), ValueError),       # channel id beyond u16
    (([1], [0.5], [0], [0], b"a", [1]), TypeError),          # float time
    (([1], [0], [0], [0], np.zeros(1, np.int16), [1]), TypeError),
])
def test_bad_arguments(args, error):
    w = BulkWriter(io.BytesIO())
    w.start()
    with pytest.raises(error):
        w.add_messages(*args)


def test_unknown_compression():
    with pytest.raises(ValueError, match="compression"):
        BulkWriter(io.BytesIO(), compression="bz2")


def test_empty_lists_and_a_path(tmp_path):
    """Plain empty lists are zero messages; a path is opened, written and closed."""
    calls = [("start", ()), ("register_channel", ("/t", "json", 0)),
             ("messages", (fixed_batch([3, 0, 5]), [])), ("finish", ())]
    w = BulkWriter(str(tmp_path / "a.mcap"))
    w.start()
    w.register_channel("/t", "json", 0)
    w.add_messages([], [], [], [], b"", [])
    w.add_messages([1, 1, 1], [0, 1, 2], [0, 1, 2], [0, 1, 2], b"\0\0\0\2\2\2\2\2", [3, 3, 8])
    w.finish()
    assert (tmp_path / "a.mcap").read_bytes() == write_reference(calls, "zstd", MB)
