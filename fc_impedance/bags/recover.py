"""Recover a bag whose recorder died without closing it (kill -9, power loss): ``python -m fc_impedance.bags.recover``.

Such a bag has no metadata.yaml and its MCAP file ends without summary or footer, somewhere inside the chunk that
was being written. This module scans the file from the start with the mcap library's non-seeking StreamReader, keeps
every record up to the first one that is cut off or unreadable, and writes what it found as a new, complete bag
(indexed MCAP + rebuilt metadata.yaml, through the same BagWriter as the recorder): same topics, types, message
definitions, offered QoS, receive times and message order. The damaged bag is left as it was.

What is lost is what never reached the disk: the chunk being filled when the process died (at most 1 MiB of messages,
about 1.5 s of the graph at 1 kHz) and, if the file was cut inside a chunk, that chunk. A record that ends exactly
at the end of the file outside a chunk cannot be told from a cut-off one and is dropped too.

Usage: ``python -m fc_impedance.bags.recover BAG_DIR [--out NEW_DIR]`` (default NEW_DIR: BAG_DIR-recovered).
"""

import argparse
import io
import struct
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import yaml
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from fc_impedance.bags import BagError
from fc_impedance.bags.writer import BagWriter, qos_from_yaml

_KEPT = (Schema, Channel, Message)
_MAGIC = b'\x89MCAP0\r\n'


def _chunk_records(chunk: Chunk) -> list:
    """Schema, Channel and Message records of a chunk that is complete on disk; ValueError if it is not."""
    if chunk.compression == '':
        data = chunk.data
    elif chunk.compression == 'zstd':
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == 'lz4':
        data = lz4.frame.decompress(chunk.data)
    else:
        raise ValueError(f'unsupported chunk compression {chunk.compression!r}')
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f'chunk cut off ({len(data)} of {chunk.uncompressed_size} bytes)')
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError('chunk checksum mismatch')
    records = []
    try:
        for record in StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True).records:
            if isinstance(record, _KEPT):
                records.append(record)
    except EndOfFile:
        pass  # a chunk's records simply end with its data
    return records


class McapScan:
    """The Schema, Channel and Message records of one MCAP file, in file order, up to the first damaged record."""

    def __init__(self, path):
        self.path = Path(path)
        self.size = self.path.stat().st_size
        self.complete = False      # the data section ended properly (DataEnd or Footer reached)
        self.stopped: str = ''     # why the scan stopped early
        self.valid_bytes = 0       # bytes up to the end of the last record kept

    def records(self):
        with self.path.open('rb') as stream:
            reader = iter(StreamReader(stream, emit_chunks=True).records)
            first = True
            while True:
                try:
                    record = next(reader)
                except StopIteration:
                    self.complete = True
                    return
                except (McapError, struct.error, ValueError, EOFError, OSError) as error:
                    if first:
                        raise BagError(f'{self.path} is not a readable MCAP file: {error}') from None
                    self.stopped = ('the file ends without summary or footer (the recorder did not close it)'
                                    if isinstance(error, EndOfFile) else
                                    f'unreadable record after byte {self.valid_bytes}: {type(error).__name__} {error}')
                    return
                first = False
                at_end = stream.tell() >= self.size
                if isinstance(record, (DataEnd, Footer)):
                    self.complete = True
                    return
                if isinstance(record, Chunk):
                    try:
                        inner = _chunk_records(record)
                    except (ValueError, McapError, struct.error, zstandard.ZstdError, RuntimeError) as error:
                        self.stopped = f'last chunk unreadable ({error}) at byte {stream.tell()}'
                        return
                    self.valid_bytes = stream.tell()
                    yield from inner
                elif isinstance(record, _KEPT):
                    if at_end:
                        self.stopped = f'{type(record).__name__} record cut off at the end of the file'
                        return
                    self.valid_bytes = stream.tell()
                    yield record
                elif not at_end:
                    self.valid_bytes = stream.tell()


@dataclass
class RecoveryReport:
    source: Path
    output: Path
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        topics = ', '.join(f'{topic}={count}' for topic, count in self.counts.items()) or 'no topics'
        return (f'recovered {self.message_count} messages from {self.source} into {self.output} ({topics})'
                + ''.join(f'\n  {note}' for note in self.notes))


def mcap_files(bag) -> list[Path]:
    """The MCAP files of a bag directory (from metadata.yaml when it is readable, else every *.mcap), or the file."""
    bag = Path(bag)
    if bag.is_file():
        return [bag]
    if not bag.is_dir():
        raise BagError(f'no bag at {bag}')
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        files = [bag / name for name in info['relative_file_paths']]
        if all(f.is_file() for f in files):
            return files
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        pass
    files = sorted(bag.glob('*.mcap'))
    if not files:
        raise BagError(f'{bag} holds no .mcap file: only MCAP bags can be recovered')
    return files


def recover(bag, output=None) -> RecoveryReport:
    """Write what the (possibly damaged) MCAP bag ``bag`` holds into the new bag ``output`` (default:
    ``<bag>-recovered``). Refuses an existing ``output``."""
    bag = Path(bag)
    files = mcap_files(bag)
    base = bag if bag.is_dir() else bag.with_suffix('')
    output = Path(output) if output is not None else base.with_name(base.name + '-recovered')
    for path in files:
        with path.open('rb') as stream:
            if stream.read(len(_MAGIC)) != _MAGIC:
                raise BagError(f'{path} is not an MCAP file (no MCAP magic at its start)')
    report = RecoveryReport(bag, output)
    writer = BagWriter(output).open()
    try:
        connections = {}
        for path in files:
            scan = McapScan(path)
            schemas, channels = {}, {}
            orphans = 0
            for record in scan.records():
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    _connection(writer, connections, record, schemas, path)
                else:
                    channel = channels.get(record.channel_id)
                    if channel is None or channel.topic not in connections:
                        orphans += 1
                        continue
                    writer.write(connections[channel.topic], record.log_time, record.data)
            state = 'complete' if scan.complete else f'cut off after byte {scan.valid_bytes} of {scan.size}'
            report.notes.append(f'{path.name}: {state}' + (f' ({scan.stopped})' if scan.stopped else ''))
            if orphans:
                report.notes.append(f'{path.name}: {orphans} messages of unknown channels skipped')
        writer.set_custom_data('fc_impedance.recovered_from', str(bag))
    finally:
        writer.close()
    report.counts = writer.counts
    return report


def _connection(writer: BagWriter, connections: dict, channel: Channel, schemas: dict, path: Path) -> None:
    if channel.topic in connections:
        return
    schema = schemas.get(channel.schema_id)
    if schema is None:
        return  # its messages are counted as orphans
    if schema.encoding not in ('ros2msg', ''):
        raise BagError(f'{path}: schema {schema.name} is encoded {schema.encoding!r}; only ros2msg is supported')
    msgdef = schema.data.decode('utf-8') or None
    connections[channel.topic] = writer.add_connection(
        channel.topic, schema.name, msgdef=msgdef,
        offered_qos=qos_from_yaml(channel.metadata.get('offered_qos_profiles', '')))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m fc_impedance.bags.recover',
        description='Rebuild a complete bag (MCAP with summary + metadata.yaml) from one whose recorder was killed. '
                    'The damaged bag is not changed.')
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('--out', help='new bag directory to write (default: BAG-recovered); must not exist')
    args = parser.parse_args(argv)
    try:
        report = recover(args.bag, args.out)
    except BagError as error:
        print(f'recover: error: {error}', file=sys.stderr)
        return 2
    print(report.summary())
    return 0


if __name__ == '__main__':
    sys.exit(main())
