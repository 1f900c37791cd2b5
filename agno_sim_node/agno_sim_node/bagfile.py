"""rosbag2 (version 9) bags written with ``rosbags`` that stay readable when the recorder is killed.

:class:`CheckpointWriter` is rosbags' Writer plus :meth:`CheckpointWriter.checkpoint`: everything written so far
reaches the file and ``metadata.yaml`` is rewritten (atomically) with the counts so far.

* MCAP: rosbags keeps the open chunk in memory (up to 1 MiB) and writes the summary and footer only at close. Here
  every closed chunk (a checkpoint closes the open one) is followed by a footer without a summary section
  (summary_start 0, allowed by the MCAP spec: readers then scan the data section), overwritten by the next chunk
  and by the full summary at close. So between chunk writes the file is a complete MCAP.
* sqlite3: a checkpoint commits the transaction.

After a SIGKILL, at most the messages received since the last checkpoint are lost (they were in memory).
:func:`reindex` (``agno-bag reindex``) makes such a bag complete again: it rolls back a torn sqlite transaction
or cuts a half-written MCAP chunk, then rewrites the bag with its summary and exact metadata. rosbags and other
readers open a killed bag as it is when the kill did not land inside a chunk write (a millisecond per chunk).
"""

from __future__ import annotations

import shutil
import sqlite3
import struct
from io import BytesIO
from pathlib import Path

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter, write_record, write_uint32, write_uint64
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_OP, _HEADER_OP, _DATA_END_OP = 0x02, 0x01, 0x0F


def _write_bare_footer(bio) -> None:
    """Footer record with no summary section (summary_start = summary_offset_start = 0, crc 0) + end magic."""
    rec = BytesIO()
    write_uint64(rec, 0)
    write_uint64(rec, 0)
    write_uint32(rec, 0)
    write_record(bio, _FOOTER_OP, rec)
    bio.write(MCAP_MAGIC)


class _CheckpointMcap(McapWriter):
    def __init__(self, path: Path, compression) -> None:
        super().__init__(path, compression)
        self._data_end = self.bio.tell()  # where the next chunk (or the summary) goes: the bare footer's place
        self._footer()

    def _footer(self) -> None:
        self.bio.seek(self._data_end)
        _write_bare_footer(self.bio)
        self.bio.truncate()
        self.bio.flush()

    def close_chunk(self) -> None:
        self.bio.seek(self._data_end)
        super().close_chunk()
        self._data_end = self.bio.tell()
        self._footer()

    def checkpoint(self) -> None:
        if self.chunk.bio.tell():
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        self.checkpoint()
        self.bio.seek(self._data_end)
        self.bio.truncate()
        super().close(version, metadata)


class _CheckpointSqlite3(Sqlite3Writer):
    def checkpoint(self) -> None:
        self.conn.commit()


class _MetadataOnly:
    """Stands in for the storage while Writer.close() writes metadata.yaml at a checkpoint (it closes nothing)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def close(self, version: int, metadata: str) -> None:
        pass


class CheckpointWriter(Writer):
    """rosbags Writer (version 9) with :meth:`checkpoint`; see the module docstring."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _CheckpointSqlite3, StoragePlugin.MCAP: _CheckpointMcap}

    def __init__(self, path: Path | str, storage: str = "mcap") -> None:
        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise ValueError(f"storage must be one of {sorted(plugins)}, got {storage!r}")
        super().__init__(path, version=9, storage_plugin=plugins[storage])

    def checkpoint(self) -> None:
        """Flush everything written so far to the storage file and rewrite metadata.yaml with the counts so far."""
        storage = self.storage
        storage.checkpoint()
        # Writer.close() builds and atomically writes metadata.yaml from the current counts; only the storage
        # close is skipped, so the same code writes the checkpoint and the final metadata.
        self.storage = _MetadataOnly(storage.path)
        try:
            super().close()
        finally:
            self.storage = storage


def _cut_mcap(path: Path) -> None:
    """Make a killed recorder's MCAP file end cleanly: keep every complete record of the data section, drop a
    trailing partial one, end with a bare footer (a file that already ends in a footer is left as it is)."""
    size = path.stat().st_size
    with path.open("r+b") as bio:
        if bio.read(8) != MCAP_MAGIC:
            raise ValueError(f"{path}: not an MCAP file (bad magic)")
        if size >= 45:
            bio.seek(size - 37)
            tail = bio.read(37)
            if tail[0] == _FOOTER_OP and tail[-8:] == MCAP_MAGIC:
                return
        pos = 8
        while pos + 9 <= size:
            bio.seek(pos)
            op, length = struct.unpack("<BQ", bio.read(9))
            if op in (_FOOTER_OP, _DATA_END_OP) or pos + 9 + length > size:
                break
            pos += 9 + length
        bio.seek(pos)
        bio.truncate()
        _write_bare_footer(bio)


def reindex(path: Path | str) -> dict[str, int]:
    """Rebuild a bag left by a killed recorder (``ros2 bag reindex``'s job): repair the storage file, then rewrite
    the bag with rosbags (full MCAP summary, exact metadata.yaml). Returns the message count per topic."""
    path = Path(path)
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
    if len(files) != 1:
        raise ValueError(f"{path}: expected one .mcap or .db3 storage file, found {[f.name for f in files]}")
    storage = files[0]
    if storage.suffix == ".db3":
        with sqlite3.connect(storage) as conn:  # a read-write open rolls back a torn (uncommitted) transaction
            conn.execute("PRAGMA integrity_check").fetchall()
    else:
        _cut_mcap(storage)
    if not (path / "metadata.yaml").exists():
        raise ValueError(f"{path}: no metadata.yaml (the recorder was killed before its first checkpoint)")
    rebuilt = path.with_name(path.name + ".reindex")
    if rebuilt.exists():
        shutil.rmtree(rebuilt)
    counts: dict[str, int] = {}
    with Reader(path) as reader:
        writer = CheckpointWriter(rebuilt, "sqlite3" if storage.suffix == ".db3" else "mcap")
        with writer:
            out = {}
            for conn in reader.connections:
                out[conn.id] = writer.add_connection(
                    conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=conn.digest,
                    offered_qos_profiles=conn.ext.offered_qos_profiles)
                counts.setdefault(conn.topic, 0)
            for conn, timestamp, data in reader.messages():
                writer.write(out[conn.id], timestamp, data)
                counts[conn.topic] += 1
    backup = path.with_name(path.name + ".killed")
    path.rename(backup)
    rebuilt.rename(path)
    shutil.rmtree(backup)
    return counts

