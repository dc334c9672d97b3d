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
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Channel, Schema

from fc_impedance.bags import BagError
from fc_impedance.bags.mcap_scan import MCAP_MAGIC, McapScan
from fc_impedance.bags.writer import BagWriter, qos_from_yaml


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
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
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
