"""An MCAP writer that takes messages in bulk.

`BulkWriter` writes the same bytes as `mcap.writer.Writer` with its defaults (chunks of
1 MiB compressed with `zstandard.compress`, chunk CRCs, message, chunk, attachment and
metadata indexes, statistics, repeated schemas and channels, summary offsets, summary CRC)
for the same sequence of calls, but `add_messages` takes n messages as arrays: the n
Message records are built with one numpy header array and one compiled copy loop, the chunk
boundaries come from the cumulative record sizes, and the chunks are compressed on all
cores (each by the reference's own compression function, so the bytes are the same) in
the background: a call returns while its chunks are still being compressed, and they are
written, in order, by later calls once done.

Between calls the chunk being filled is held, as the reference does, and the full chunks
not written yet (at most _PENDING_BYTES of them).
"""
import os
import struct
import zlib
from collections import Counter, deque
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from io import BufferedWriter, RawIOBase
from typing import NamedTuple

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer,
                          Header, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC

from .compiled import scatter_records

# Message record (opcode 0x05): u8 opcode, u64 record length, u16 channel_id, u32 sequence,
# u64 log_time, u64 publish_time, then the payload up to the end of the record.
_MESSAGE_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel_id", "<u2"),
                            ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
_MESSAGE_FIELDS = _MESSAGE_HEADER.itemsize - 9  # the 22 header bytes that the length counts

# MessageIndex record (opcode 0x07): u8 opcode, u64 record length, u16 channel_id,
# u32 byte length of the entries, then one entry per message of the channel in the chunk:
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])  # offset in the chunk

_COMPRESSORS = {"zstd": zstandard.compress, "lz4": lz4.frame.compress, "": lambda data: data}

# The chunks of one add_messages call are built and compressed in batches of about this
# many uncompressed bytes, which bounds the memory used beyond the caller's arrays.
_BATCH_BYTES = 32 * 1024 * 1024
# Full chunks waiting for their compression, at most (uncompressed bytes): a call that
# would leave more waits for the oldest.
_PENDING_BYTES = 2 * _BATCH_BYTES


class _Messages(NamedTuple):
    """The n messages of one add_messages call: message k is buf[starts[k]:ends[k]]."""
    channels: np.ndarray
    log_times: np.ndarray
    publish_times: np.ndarray
    sequences: np.ndarray
    buf: np.ndarray
    starts: np.ndarray
    ends: np.ndarray


class _Chunk(NamedTuple):
    """The uncompressed records of a chunk (a bytearray or uint8 array) and, per message,
    its channel, log time and the offset of its Message record in `data`."""
    data: object
    channels: np.ndarray
    log_times: np.ndarray
    offsets: np.ndarray


class _OpenChunk:
    """The chunk being filled: its records so far and the index entries of its messages."""

    def __init__(self):
        self.data = bytearray()
        self._entries = []

    def __len__(self):
        return len(self.data)

    @property
    def has_messages(self):
        return bool(self._entries)

    def add_record(self, record):
        """Append a Schema or Channel record."""
        self.data += record

    def add_messages(self, records, channels, log_times, offsets):
        """Append Message records; `offsets` are their starts within `records`."""
        self._entries.append((channels, log_times, offsets + len(self.data)))
        self.data += memoryview(records)  # not `+= records`: numpy would add elementwise

    def take(self):
        """The chunk as a `_Chunk`; this object starts a new, empty chunk."""
        channels, log_times, offsets = (np.concatenate(f) for f in zip(*self._entries))
        chunk = _Chunk(self.data, channels, log_times, offsets)
        self.data, self._entries = bytearray(), []
        return chunk


class BulkWriter:
    """An MCAP writer that takes messages in bulk (arrays), producing the same bytes as
    mcap.writer.Writer with its defaults for the same sequence of calls.

    `stream` is a binary file object (or a path, opened here and closed by `finish`);
    `compression` is "zstd", "lz4" or "" (none); `zstd_level` None is the reference's
    `zstandard.compress` (level 3), else that zstd level, refined by `zstd_params`
    (zstandard.ZstdCompressionParameters fields, e.g. hash_log) if given; the bytes then
    differ from the reference's, the records do not.  `threads`: how many compress at
    once (default: one per core)."""

    def __init__(self, stream, chunk_size=1024 * 1024, compression="zstd", zstd_level=None,
                 zstd_params=None, threads=None):
        if compression not in _COMPRESSORS:
            raise ValueError(f"unknown compression {compression!r} (valid: 'zstd', 'lz4', '')")
        self._compress = _COMPRESSORS[compression]
        if compression == "zstd" and zstd_level is not None:
            self._compress = partial(_zstd_at, zstandard.ZstdCompressionParameters.from_level(
                zstd_level, **(zstd_params or {})))
        self._should_close = isinstance(stream, (str, os.PathLike))
        if self._should_close:
            stream = open(stream, "wb")
        elif isinstance(stream, RawIOBase):
            stream = BufferedWriter(stream)
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._pool = ThreadPoolExecutor(threads or os.cpu_count() or 1)
        self._open = _OpenChunk()
        self._pending, self._pending_bytes = deque(), 0   # (chunk, compression job)
        self._schemas, self._channels = {}, {}
        self._chunk_indexes, self._attachment_indexes, self._metadata_indexes = [], [], []
        self._stats = Statistics(
            attachment_count=0, channel_count=0, channel_message_counts=Counter(), chunk_count=0,
            message_count=0, message_end_time=0, message_start_time=0, metadata_count=0,
            schema_count=0)

    def start(self, profile="", library=LIBRARY_IDENTIFIER):
        """Write the magic and the Header record."""
        self._stream.write(MCAP0_MAGIC)
        self._stream.write(_record(Header(profile=profile, library=library)))

    def register_schema(self, name, encoding, data):
        """Add a Schema record to the current chunk; returns its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas[schema.id] = schema
        self._stats.schema_count += 1
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic, message_encoding, schema_id, metadata=None):
        """Add a Channel record to the current chunk; returns its id (1, 2, ...)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, metadata=metadata or {},
                          schema_id=schema_id)
        self._channels[channel.id] = channel
        self._stats.channel_count += 1
        self._add_to_chunk(channel)
        return channel.id

    def add_messages(self, channel_ids, log_times, publish_times, sequences, buf, ends):
        """Add n messages: message k has payload buf[ends[k-1]:ends[k]] (from 0 for k = 0,
        ends[-1] == len(buf)); channel_ids, log_times, publish_times (ns) and sequences are
        (n,) integer arrays or scalars for all n. Full chunks are compressed and written;
        the rest stays in the current chunk."""
        msgs = _as_messages(channel_ids, log_times, publish_times, sequences, buf, ends)
        n = len(msgs.ends)
        if n == 0:
            return
        self._count(msgs)
        cum = np.cumsum(msgs.ends - msgs.starts + _MESSAGE_HEADER.itemsize)  # record bytes
        begin = 0
        for batch in _batches(_chunk_ends(cum, len(self._open), self._chunk_size), cum):
            self._write_chunks(self._split(msgs, begin, batch))
            begin = batch[-1]
        if begin < n:
            records, starts = _message_records(msgs, begin, n)
            self._open.add_messages(records, msgs.channels[begin:], msgs.log_times[begin:],
                                    starts[:-1])

    def add_message(self, channel_id, log_time, data, publish_time, sequence=0):
        """Add one message (the same arguments as mcap.writer.Writer.add_message)."""
        self.add_messages(channel_id, log_time, publish_time, sequence, data, [len(data)])

    def add_metadata(self, name, data):
        """Write a Metadata record (outside the current chunk, as the reference does)."""
        self._write_ready(everything=True)
        offset = self._stream.tell()
        record = _record(Metadata(name=name, metadata=data))
        self._stream.write(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))
        self._stats.metadata_count += 1

    def add_attachment(self, create_time, log_time, name, media_type, data):
        """Write an Attachment record (outside the current chunk, as the reference does)."""
        self._write_ready(everything=True)
        offset = self._stream.tell()
        record = _record(Attachment(create_time=create_time, log_time=log_time, name=name,
                                    media_type=media_type, data=data))
        self._stream.write(record)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=len(record), log_time=log_time, create_time=create_time,
            data_size=len(data), name=name, media_type=media_type))
        self._stats.attachment_count += 1

    def finish(self):
        """Write the last chunk (unless it has no messages), DataEnd, the summary section,
        the Footer and the closing magic. The stream is left open unless it was a path."""
        if self._open.has_messages:
            self._write_chunks([self._open.take()])
        self._write_ready(everything=True)
        self._pool.shutdown()
        self._stream.write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._stream.tell()
        summary, offset_start = _summary(summary_start, [
            (Opcode.SCHEMA, self._schemas.values()),
            (Opcode.CHANNEL, self._channels.values()),
            (Opcode.STATISTICS, [self._stats]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes)])
        self._stream.write(summary)
        self._stream.write(_footer(summary, summary_start, offset_start))
        self._stream.write(MCAP0_MAGIC)
        if self._should_close:
            self._stream.close()

    def _add_to_chunk(self, record):
        """Append a Schema or Channel record to the current chunk and close the chunk if it
        now exceeds chunk_size and holds messages (the reference's rule)."""
        self._open.add_record(_record(record))
        if len(self._open) > self._chunk_size and self._open.has_messages:
            self._write_chunks([self._open.take()])

    def _count(self, msgs):
        """Update the statistics: counts, time range, and per-channel counts with the
        channels in order of their first message."""
        stats = self._stats
        first_time = int(msgs.log_times.min())
        stats.message_start_time = (first_time if stats.message_count == 0
                                    else min(first_time, stats.message_start_time))
        stats.message_end_time = max(int(msgs.log_times.max()), stats.message_end_time)
        stats.message_count += len(msgs.ends)
        ids, first, counts = np.unique(msgs.channels, return_index=True, return_counts=True)
        stats.channel_message_counts.update(
            {int(ids[j]): int(counts[j]) for j in np.argsort(first)})

    def _split(self, msgs, begin, ends):
        """The chunks that close after messages ends[0]-1, ends[1]-1, ... (begin..ends[-1]
        in all), built with one records array; the first chunk of the call completes the
        current chunk."""
        records, starts = _message_records(msgs, begin, ends[-1])
        chunks = []
        for a, b in zip([begin] + ends[:-1], ends):
            lo, hi = starts[a - begin], starts[b - begin]
            part = (records[lo:hi], msgs.channels[a:b], msgs.log_times[a:b],
                    starts[a - begin:b - begin] - lo)
            if a == 0:
                self._open.add_messages(*part)
                chunks.append(self._open.take())
            else:
                chunks.append(_Chunk(*part))
        return chunks

    def _write_chunks(self, chunks):
        """Queue the chunks for compression on the writer's threads; write those that are
        done."""
        for chunk in chunks:
            self._pending.append((chunk, self._pool.submit(_pack, self._compress, chunk.data)))
            self._pending_bytes += len(chunk.data)
        self._write_ready()

    def _write_ready(self, everything=False):
        """Write the compressed chunks, in order, as far as they are done; wait for the
        oldest while more than _PENDING_BYTES wait (or until all are written)."""
        while self._pending and (everything or self._pending_bytes > _PENDING_BYTES
                                 or self._pending[0][1].done()):
            chunk, job = self._pending.popleft()
            self._pending_bytes -= len(chunk.data)
            self._write_chunk(chunk, *job.result())

    def _write_chunk(self, chunk, compressed, crc):
        """Write a Chunk record and its MessageIndex records; keep its ChunkIndex."""
        start = self._stream.tell()
        header = _chunk_header(self._compression, chunk, crc, len(compressed))
        self._stream.write(header)
        self._stream.write(compressed)
        length = len(header) + len(compressed)
        indexes, index_offsets = _message_indexes(chunk, start + length)
        self._stream.write(indexes)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=int(chunk.log_times.min()),
            message_end_time=int(chunk.log_times.max()),
            chunk_start_offset=start, chunk_length=length,
            message_index_offsets=index_offsets, message_index_length=len(indexes),
            compression=self._compression, compressed_size=len(compressed),
            uncompressed_size=len(chunk.data)))
        self._stats.chunk_count += 1


def _record(record):
    """The bytes of one record (an mcap.records object)."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _unsigned(values, n, dtype, name):
    """`values` (an integer array or scalar) as an (n,) array of the unsigned `dtype`."""
    a = np.asarray(values)
    if a.dtype.kind not in "iu" and a.size:  # (an empty list is a float array)
        raise TypeError(f"{name}: integers expected, got {a.dtype}")
    a = np.broadcast_to(a, (n,))
    if n and (a.min() < 0 or a.max() > np.iinfo(dtype).max):
        raise ValueError(f"{name}: values outside 0..{np.iinfo(dtype).max}")
    return a.astype(dtype, copy=False)


def _as_messages(channel_ids, log_times, publish_times, sequences, buf, ends):
    """Check and convert the arguments of add_messages."""
    if isinstance(buf, np.ndarray):
        if buf.dtype != np.uint8 or buf.ndim != 1:
            raise TypeError(f"buf: a 1-D uint8 array expected, got {buf.dtype} {buf.shape}")
        buf = np.ascontiguousarray(buf)
    else:
        buf = np.frombuffer(buf, np.uint8)
    ends = np.asarray(ends)
    if ends.ndim != 1 or (ends.dtype.kind not in "iu" and ends.size):
        raise TypeError("ends: a 1-D integer array expected")
    ends = ends.astype(np.int64)
    starts = np.concatenate(([0], ends[:-1]))
    n = len(ends)
    if n and (ends[-1] != len(buf) or (ends < starts).any()):
        raise ValueError(f"ends: must be non-decreasing, from 0 up to len(buf) = {len(buf)}")
    if n == 0 and len(buf):
        raise ValueError("buf: no messages (ends is empty) but buf is not")
    return _Messages(_unsigned(channel_ids, n, np.uint16, "channel_ids"),
                     _unsigned(log_times, n, np.uint64, "log_times"),
                     _unsigned(publish_times, n, np.uint64, "publish_times"),
                     _unsigned(sequences, n, np.uint32, "sequences"), buf, starts, ends)


def _chunk_ends(cum, open_bytes, chunk_size):
    """The message indices (exclusive) after which chunks close, for messages of cumulative
    record sizes `cum` added to a chunk holding `open_bytes`: the reference closes a chunk
    right after the record that makes its byte count exceed chunk_size."""
    ends, done, threshold = [], 0, chunk_size - open_bytes
    while True:
        k = int(np.searchsorted(cum, done + threshold, side="right"))
        if k == len(cum):
            return ends
        ends.append(k + 1)
        done, threshold = int(cum[k]), chunk_size


def _batches(ends, cum):
    """Split the chunk ends into runs of whole chunks of about _BATCH_BYTES or more of
    records (`cum`: cumulative record sizes)."""
    batch, done = [], 0
    for end in ends:
        batch.append(end)
        if cum[end - 1] - done >= _BATCH_BYTES:
            yield batch
            batch, done = [], cum[end - 1]
    if batch:
        yield batch


def _message_records(msgs, a, b):
    """The Message records of messages a..b-1 back to back, and the start of each record
    in them (with the total length appended)."""
    lengths = msgs.ends[a:b] - msgs.starts[a:b]
    starts = np.zeros(b - a + 1, np.int64)
    np.cumsum(lengths + _MESSAGE_HEADER.itemsize, out=starts[1:])
    header = np.empty(b - a, _MESSAGE_HEADER)
    header["opcode"] = Opcode.MESSAGE
    header["length"] = lengths + _MESSAGE_FIELDS
    header["channel_id"] = msgs.channels[a:b]
    header["sequence"] = msgs.sequences[a:b]
    header["log_time"] = msgs.log_times[a:b]
    header["publish_time"] = msgs.publish_times[a:b]
    records = np.empty(starts[-1], np.uint8)
    scatter_records(records, starts, header.view(np.uint8).reshape(b - a, -1), msgs.buf,
            msgs.starts[a:b], msgs.ends[a:b])
    return records, starts


def _zstd_at(params, data):
    """zstd with the given parameters (a compressor per call: they are not shared across
    threads)."""
    return zstandard.ZstdCompressor(compression_params=params).compress(data)


def _pack(compress, data):
    """The compressed data and the CRC-32 of the uncompressed data."""
    return compress(data), zlib.crc32(data)


def _chunk_header(compression, chunk, crc, compressed_size):
    """A Chunk record (opcode 0x06) up to its compressed records: u8 opcode, u64 record
    length, u64 message_start_time, u64 message_end_time, u64 uncompressed_size,
    u32 uncompressed_crc, compression (u32 length + UTF-8), u64 records length."""
    name = compression.encode()
    length = 8 + 8 + 8 + 4 + 4 + len(name) + 8 + compressed_size
    return (struct.pack("<BQQQQII", Opcode.CHUNK, length, int(chunk.log_times.min()),
                        int(chunk.log_times.max()), len(chunk.data), crc, len(name))
            + name + struct.pack("<Q", compressed_size))


def _message_indexes(chunk, start):
    """The MessageIndex records of a chunk, one per channel in order of first appearance
    in the chunk, and {channel_id: file offset of its record}, the first at `start`."""
    ids, first, inverse, counts = np.unique(chunk.channels, return_index=True,
                                            return_inverse=True, return_counts=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    by_channel = np.argsort(rank[inverse], kind="stable")
    entries = np.empty(len(by_channel), _INDEX_ENTRY)
    entries["log_time"] = chunk.log_times[by_channel]
    entries["offset"] = chunk.offsets[by_channel]
    parts, offsets, done = [], {}, 0
    for j in order:
        count = int(counts[j])
        offsets[int(ids[j])] = start
        parts.append(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + 16 * count, ids[j],
                                 16 * count) + entries[done:done + count].tobytes())
        start += len(parts[-1])
        done += count
    return b"".join(parts), offsets


def _summary(summary_start, groups):
    """The summary section: each (opcode, records) group, then one SummaryOffset record
    per group (also for empty groups, as the reference writes them); and the file offset
    of the first SummaryOffset record."""
    builder = RecordBuilder()
    offsets = []
    for opcode, records in groups:
        group_start = builder.count
        for record in records:
            record.write(builder)
        offsets.append(SummaryOffset(group_opcode=opcode,
                                     group_start=summary_start + group_start,
                                     group_length=builder.count - group_start))
    offset_start = summary_start + builder.count
    for offset in offsets:
        offset.write(builder)
    return builder.end(), offset_start


def _footer(summary, summary_start, offset_start):
    """The Footer record (opcode 0x02: u64 summary_start, u64 summary_offset_start,
    u32 summary_crc); the CRC covers the summary and the footer fields before it. The
    summary is never empty (it always holds the Statistics record)."""
    fields = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start)
    crc = zlib.crc32(fields, zlib.crc32(summary))
    return _record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                          summary_crc=crc))
