"""Reading orso-warp's MCAP files back (tests, benchmarks, your own analysis): decoded messages per
topic, metadata records, and a structural check.

``read_mcap`` decodes JSON channels to dicts and foxglove-sdk's protobuf messages with the
FileDescriptorSet stored in each schema; ``validate_mcap`` checks CRCs, footer and summary statistics.
"""

from __future__ import annotations

import io
import json
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap.records import Footer, Schema
from mcap.stream_reader import StreamReader


class _JsonDecoder(DecoderFactory):
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        return json.loads if message_encoding == "json" else None


class _ProtobufDecoder(DecoderFactory):
    """Decodes foxglove-sdk's protobuf messages with the FileDescriptorSet stored in each schema."""

    def __init__(self) -> None:
        self._cache: dict[int, Callable[[bytes], Any]] = {}

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "protobuf" or schema is None or schema.encoding != "protobuf":
            return None
        if schema.id not in self._cache:
            from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

            fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for fd in fds.file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            self._cache[schema.id] = cls.FromString
        return self._cache[schema.id]


def read_mcap(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """{topic: [(log_time_ns, message)]} in log-time order; JSON as dicts, Foxglove schemas as protobuf."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[_JsonDecoder(), _ProtobufDecoder()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    """{record name: metadata} of an MCAP file (an episode's task, arm, candidate code, config)."""
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def validate_mcap(path: Path) -> dict[str, int]:
    """Check an MCAP file's structure and return {topic: message count}; raise ValueError if broken.

    Checked: every record parses, chunk and data-section CRCs, the footer closes the file, the summary
    section exists with its CRC, and its statistics agree with the messages actually stored.
    """
    data = Path(path).read_bytes()
    footer, counted, channels = None, {}, {}
    try:
        for record in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            footer = record if isinstance(record, Footer) else footer
            if type(record).__name__ == "Channel":
                channels[record.id] = record.topic
            elif type(record).__name__ == "Message":
                counted[record.channel_id] = counted.get(record.channel_id, 0) + 1
    except Exception as e:  # any parse error means a broken file
        raise ValueError(f"{path}: unreadable MCAP: {e!r}") from e
    if footer is None or footer.summary_start == 0:
        raise ValueError(f"{path}: no footer or no summary section")
    # Summary CRC: from the summary start through the footer's summary_offset_start field.
    if footer.summary_crc != 0 and zlib.crc32(data[footer.summary_start:len(data) - 8 - 4]) != footer.summary_crc:
        raise ValueError(f"{path}: summary CRC mismatch")
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise ValueError(f"{path}: summary without statistics")
    if summary.statistics.message_count != sum(counted.values()):
        raise ValueError(f"{path}: statistics say {summary.statistics.message_count} messages, "
                         f"file holds {sum(counted.values())}")
    return {channels[c]: k for c, k in counted.items()}


__all__ = ["read_mcap", "read_metadata", "validate_mcap"]
