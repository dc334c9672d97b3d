"""Write rosbag2 bags (metadata.yaml version 9, MCAP storage) through rosbags' Writer — the format is not hand-made.

A bag is a directory ``NAME/`` holding ``metadata.yaml`` and ``NAME.mcap``. Per topic it stores the type, the
serialization format (cdr), the publishers' offered QoS profiles and the type description hash (RIHS01); the MCAP
schema of each type holds the complete ``ros2msg`` definition.

Message definitions are built the way Jazzy's rosbag2 builds them (``rosbag2_cpp::LocalMessageDefinitionSource``):
the installed ``share/<pkg>/msg/<Type>.msg`` text, comments and default values included, followed by each dependency
(sorted, depth first, each once) after a line of 80 ``=`` and ``MSG: <pkg>/<Type>``. Where the ``.msg`` files are not
installed, the definition comes from rosbags' Jazzy typestore (same fields, no comments). The type hash is computed
from the very text that is stored, so a reader that rebuilds the types from the bag (rosbags' AnyReader does, and
checks the hash) always agrees with it; for the installed Jazzy interfaces it equals the hash the graph reports.

Where the result differs from a bag written by Jazzy's ``ros2 bag record`` (rosbags offers no way to change these):

- metadata.yaml: ``ros_distro: rosbags`` instead of ``jazzy``; the storage file is ``NAME.mcap``, not ``NAME_0.mcap``.
- MCAP channels carry ``offered_qos_profiles`` but not ``topic_type_hash`` (the hash is in metadata.yaml).
- MCAP messages: ``publish_time`` equals ``log_time`` (receive time; Jazzy stores the send time) and ``sequence`` is 0.
- Chunks of 1 MiB (Jazzy: 768 KiB), zstd-compressed by default as Jazzy's MCAP defaults do (``compression='none'``
  turns it off).
- Schemas and channels are written inside the chunk being filled when they are added (the MCAP specification allows
  records of both kinds in chunks; rosbags and the mcap library read them, tested), and again in the summary. This
  keeps a bag cut off by a crash self-describing: every complete chunk on disk has its schemas and channels before
  or inside it.
"""

import errno
import functools
import os
import re
import struct
import sys
from importlib.metadata import version
from pathlib import Path

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from fc_impedance.bags import BagError, BagExistsError, BagWriteError
from fc_impedance.bags.mcap_scan import MCAP_MAGIC, McapScan

#: rosbag2 metadata version written (Jazzy writes 9).
ROSBAG2_VERSION = 9
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
COMPRESSIONS = ('none', 'zstd')

_DELIMITER = '=' * 80
# Field types of a .msg definition ("foo_msgs/Bar" in "foo_msgs/Bar[] bar"): the expression rosbag2 uses.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
                         'uint32', 'int64', 'uint64', 'string'})
_NS_PER_S = 1_000_000_000
#: Space kept free in every open bag (a file of zeros beside the MCAP, deleted at close): when the disk fills up, it is
#: what makes room for the footer and metadata.yaml of what is on disk (a few KiB for the graph's topics).
RESERVE_BYTES = 128 * 1024
RESERVE_NAME = '.fc_impedance_reserve'

# MCAP records that end a file without a summary section: Data End (data section crc 0 = not computed) and Footer
# (summary start 0 = no summary, readers then scan the data section), then the magic.
_DATA_END = struct.pack('<BQI', 0x0F, 4, 0)
_FOOTER_WITHOUT_SUMMARY = struct.pack('<BQQQI', 0x02, 20, 0, 0, 0) + MCAP_MAGIC
_ROSBAGS_VERSION = version('rosbags')


def interface_share_dirs() -> list[Path]:
    """Where installed interface definitions live: ``<prefix>/share`` of AMENT_PREFIX_PATH, then of this Python."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p] + [sys.prefix]
    dirs = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if share.is_dir() and share not in dirs:
            dirs.append(share)
    return dirs


def _read_installed_msg(name: str) -> tuple[str, str]:
    """(text, package) of ``pkg/Type`` or ``pkg/msg/Type`` from the installed .msg files; LookupError if absent."""
    parts = name.split('/')
    if len(parts) == 2:
        package, namespace, type_name = parts[0], 'msg', parts[1]
    elif len(parts) == 3:
        package, namespace, type_name = parts
    else:
        raise LookupError(name)
    for share in interface_share_dirs():
        path = share / package / namespace / f'{type_name}.msg'
        if path.is_file():
            return path.read_text(encoding='utf-8'), package
    raise LookupError(name)


def _dependencies(text: str, package: str) -> list[str]:
    found = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type not in _PRIMITIVES:
            found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


def _installed_definition(msgtype: str) -> str:
    seen = set()

    def append(name: str) -> str:
        text, package = _read_installed_msg(name)
        for dependency in _dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                text += f'\n{_DELIMITER}\nMSG: {dependency}\n' + append(dependency)
        return text

    return append(msgtype)


@functools.cache
def message_definition(msgtype: str) -> str:
    """Complete ``ros2msg`` definition of ``msgtype`` (e.g. 'sensor_msgs/msg/JointState'), as Jazzy stores it."""
    try:
        return _installed_definition(msgtype)
    except LookupError:
        pass
    store = get_typestore(Stores.ROS2_JAZZY)
    if msgtype not in store.fielddefs:
        raise BagError(f'no message definition for {msgtype!r}: install its interface package (share/<pkg>/msg) '
                       'or record only known types') from None
    return store.generate_msgdef(msgtype, ros_version=2)[0]


@functools.cache
def type_hash(msgtype: str, msgdef: str) -> str:
    """RIHS01 type description hash of ``msgtype`` as defined by the ``ros2msg`` text ``msgdef``."""
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(get_types_from_msg(msgdef, msgtype))
        return store.hash_rihs01(msgtype)
    except Exception as error:  # rosbags raises several parser errors; all mean a definition it cannot use
        raise BagError(f'cannot parse the message definition of {msgtype!r}: {error}') from None


def _qos_time(nanoseconds: int) -> QosTime:
    return QosTime(int(nanoseconds) // _NS_PER_S, int(nanoseconds) % _NS_PER_S)


def qos_from_profile(profile) -> Qos:
    """rosbags Qos of an rclpy QoSProfile (e.g. ``TopicEndpointInfo.qos_profile``); the enum values are rmw's."""
    return Qos(QosHistory(int(profile.history)), int(profile.depth), QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), _qos_time(profile.deadline.nanoseconds),
               _qos_time(profile.lifespan.nanoseconds), QosLiveliness(int(profile.liveliness)),
               _qos_time(profile.liveliness_lease_duration.nanoseconds), bool(profile.avoid_ros_namespace_conventions))


def _policy(enum, value):
    return enum(value) if isinstance(value, int) else enum[str(value).upper()]


def qos_from_yaml(text: str) -> list[Qos]:
    """QoS profiles of a rosbag2 ``offered_qos_profiles`` YAML text (version 8 numbers or version 9 names)."""
    profiles = yaml.safe_load(text) if text and text.strip() else []
    try:
        return [Qos(_policy(QosHistory, p['history']), int(p['depth']), _policy(QosReliability, p['reliability']),
                    _policy(QosDurability, p['durability']), QosTime(**p['deadline']), QosTime(**p['lifespan']),
                    _policy(QosLiveliness, p['liveliness']), QosTime(**p['liveliness_lease_duration']),
                    bool(p['avoid_ros_namespace_conventions'])) for p in profiles or []]
    except (KeyError, TypeError, ValueError) as error:
        raise BagError(f'malformed offered_qos_profiles {text!r}: {error}') from None


def _write_error_text(path: Path, error: OSError) -> str:
    name = errno.errorcode.get(error.errno, str(error.errno))
    return f'writing the bag {path} failed: {error.strerror or error} ({name})'


class BagWriter:
    """One new rosbag2 bag: ``open()``, ``add_connection()`` per topic, ``write()`` per message, ``close()``.

    ``close()`` is idempotent and also runs on leaving a ``with`` block, with or without an exception: what was
    written is kept as a complete bag. ``write`` takes the serialized (CDR) bytes as received; nothing is decoded.
    """

    def __init__(self, path, *, storage: str = 'mcap', compression: str = 'zstd'):
        if storage not in STORAGES:
            raise BagError(f'storage {storage!r} is not one of {sorted(STORAGES)}')
        if compression not in COMPRESSIONS:
            raise BagError(f'compression {compression!r} is not one of {list(COMPRESSIONS)}')
        if storage != 'mcap':
            compression = 'none'  # chunk compression is an MCAP feature; sqlite3 bags stay uncompressed
        self.path = Path(path)
        self.storage = storage
        self.compression = compression
        self._writer: Writer | None = None
        self._rosbags: Writer | None = None
        self._connections = {}
        self._chunk_list = self._file = None
        self._chunks_on_disk = 0
        self._sealed_counts = None  # topic -> messages on disk, once sealed after a write error
        self._sealed_custom = None

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    def open(self) -> 'BagWriter':
        if self._rosbags is not None:
            raise BagError(f'bag {self.path} was opened already')
        if self.path.exists():
            raise BagExistsError(f'{self.path} exists already: give a new output directory (bags are never '
                                 'overwritten)')
        if not self.path.parent.is_dir():
            raise BagError(f'the parent directory of {self.path} does not exist (or is not a directory): create it '
                           'first')
        writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=STORAGES[self.storage])
        if self.compression == 'zstd':
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            writer.open()
            self._reserve_space()
        except WriterError as error:
            raise BagExistsError(str(error)) from None
        except OSError as error:  # /proc, /sys, a read-only file system, no permission, no space: nothing was recorded
            self._remove_unused_output(writer)
            raise BagError(f'cannot create the bag {self.path}: {error.strerror or error} (errno '
                           f'{errno.errorcode.get(error.errno, error.errno)}): choose a writable directory with '
                           'free space') from None
        self._rosbags = self._writer = writer
        # Always a custom_data map: rosbags writes `custom_data: null` when empty, which a strict YAML map decoder
        # (rosbag2's is yaml-cpp) need not accept.
        writer.set_custom_data('fc_impedance.writer', f'fc_impedance BagWriter (rosbags {_ROSBAGS_VERSION})')
        # rosbags keeps the chunk being filled in memory and writes each finished chunk through a buffered file, so
        # up to a buffer's worth of the last finished chunk and its indexes could still sit in this process when it
        # is killed. Flushing after every chunk puts each finished chunk entirely on disk: a crash then loses only the
        # chunk being filled. These are rosbags 0.11's McapWriter attributes; without them (sqlite3, another version)
        # nothing is flushed early and a crash may cost up to one chunk more.
        storage = writer.storage
        self._chunk_list = getattr(storage, 'chunks', None)
        self._file = getattr(storage, 'bio', None)
        if not (isinstance(self._chunk_list, list) and hasattr(self._file, 'flush')):
            self._chunk_list = self._file = None
        self._chunks_on_disk = 0
        return self

    def _reserve_space(self) -> None:
        with (self.path / RESERVE_NAME).open('xb') as reserve:
            reserve.write(bytes(RESERVE_BYTES))  # written, not sparse: the blocks are taken now

    def _remove_unused_output(self, writer: Writer) -> None:
        """Undo a failed open: the files and the directory this writer made (nothing was recorded into them)."""
        storage = writer.storage
        if storage is not None:
            try:
                storage.bio.close()
            except OSError:
                pass
        for name in (RESERVE_NAME, f'{self.path.name}.mcap', f'{self.path.name}.db3'):
            try:
                (self.path / name).unlink()
            except OSError:
                pass
        try:
            self.path.rmdir()
        except OSError:
            pass

    def _release_reserve(self) -> None:
        try:
            (self.path / RESERVE_NAME).unlink()
        except FileNotFoundError:
            pass

    def add_connection(self, topic: str, msgtype: str, *, offered_qos=(), msgdef: str | None = None):
        """Register ``topic`` of ``msgtype`` ('pkg/msg/Type'); ``offered_qos``: rosbags Qos of its publishers.

        ``msgdef`` overrides the ros2msg definition looked up for the type (used when copying a bag).
        Returns the connection to pass to ``write``.
        """
        if self._writer is None:
            raise BagError(f'bag {self.path} is not open')
        if topic in self._connections:
            raise BagError(f'topic {topic} was added to bag {self.path} already')
        msgdef = message_definition(msgtype) if msgdef is None else msgdef
        connection = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=type_hash(msgtype, msgdef),
                                                 offered_qos_profiles=list(offered_qos))
        self._connections[topic] = connection
        return connection

    def write(self, connection, timestamp_ns: int, data: bytes) -> None:
        """Append one serialized message received at ``timestamp_ns`` (ns; the recorder's node clock)."""
        if self._writer is None:
            raise BagError(f'bag {self.path} is not open')
        try:
            self._writer.write(connection, timestamp_ns, data)
            chunks = self._chunk_list
            if chunks is not None and len(chunks) != self._chunks_on_disk:
                self._chunks_on_disk = len(chunks)
                self._file.flush()
        except OSError as error:
            raise BagWriteError(_write_error_text(self.path, error)) from None

    def set_custom_data(self, key: str, value: str) -> None:
        """A string kept in metadata.yaml ``custom_data`` (and the MCAP's rosbag2 metadata record) at close."""
        if self._writer is None:
            raise BagError(f'bag {self.path} is not open')
        self._writer.set_custom_data(key, str(value))

    @property
    def topics(self) -> dict:
        """Topic -> message type of the connections added so far."""
        return {topic: connection.msgtype for topic, connection in self._connections.items()}

    @property
    def counts(self) -> dict:
        """Topic -> messages written so far (also after close); after a write error, the messages on disk."""
        if self._sealed_counts is not None:
            return dict(self._sealed_counts)
        if self._rosbags is None:
            return {}
        return {topic: self._rosbags.counts[c.id] for topic, c in self._connections.items()}

    @property
    def sealed(self) -> bool:
        """The bag was sealed after a write error (``seal_after_write_error``): metadata.yaml is on disk."""
        return self._sealed_counts is not None

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Flush the last chunk, write the MCAP summary and metadata.yaml. Does nothing if not open.

        A write error on the way (the disk filled up) raises BagWriteError after sealing what is on disk."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        self._release_reserve()  # its room is for the summary and metadata.yaml
        try:
            writer.close()
        except OSError as error:
            self._writer = writer
            reason = _write_error_text(self.path, error)
            self.seal_after_write_error(reason)
            raise BagWriteError(reason) from None

    def seal_after_write_error(self, reason: str) -> dict:
        """After a write error: end the MCAP file after its last complete record and write metadata.yaml for what
        is on disk, so that rosbags and the mcap library open the bag. Returns topic -> messages on disk.

        What was still in memory (the chunk being filled, at most 1 MiB) is lost with the disk; the records on disk
        are found by scanning the file as ``fc_impedance.bags.recover`` does. The reserve is freed first to make
        room. Raises BagWriteError when even that cannot be written (``recover`` then rebuilds a copy elsewhere)."""
        writer, self._writer = self._writer, None
        if writer is None or self.storage != 'mcap':
            raise BagWriteError(f'{reason}; the {self.storage} bag was left as it is')
        self._release_reserve()
        storage = writer.storage
        try:
            storage.bio.close()  # flushing fails again on a full disk; the file is closed all the same
        except OSError:
            pass
        writer.storage = None
        try:
            counts, custom = self._seal_mcap(writer, storage.path, reason)
        except (OSError, BagError) as error:
            raise BagWriteError(f'{reason}; sealing the bag failed too ({error}): run python -m '
                                f'fc_impedance.bags.recover {self.path} --out DIR on another disk') from None
        self._sealed_counts = counts
        self._sealed_custom = custom
        return counts

    def _seal_mcap(self, writer: Writer, mcap_path: Path, reason: str) -> tuple:
        channels, counts, first, last = {}, {}, {}, {}
        scan = McapScan(mcap_path)
        for record in scan.records():
            kind = type(record).__name__
            if kind == 'Channel':
                channels[record.id] = record.topic
            elif kind == 'Message':
                topic = channels.get(record.channel_id)
                if topic is None:
                    continue
                counts[topic] = counts.get(topic, 0) + 1
                first[topic] = min(first.get(topic, record.log_time), record.log_time)
                last[topic] = max(last.get(topic, record.log_time), record.log_time)
        with mcap_path.open('r+b') as stream:
            stream.truncate(scan.valid_bytes)
            stream.seek(scan.valid_bytes)
            stream.write(_DATA_END + _FOOTER_WITHOUT_SUMMARY)
            stream.flush()
            os.fsync(stream.fileno())
        on_disk = [c for c in writer.connections if c.topic in set(channels.values())]
        start = min(first.values(), default=0)
        duration = max(last.values(), default=0) - start if counts else 0
        total = sum(counts.values())
        custom = dict(writer.custom_data)
        custom['fc_impedance.write_error'] = (f'{reason}; sealed after byte {scan.valid_bytes}: the records after it '
                                              'never reached the disk')
        info = {
            'version': ROSBAG2_VERSION, 'storage_identifier': 'mcap', 'relative_file_paths': [mcap_path.name],
            'duration': {'nanoseconds': duration}, 'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': [{
                'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                   'serialization_format': c.ext.serialization_format,
                                   'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                                   'type_description_hash': c.digest},
                'message_count': counts.get(c.topic, 0)} for c in on_disk],
            'compression_format': '', 'compression_mode': '',
            'files': [{'path': mcap_path.name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': total}],
            'custom_data': custom, 'ros_distro': 'rosbags',
        }
        metadata = self.path / 'metadata.yaml'
        temporary = metadata.with_suffix('.yaml.tmp')
        temporary.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False), 'utf8')
        temporary.replace(metadata)
        return {c.topic: counts.get(c.topic, 0) for c in on_disk}, custom

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc_info) -> None:
        self.close()
