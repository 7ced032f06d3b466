"""Reading rosbag2 MCAP bags: a bag folder (``metadata.yaml`` + ``.mcap`` files) or one file.

The MCAP records are parsed by the ``mcap`` library: its stream reader
(:class:`mcap.stream_reader.StreamReader`, chunks emitted whole) reads the records of the data
and summary sections, :func:`mcap.stream_reader.breakup_chunk` decompresses a chunk, checks its
CRC and parses the records inside it, :class:`mcap.reader.SeekingReader` checks the magic and
reads the header. This module walks the file record by record (it takes each record's byte
position and length before handing it to the library), so that every problem is reported with
the file and the byte where it is:

- a file that is not MCAP, an unreadable ``metadata.yaml``, a listed file that is missing:
  :class:`BagError` (one line: file, position, what);
- a truncated file (a crash, a partial copy): a warning naming the byte where the last complete
  record ends; everything before it is read (a recording loses at most its open chunk);
- a corrupt record or chunk (bad length, CRC or compression), an unknown schema or encoding, a
  type whose Python package is missing, a message that does not decode: a warning naming the
  file and byte, and that part is skipped (reading goes on after it);
- a forcing topic of the wrong type (:func:`read_forcing`): :class:`BagError`.

Damage inside a chunk is found by its CRC: the whole chunk is skipped. A chunk written without
a CRC (0) is taken as the library parses it (a record inside it that runs past its end can give
a short message, or the chunk is skipped). The data section's CRC is not checked.

Messages come in file order, each chunk's messages sorted by log time (rosbag2 and this
project's recorder write chunks in time order). Topics, counts and times come from the summary
section when it is intact (its CRC is checked), otherwise from a scan of the data.
"""

from collections import namedtuple
import glob
import io
import logging
import mmap
import os
import re
import struct
import zlib

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel
from mcap.records import Chunk
from mcap.records import Footer
from mcap.records import Header
from mcap.records import Message
from mcap.records import Metadata
from mcap.records import MetadataIndex
from mcap.records import Schema
from mcap.records import Statistics
from mcap.stream_reader import breakup_chunk
from mcap.stream_reader import CRCValidationError
from mcap.stream_reader import StreamReader
import numpy as np
import yaml

MAGIC = b'\x89MCAP0\r\n'
OP_NAMES = {int(op): op.name.title().replace('_', '') for op in Opcode}    # 0x06: 'Chunk'
FOOTER_SIZE = 9 + 20                # opcode, length, summary start, offset start, CRC
SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')
COMPRESSIONS = ('', 'zstd', 'lz4')
# the records read (by the library) from the summary section, the data section, and the data
# section of a file without summary; the others are skipped by their length
_SUMMARY_OPS = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS, Opcode.METADATA_INDEX)
_DATA_OPS = (Opcode.MESSAGE, Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL)
_COLLECT_OPS = _DATA_OPS + (Opcode.METADATA, Opcode.HEADER)
MAX_CHUNK = 1 << 32                 # larger "uncompressed sizes" are taken as corruption
WATER_LEVEL_TOPIC = '/water_level'
INFLOW_TOPIC = '/inflow'
WATER_LEVEL_TYPE = 'geometry_msgs/msg/PointStamped'
INFLOW_TYPE = 'geometry_msgs/msg/TwistStamped'
FORCING_TYPES = {WATER_LEVEL_TOPIC: WATER_LEVEL_TYPE, INFLOW_TOPIC: INFLOW_TYPE}

# What the mcap library raises on bytes that are not what a record says they are: its own
# errors (EndOfFile for a field past the data, RecordLengthLimitExceeded, InvalidMagic), a short
# field (struct.error), a string that is not UTF-8 (UnicodeDecodeError, a ValueError), a length
# that does not fit an index (OverflowError).
_RECORD_ERRORS = (McapError, struct.error, ValueError, OverflowError)
# ... and on a chunk's data: CRCValidationError (a ValueError), lz4's RuntimeError, zstandard's
# ZstdError, MemoryError for a zstd frame without a content size (the buffer is the chunk's
# claimed uncompressed size).
try:
    from zstandard import ZstdError as _ZstdError
except ImportError:                 # pragma: no cover - the mcap library then refuses zstd
    _ZstdError = McapError
_CHUNK_ERRORS = _RECORD_ERRORS + (RuntimeError, MemoryError, _ZstdError)

_log = logging.getLogger('isph_twin.io.bagio')

BagMessage = namedtuple('BagMessage', 'topic type t_ns msg data file pos')
BagMessage.__doc__ = ('One message: full topic name, type (pkg/msg/Type), log time [ns], the '
                      'rclpy message (None when not deserialized), its CDR bytes, the file and '
                      'the byte offset of its record (of its chunk, for chunked files).')


class BagError(Exception):
    """The bag cannot be read at all; the message names the file and the position."""


class _Malformed(Exception):
    pass


def _default_warn(text):
    _log.warning(text)


def _why(e):
    """An exception as text for a warning (some of the library's have no message)."""
    text = str(e)
    if isinstance(e, _Malformed):
        return text
    return f'{type(e).__name__}: {text}' if text else type(e).__name__


class _Channel:
    __slots__ = ('id', 'topic', 'encoding', 'schema_id', 'metadata', 'pos')

    def __init__(self, cid, topic, encoding, schema_id, metadata, pos):
        self.id, self.topic, self.encoding = cid, topic, encoding
        self.schema_id, self.metadata, self.pos = schema_id, metadata, pos


class TopicInfo:
    """A topic of the bag: name, type, message count, offered QoS profiles (list of dicts as
    rosbag2 stores them), RIHS01 type hash, schema encoding and definition text."""

    def __init__(self, name, type_name, count=0, qos=None, type_hash='', encoding='',
                 definition=''):
        self.name, self.type, self.count = name, type_name, count
        self.qos = qos or []
        self.type_hash, self.encoding, self.definition = type_hash, encoding, definition

    def __repr__(self):
        return f'TopicInfo({self.name!r}, {self.type!r}, count={self.count})'


def parse_qos(text):
    """``offered_qos_profiles`` (YAML text, or the list version 9 writes) -> list of dicts."""
    if not text:
        return []
    if isinstance(text, list):
        return [p for p in text if isinstance(p, dict)]
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return [p for p in doc if isinstance(p, dict)] if isinstance(doc, list) else []


# ----------------------------------------------------------------------------- one file
class McapFile:
    """One ``.mcap`` file: schemas, channels, metadata, counts; :meth:`iter_raw`.

    The records are read by the ``mcap`` library from the memory-mapped file (or from ``data``,
    the bytes of a decompressed ``.mcap.zstd``), so that a corrupt length gives a short read
    rather than a huge allocation."""

    def __init__(self, path, warn=_default_warn, data=None):
        self.path = path
        self._warn_to = warn
        self._warned = set()
        self.schemas = {}       # id -> (name, encoding, text)
        self.channels = {}      # id -> _Channel
        self.metadata = {}      # record name -> {key: value}
        self.counts = {}        # channel id -> messages
        self.start_ns = None
        self.end_ns = None
        self.profile = ''
        self.library = ''
        self._file = None
        self._map = None
        if data is not None:
            self._buf = data if isinstance(data, bytes) else bytes(data)
        else:
            self._buf = self._open()
        self.size = len(self._buf)
        if self.size == 0:
            self.close()
            raise BagError(f'{path}: empty')
        try:
            self._seeking = SeekingReader(self._stream(), record_size_limit=self.size)
        except _RECORD_ERRORS:
            self.close()
            raise BagError(f'{path}: not an MCAP file (no MCAP magic at byte 0)') from None
        self.has_summary = self._read_summary()
        if not self.has_summary:
            for _ in self._records(collect=True):
                pass

    def warn(self, text):
        """Pass a warning on once (a file without summary is scanned twice)."""
        if text not in self._warned:
            self._warned.add(text)
            self._warn_to(text)

    def _open(self):
        try:
            self._file = open(self.path, 'rb')
        except OSError as e:
            raise BagError(f'{self.path}: cannot open: {e.strerror}') from None
        try:
            self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:          # empty file
            return b''
        except OSError as e:
            self.close()
            raise BagError(f'{self.path}: cannot read: {e.strerror}') from None
        return self._map

    def _stream(self):
        """A seekable stream over the file for the library: the mmap itself (whose read(n)
        returns at most what is left: a corrupt length is a short read, not an allocation) or
        a BytesIO sharing the bytes. Every reader here seeks before it reads."""
        return self._map if self._map is not None else io.BytesIO(self._buf)

    def close(self):
        self._buf = b''
        if self._map is not None:
            try:
                self._map.close()
            except BufferError:     # a suspended reader still holds a slice: the GC closes it
                pass
            self._map = None
        if self._file is not None:
            self._file.close()
            self._file = None

    # --- framing: where a record is (the library parses it)
    def _frame(self, pos):
        """(opcode, length) of the record header at ``pos`` (the caller checks 9 bytes)."""
        return struct.unpack_from('<BQ', self._buf, pos)

    def _reader(self, stream, pos):
        """The library's record iterator over ``stream`` from ``pos`` (chunks whole)."""
        stream.seek(pos)
        return StreamReader(stream, skip_magic=True, emit_chunks=True,
                            record_size_limit=self.size).records

    def _read_record(self, stream, records, pos, end):
        """The library's record at ``pos`` (a known opcode, framed to end at ``end``); returns
        (record, iterator to go on with). _Malformed if it reads past its own end."""
        if records is None:
            records = self._reader(stream, pos)
        else:
            stream.seek(pos)
        rec = next(records)
        if stream.tell() != end:
            raise _Malformed(f'its fields run to byte {stream.tell()}, the record ends at '
                             f'byte {end}')
        return rec, records

    # --- summary section
    def _read_summary(self):
        buf, n = self._buf, self.size
        foot = n - len(MAGIC) - FOOTER_SIZE
        if foot < len(MAGIC) or buf[n - len(MAGIC):] != MAGIC:
            return False
        op, length = self._frame(foot)
        if op != Opcode.FOOTER or length != FOOTER_SIZE - 9:
            return False
        stream = self._stream()
        try:
            footer, _ = self._read_record(stream, None, foot, foot + FOOTER_SIZE)
        except (_Malformed,) + _RECORD_ERRORS:
            return False
        if not isinstance(footer, Footer):
            return False
        start, crc = footer.summary_start, footer.summary_crc
        if start == 0 or not len(MAGIC) <= start <= foot:
            return False
        # the library does not check the summary CRC: from the summary start through the
        # footer's summary_offset_start field
        if crc and zlib.crc32(buf[start:foot + FOOTER_SIZE - 4]) != crc:
            self.warn(f'warning: {self.path}: summary section (byte {start}) fails its CRC; '
                      f'scanning the data section instead')
            return False
        schemas, channels, indexes, stats = {}, {}, [], None
        records, pos = None, start
        try:
            while pos < foot:
                if foot - pos < 9:
                    raise _Malformed('its header runs into the footer')
                op, length = self._frame(pos)
                end = pos + 9 + length
                if end > foot:
                    raise _Malformed(f'it claims {length} bytes and runs into the footer')
                if op in _SUMMARY_OPS:      # the chunk and attachment indexes are not used
                    rec, records = self._read_record(stream, records, pos, end)
                    if isinstance(rec, Schema):
                        self._schema(rec, schemas)
                    elif isinstance(rec, Channel):
                        channels[rec.id] = self._channel(rec, pos)
                    elif isinstance(rec, Statistics):
                        stats = rec
                    elif isinstance(rec, MetadataIndex):
                        indexes.append(rec)
                pos = end
            if stats is None or (stats.message_count and not channels):
                return False
            meta = {}
            for index in indexes:
                pos = index.offset
                op, length = self._frame(pos) if n - pos >= 9 else (None, 0)
                if op != Opcode.METADATA or pos + index.length > n or pos + 9 + length > n:
                    raise _Malformed('a metadata index points there, at no Metadata record')
                rec, _ = self._read_record(stream, None, pos, pos + 9 + length)
                meta[rec.name] = dict(rec.metadata)
        except (_Malformed,) + _RECORD_ERRORS as e:
            self.warn(f'warning: {self.path}: summary section unreadable (record at byte {pos}: '
                      f'{_why(e)}); scanning the data section instead')
            return False
        self.schemas, self.channels, self.metadata = schemas, channels, meta
        self.counts = dict(stats.channel_message_counts)
        if stats.message_count:
            self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        try:
            hdr = self._seeking.get_header()
        except _RECORD_ERRORS:
            hdr = None
        if isinstance(hdr, Header):
            self.profile, self.library = hdr.profile, hdr.library
        return True

    # --- records (parsed by the library)
    @staticmethod
    def _schema(rec, schemas):
        try:
            text = bytes(rec.data).decode('utf-8')
        except UnicodeDecodeError:
            text = ''
        if rec.id:
            schemas[rec.id] = (rec.name, rec.encoding, text)

    @staticmethod
    def _channel(rec, pos):
        return _Channel(rec.id, rec.topic, rec.message_encoding, rec.schema_id,
                        dict(rec.metadata), pos)

    # --- data section
    def _count(self, cid, t):
        self.counts[cid] = self.counts.get(cid, 0) + 1
        self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)

    def _records(self, collect=False):
        """Yield (channel id, log time, data, pos) from the data section; warn and stop at
        truncation or a record that cannot be framed; warn and skip a record that is framed
        but malformed. With ``collect`` the schemas, channels, metadata and counts are kept."""
        buf, n, path = self._buf, self.size, self.path
        stream = self._stream()
        wanted = _COLLECT_OPS if collect else _DATA_OPS
        records, pos = None, len(MAGIC)
        while True:
            if pos >= n:
                self.warn(f'warning: {path}: ends at byte {n} without a footer (truncated, '
                          f'e.g. by a crash); read up to there')
                return
            if n - pos < 9:
                self.warn(f'warning: {path}: truncated at byte {pos} (incomplete record '
                          f'header, file ends at byte {n}); read up to there')
                return
            op, length = self._frame(pos)
            end = pos + 9 + length
            if op == 0 or (0x10 <= op < 0x80):
                self.warn(f'warning: {path}: corrupt data at byte {pos} (opcode 0x{op:02x} is '
                          f'not an MCAP record); stopped reading there')
                return
            if end > n:
                self.warn(f'warning: {path}: {OP_NAMES.get(op, "record")} record at byte '
                          f'{pos} claims {length} bytes but the file ends at byte {n} '
                          f'(truncated or corrupt); read up to byte {pos}')
                return
            rec = None
            if op in wanted:        # the others (indexes, attachments, user records) are skipped
                try:
                    rec, records = self._read_record(stream, records, pos, end)
                    if isinstance(rec, Chunk) and rec.uncompressed_size > MAX_CHUNK:
                        raise _Malformed(f'implausible uncompressed size '
                                         f'{rec.uncompressed_size}')
                except (_Malformed,) + _RECORD_ERRORS as e:
                    self.warn(f'warning: {path}: malformed {OP_NAMES[op]} record at byte {pos} '
                              f'({_why(e)}); skipped')
                    rec, records = None, None       # a fresh reader at the next record
            if isinstance(rec, Message):
                if collect:
                    self._count(rec.channel_id, rec.log_time)
                yield rec.channel_id, rec.log_time, rec.data, pos
            elif isinstance(rec, Chunk):
                for t, _, cid, data in self._chunk(rec, pos):
                    if collect:
                        self._count(cid, t)
                    yield cid, t, data, pos
            elif isinstance(rec, Schema):
                self._schema(rec, self.schemas)
            elif isinstance(rec, Channel):
                self.channels[rec.id] = self._channel(rec, pos)
            elif isinstance(rec, Metadata):
                self.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Header):
                self.profile, self.library = rec.profile, rec.library
            if op in (Opcode.FOOTER, Opcode.DATA_END):      # the data section is over
                if buf[n - len(MAGIC):] != MAGIC:
                    self.warn(f'warning: {path}: no footer at the end (truncated after the '
                              f'data section, which ends at byte {end}); all its messages '
                              f'are read')
                return
            pos = end

    def _chunk(self, chunk, pos):
        """The messages of a chunk as (log time, index, channel id, data), sorted by log time;
        the library decompresses it, checks its CRC and parses its records. A chunk that
        cannot be read is skipped with a warning."""
        path = self.path
        if chunk.compression not in COMPRESSIONS:
            self.warn(f'warning: {path}: chunk at byte {pos} cannot be read (unknown '
                      f'compression {chunk.compression!r}); its messages are skipped')
            return []
        try:
            records = breakup_chunk(chunk, validate_crc=True)
        except CRCValidationError:
            self.warn(f'warning: {path}: chunk at byte {pos} fails its CRC (corrupt); its '
                      f'messages are skipped')
            return []
        except _CHUNK_ERRORS as e:
            why = f'{chunk.compression}: {e}' if isinstance(e, (_ZstdError, RuntimeError)) \
                else _why(e)
            self.warn(f'warning: {path}: chunk at byte {pos} cannot be read ({why}); its '
                      f'messages are skipped')
            return []
        msgs = []
        for rec in records:
            if isinstance(rec, Message):
                msgs.append((rec.log_time, len(msgs), rec.channel_id, rec.data))
            elif isinstance(rec, Schema):
                self._schema(rec, self.schemas)
            elif isinstance(rec, Channel):
                self.channels[rec.id] = self._channel(rec, pos)
        msgs.sort()
        return msgs

    def iter_raw(self):
        """(channel, channel id, log time, data, pos) for every message record (file order,
        each chunk sorted by log time); channel is None for an unknown channel id."""
        for cid, t, data, pos in self._records():
            yield self.channels.get(cid), cid, t, data, pos


# ----------------------------------------------------------------------------- bag
def _split_index(name):
    m = re.search(r'_(\d+)\.mcap(\.zstd)?$', name)
    return (int(m.group(1)) if m else -1, name)


def _folder_files(folder, warn):
    """(MCAP files, metadata.yaml's rosbag2_bagfile_information) of a rosbag2 folder."""
    meta = os.path.join(folder, 'metadata.yaml')
    if not os.path.isfile(meta):
        files = sorted(glob.glob(os.path.join(glob.escape(folder), '*.mcap')),
                       key=lambda p: _split_index(os.path.basename(p)))
        if not files:
            raise BagError(f'{folder}: no metadata.yaml and no .mcap file')
        warn(f'warning: {folder}: no metadata.yaml; reading its {len(files)} .mcap '
             f'file(s) in name order')
        return files, {}
    try:
        with open(meta, 'r', encoding='utf-8') as f:
            doc = yaml.safe_load(f)
    except (OSError, UnicodeDecodeError) as e:
        raise BagError(f'{meta}: cannot read: {e}') from None
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise BagError(f'{meta}: not valid YAML{where}') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{meta}: no rosbag2_bagfile_information section')
    storage = info.get('storage_identifier', 'mcap')
    if storage != 'mcap':
        raise BagError(f'{meta}: storage {storage!r}; only MCAP bags are read (convert with '
                       f'`ros2 bag convert`)')
    if info.get('compression_mode') == 'message':
        raise BagError(f'{meta}: per-message compression is not supported for MCAP')
    rel = info.get('relative_file_paths')
    if not rel and isinstance(info.get('files'), list):
        rel = [f.get('path') for f in info['files'] if isinstance(f, dict)]
    if not isinstance(rel, list) or not rel or not all(isinstance(r, str) for r in rel):
        raise BagError(f'{meta}: relative_file_paths lists no files')
    files = []
    for r in rel:
        p = os.path.join(folder, os.path.basename(r))
        if not os.path.isfile(p):
            raise BagError(f'{p}: listed in {meta} but missing')
        files.append(p)
    return files, info


def bag_files(path, warn=None):
    """The MCAP files of a bag, in recording order, and its ``metadata.yaml`` section ({} when
    there is none): ``path`` is a rosbag2 folder, its ``metadata.yaml`` or one ``.mcap`` file.
    BagError for a folder whose metadata cannot be used or whose listed files are missing;
    ``warn`` gets one line for a folder read without metadata (files in name order)."""
    path = os.fspath(path)
    if os.path.isdir(path) or os.path.basename(path) == 'metadata.yaml':
        folder = path if os.path.isdir(path) else os.path.dirname(path)
        return _folder_files(folder, warn or (lambda msg: None))
    if os.path.isfile(path):
        return [path], {}
    raise BagError(f'{path}: no such bag folder or file')


class Bag:
    """A bag folder or a single ``.mcap`` file, opened for reading (a context manager).

    ``path``: the folder, its ``metadata.yaml``, or an ``.mcap`` file. ``warn``: called with one
    line per problem that is skipped (default: the ``isph_twin.io.bagio`` logger).
    Attributes: ``files`` (paths), ``topics`` ({name: TopicInfo}), ``start_ns``, ``end_ns``,
    ``message_count``, ``metadata`` ({record name: {key: value}} from the MCAP files),
    ``info`` (the parsed ``metadata.yaml`` section, or {}).
    """

    def __init__(self, path, warn=None):
        self.path = os.fspath(path)
        self.warn = warn or _default_warn
        self.info = {}
        self._files = []
        self.files, self.info = bag_files(self.path, self.warn)
        try:
            for f in self.files:
                self._files.append(self._open_file(f))
        except BagError:
            self.close()
            raise
        self._collect()

    def _open_file(self, path):
        if path.endswith('.zstd'):           # rosbag2 file compression
            import zstandard
            try:
                with open(path, 'rb') as f:
                    data = zstandard.ZstdDecompressor().stream_reader(f).read()
            except (OSError, zstandard.ZstdError) as e:
                raise BagError(f'{path}: cannot decompress: {e}') from None
            return McapFile(path, self.warn, data=data)
        return McapFile(path, self.warn)

    def _collect(self):
        self.topics = {}
        self.metadata = {}
        starts, ends = [], []
        for mf in self._files:
            for name, data in mf.metadata.items():
                self.metadata.setdefault(name, data)
            if mf.start_ns is not None:
                starts.append(mf.start_ns)
                ends.append(mf.end_ns)
            for cid, ch in mf.channels.items():
                schema = mf.schemas.get(ch.schema_id)
                type_name = schema[0] if schema else ''
                t = self.topics.get(ch.topic)
                if t is None:
                    t = TopicInfo(ch.topic, type_name,
                                  qos=parse_qos(ch.metadata.get('offered_qos_profiles', '')),
                                  type_hash=ch.metadata.get('topic_type_hash', ''),
                                  encoding=schema[1] if schema else '',
                                  definition=schema[2] if schema else '')
                    self.topics[ch.topic] = t
                t.count += mf.counts.get(cid, 0)
        self.start_ns = min(starts) if starts else 0
        self.end_ns = max(ends) if ends else 0
        self.message_count = sum(t.count for t in self.topics.values())

    @property
    def duration_ns(self):
        return self.end_ns - self.start_ns

    def close(self):
        for mf in self._files:
            mf.close()
        self._files = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def messages(self, topics=None, start_ns=None, end_ns=None, deserialize=True):
        """Yield :data:`BagMessage` for the messages of ``topics`` (full names; None: all)
        with ``start_ns <= t < end_ns``. Channels that cannot be decoded (no or unknown
        schema, not CDR, no Python message package) are skipped with one warning each; a
        message that fails to deserialize is skipped with a warning."""
        from rclpy.serialization import deserialize_message
        wanted = None if topics is None else {full_topic(t) for t in topics}
        told, bad = set(), {}
        classes = {}
        for mf in self._files:
            path = mf.path
            for ch, cid, t, data, pos in mf.iter_raw():
                if start_ns is not None and t < start_ns:
                    continue
                if end_ns is not None and t >= end_ns:
                    continue
                key = (path, cid)
                if ch is None:
                    if key not in told:
                        told.add(key)
                        self.warn(f'warning: {path}: message at byte {pos} refers to channel '
                                  f'{cid}, which is not defined; its messages are skipped')
                    continue
                if wanted is not None and ch.topic not in wanted:
                    continue
                cls = classes.get(key)
                if cls is None:
                    cls = classes[key] = self._decoder(mf, ch, told, key)
                if cls is False:
                    continue
                type_name = mf.schemas[ch.schema_id][0]
                msg = None
                if deserialize:
                    try:
                        msg = deserialize_message(bytes(data), cls)
                    except Exception as e:          # rclpy raises several kinds
                        n = bad.get(ch.topic, 0)
                        bad[ch.topic] = n + 1
                        if n < 5:
                            self.warn(f'warning: {path}: message on {ch.topic} at byte {pos} '
                                      f'does not decode as {type_name} ({e}); skipped')
                        continue
                yield BagMessage(ch.topic, type_name, t, msg, bytes(data), path, pos)
        for topic, n in bad.items():
            if n > 5:
                self.warn(f'warning: {self.path}: {n - 5} more undecodable messages on {topic} '
                          f'skipped')

    def _decoder(self, mf, ch, told, key):
        from isph_twin.io.ros_conv import message_class
        schema = mf.schemas.get(ch.schema_id)
        problem = None
        if schema is None:
            problem = f'has no schema (schema id {ch.schema_id})'
        elif schema[1] not in SCHEMA_ENCODINGS:
            problem = f'has schema encoding {schema[1]!r}, not ros2msg/ros2idl'
        elif ch.encoding != 'cdr':
            problem = f'has message encoding {ch.encoding!r}, not cdr'
        else:
            try:
                return message_class(schema[0])
            except LookupError as e:
                problem = f'cannot be decoded here ({e})'
        if key not in told:
            told.add(key)
            self.warn(f'warning: {mf.path}: topic {ch.topic} (channel record at byte {ch.pos}) '
                      f'{problem}; its messages are skipped')
        return False


def full_topic(name):
    return name if name.startswith('/') else '/' + name


def open_bag(path, warn=None):
    """Open a bag folder or ``.mcap`` file (see :class:`Bag`)."""
    return Bag(path, warn=warn)


def read_config(path, name='isph_twin_config'):
    """The run configuration stored in a bag (flat dict; values parsed as YAML scalars)."""
    with Bag(path) as bag:
        data = bag.metadata.get(name, {})
    out = {}
    for k, v in data.items():
        try:
            out[k] = yaml.safe_load(v)
        except yaml.YAMLError:
            out[k] = v
    return out


# ----------------------------------------------------------------------------- forcing
class ForcingRecord:
    """The forcing samples of a bag as arrays (the model is driven by a
    :class:`isph_twin.twin.forcing.ForcingSeries` built from them).

    ``t0_ns``: the earliest sample time (the origin of the time arrays); ``water_level_t`` [s],
    ``water_level`` [m] (``point.z`` of ``/water_level``); ``inflow_t`` [s], ``inflow`` [m/s],
    shape (N, 3) (``twist.linear`` of ``/inflow``). Sample times are the messages'
    ``header.stamp`` (the log time where a stamp is zero), sorted. ``metadata`` holds the
    bag's MCAP metadata records (provenance, scale).
    """

    def __init__(self, path, t0_ns, wl_ns, wl, in_ns, inflow, metadata, frame_ids):
        self.path = path
        self.t0_ns = int(t0_ns)
        self.water_level_t = (np.asarray(wl_ns, dtype=np.int64) - t0_ns) * 1e-9
        self.water_level = np.asarray(wl, dtype=float)
        self.inflow_t = (np.asarray(in_ns, dtype=np.int64) - t0_ns) * 1e-9
        self.inflow = np.asarray(inflow, dtype=float).reshape(-1, 3)
        self.metadata = metadata
        self.frame_ids = frame_ids

    @property
    def duration(self):
        ends = [a[-1] for a in (self.water_level_t, self.inflow_t) if len(a)]
        return max(ends) if ends else 0.0


def read_forcing(path, water_level_topic=WATER_LEVEL_TOPIC, inflow_topic=INFLOW_TOPIC,
                 warn=None):
    """Read the ``water_level`` and ``inflow`` samples of a bag (see :class:`ForcingRecord`).

    For driving the model straight from a bag (``isph-twin run CASE --bag BAG``;
    :func:`isph_twin.offline.run_outputs.forcing_from_bag`)::

        f = read_forcing('bags/kamaishi_2011_lab')
        f.water_level_t, f.water_level      # [s] since f.t0_ns, [m]; empty without a level
        f.inflow_t, f.inflow                # [s], (N, 3) [m/s]; empty without an inflow

    Deterministic (a pure function of the file). BagError if neither topic has messages, or
    if one has the wrong type.
    """
    wl_topic, in_topic = full_topic(water_level_topic), full_topic(inflow_topic)
    expect = {wl_topic: WATER_LEVEL_TYPE, in_topic: INFLOW_TYPE}
    with Bag(path, warn=warn) as bag:
        for topic, type_name in expect.items():
            info = bag.topics.get(topic)
            if info is not None and info.type != type_name:
                raise BagError(f'{bag.path}: topic {topic} has type {info.type or "(none)"}, '
                               f'expected {type_name}')
        wl_ns, wl, in_ns, inflow, frames = [], [], [], [], set()
        for m in bag.messages(topics=list(expect)):
            if m.type != expect[m.topic]:
                raise BagError(f'{m.file}: topic {m.topic} at byte {m.pos} has type {m.type}, '
                               f'expected {expect[m.topic]}')
            stamp = m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec
            t = stamp if stamp else m.t_ns
            frames.add(m.msg.header.frame_id)
            if m.topic == wl_topic:
                wl_ns.append(t)
                wl.append(m.msg.point.z)
            else:
                v = m.msg.twist.linear
                in_ns.append(t)
                inflow.append((v.x, v.y, v.z))
        metadata = dict(bag.metadata)
        if not wl_ns and not in_ns:
            raise BagError(f'{bag.path}: no {wl_topic} or {in_topic} messages (topics: '
                           f'{", ".join(sorted(bag.topics)) or "none"})')
    t0 = min(wl_ns + in_ns)
    order_wl = np.argsort(np.asarray(wl_ns, dtype=np.int64), kind='stable')
    order_in = np.argsort(np.asarray(in_ns, dtype=np.int64), kind='stable')
    return ForcingRecord(os.fspath(path), t0,
                         np.asarray(wl_ns, dtype=np.int64)[order_wl], np.asarray(wl)[order_wl],
                         np.asarray(in_ns, dtype=np.int64)[order_in],
                         np.asarray(inflow, dtype=float).reshape(-1, 3)[order_in],
                         metadata, frames)
