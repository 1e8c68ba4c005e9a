"""Bounded expansion of archive uploads (3MF is a zip package): a zip bomb is refused with a
``too_large`` :class:`~planner.errors.PartError` before any member is inflated in memory.

:func:`check_zip` checks the central directory (member count, each member's and the total
uncompressed size, the compression ratio), then inflates every member as a stream, counting
the bytes it really yields and discarding them, because the sizes in the directory are only
what the archive claims. A member that yields more than allowed stops the stream at once.
Only then does the mesh reader (trimesh, through :mod:`zipfile`) open the archive.

Of the formats the planner reads (``planner.exchange.MESH_TYPES``) only 3MF is compressed:
GLB, glTF, STL, OBJ, PLY, OFF and STEP are read as they are.
"""

from __future__ import annotations

import io
import struct
import zipfile
import zlib
from dataclasses import dataclass

from planner.errors import PartError

#: formats that are zip archives
ZIP_FORMATS = frozenset({"3mf"})

_CHUNK = 1 << 16
_OUT_CHUNK = 1 << 20
_LOCAL_HEADER = struct.Struct("<4s5H3I2H")  # signature ... name length, extra length
_LOCAL_SIGNATURE = b"PK\x03\x04"


@dataclass(frozen=True)
class ExpansionLimits:
    """How far an archive may expand.

    Attributes
    ----------
    total_bytes : int
        Uncompressed bytes of all members together.
    member_bytes : int
        Uncompressed bytes of any one member.
    ratio : float
        Uncompressed over compressed size, per member and overall (beyond ``slack_bytes``,
        which lets tiny, very regular members through).
    members : int
        Number of members.
    slack_bytes : int
        Expansion always allowed regardless of ratio.
    """

    total_bytes: int = 512 * 1024 * 1024
    member_bytes: int = 512 * 1024 * 1024
    ratio: float = 100.0
    members: int = 10_000
    slack_bytes: int = 4 * 1024 * 1024


def _too_large(detail: str) -> PartError:
    return PartError(f"the archive {detail}; this looks like a zip bomb. Send the mesh "
                     f"uncompressed (STL, PLY, OBJ, GLB) or ask the operator to raise "
                     f"VISPLAN_MAX_EXPANDED_BYTES / VISPLAN_MAX_COMPRESSION_RATIO",
                     kind="too_large")


def _mib(n: float) -> str:
    return f"{n / (1024 * 1024):.1f} MiB"


def check_zip(data: bytes, limits: ExpansionLimits = ExpansionLimits()) -> int:
    """Check that the zip archive ``data`` expands within ``limits``; returns the total
    uncompressed size. Raises :class:`PartError` ``too_large`` for an archive that expands
    too far (by its directory or in fact), ``unreadable`` for one that is not a well-formed
    zip (sizes in the directory that differ from the data, unknown compression)."""
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as e:
        raise PartError(f"the file is not a readable zip archive ({e}); a 3MF file is a "
                        f"zip package", kind="unreadable") from None
    if len(infos) > limits.members:
        raise _too_large(f"has {len(infos)} members, more than the limit of {limits.members}")
    declared = 0
    for info in infos:
        declared += info.file_size
        if info.file_size > limits.member_bytes:
            raise _too_large(f"member {info.filename!r} claims {_mib(info.file_size)} "
                             f"uncompressed, more than the limit of {_mib(limits.member_bytes)}")
        if info.file_size > limits.slack_bytes + limits.ratio * info.compress_size:
            raise _too_large(f"member {info.filename!r} claims a compression ratio of "
                             f"{info.file_size / max(info.compress_size, 1):.0f}, more than "
                             f"the limit of {limits.ratio:g}")
    if declared > limits.total_bytes:
        raise _too_large(f"claims {_mib(declared)} uncompressed, more than the limit of "
                         f"{_mib(limits.total_bytes)}")
    total = 0
    for info in infos:
        total += _stream_member(data, info, limits, total)
    return total


def _stream_member(data: bytes, info: zipfile.ZipInfo, limits: ExpansionLimits,
                   total_before: int) -> int:
    """Inflate one member, counting and discarding its bytes; returns its true size."""
    off = info.header_offset
    if off < 0 or off + _LOCAL_HEADER.size > len(data):
        raise PartError(f"zip member {info.filename!r} points outside the file",
                        kind="unreadable")
    fields = _LOCAL_HEADER.unpack_from(data, off)
    if fields[0] != _LOCAL_SIGNATURE:
        raise PartError(f"zip member {info.filename!r} has no local header", kind="unreadable")
    start = off + _LOCAL_HEADER.size + fields[-2] + fields[-1]
    end = start + info.compress_size
    if end > len(data):
        raise PartError(f"zip member {info.filename!r} is cut short", kind="unreadable")
    method = info.compress_type
    if method == zipfile.ZIP_STORED:
        size = info.compress_size
        if size > limits.member_bytes or total_before + size > limits.total_bytes:
            raise _too_large(f"member {info.filename!r} holds {_mib(size)}, over the limit")
        produced = size
    elif method == zipfile.ZIP_DEFLATED:
        produced = 0
        d = zlib.decompressobj(-15)
        pos = start
        pending = b""
        while True:
            if not pending:
                if pos >= end:
                    break
                pending = data[pos:min(pos + _CHUNK, end)]
                pos += len(pending)
            try:
                out = d.decompress(pending, _OUT_CHUNK)
            except zlib.error as e:
                raise PartError(f"zip member {info.filename!r} is corrupt ({e})",
                                kind="unreadable") from None
            pending = d.unconsumed_tail
            produced += len(out)
            consumed = pos - start - len(pending)
            if produced > limits.member_bytes:
                raise _too_large(f"member {info.filename!r} inflates past the limit of "
                                 f"{_mib(limits.member_bytes)} (it claims "
                                 f"{_mib(info.file_size)})")
            if total_before + produced > limits.total_bytes:
                raise _too_large(f"inflates past the limit of {_mib(limits.total_bytes)} "
                                 f"in member {info.filename!r}")
            if produced > limits.slack_bytes + limits.ratio * consumed:
                raise _too_large(f"member {info.filename!r} inflates more than {limits.ratio:g} "
                                 f"times (it claims {_mib(info.file_size)} from "
                                 f"{_mib(info.compress_size)})")
            if d.eof:
                break
        if not d.eof:
            raise PartError(f"zip member {info.filename!r} is cut short", kind="unreadable")
    else:
        raise PartError(f"zip member {info.filename!r} uses compression method {method}; a "
                        f"3MF package uses deflate or none", kind="unreadable")
    if produced != info.file_size:
        raise PartError(f"zip member {info.filename!r} holds {produced} bytes but its header "
                        f"says {info.file_size}; the archive is corrupt", kind="unreadable")
    return produced
