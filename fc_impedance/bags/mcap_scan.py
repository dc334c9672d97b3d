"""The records of an MCAP file read as far as they are complete: what sealing a bag after a write error and
recovering one after kill -9 both need (the file may end in the middle of a chunk or without its summary)."""

import io
import struct
import zlib
from pathlib import Path

import lz4.frame
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from fc_impedance.bags import BagError

_KEPT = (Schema, Channel, Message)
#: The first bytes of every MCAP file.
MCAP_MAGIC = b'\x89MCAP0\r\n'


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
