"""FMU archives: checked before anything is read or extracted, extracted safely.

An FMU is a zip archive from an arbitrary source.  Before its model description is read,
every member name is checked: no absolute paths or drive letters, no backslashes, no
``..`` component (zip-slip), no symbolic links or other special files, and a bounded
total size.  Extraction then writes only regular files below a fresh temporary folder and
checks again that nothing resolves outside it.  Problems raise :class:`ArchiveError`,
which the FMU block reports as a :class:`~simwire.errors.DiagramError` (when compiling)
or a :class:`~simwire.errors.FMUError` (when a run starts), and ``simwire validate-fmu``
as a problem: the importer and the validator run the same :func:`check_archive`.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
import zipfile
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

#: largest total uncompressed size accepted (a guard against zip bombs)
MAX_EXTRACTED_BYTES = 2 * 1024 ** 3
#: what reading a damaged member raises: bad checksum or data (also a member larger than it
#: declares: zipfile stops at the declared size, then the checksum fails), truncated data,
#: an unknown compression method, encryption
_DAMAGED = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError)


class ArchiveError(Exception):
    """An FMU archive that cannot or must not be used (the message says why)."""


@dataclass(frozen=True)
class Archive:
    """What the member listing of a checked FMU archive tells."""

    path: Path
    names: tuple

    def platforms(self) -> list[str]:
        """The ``binaries/<platform>`` folders holding a file, plus ``c-code`` for sources."""
        found = []
        for name in self.names:
            parts = PurePosixPath(name).parts
            if len(parts) == 3 and parts[0] == "binaries" and parts[1] not in found:
                found.append(parts[1])
        if any(PurePosixPath(n).parts[:1] == ("sources",) and n.endswith(".c") for n in self.names):
            found.append("c-code")
        return found

    def has(self, name: str) -> bool:
        return name in self.names


def _member_problem(info: zipfile.ZipInfo) -> str | None:
    """Why one archive member is unsafe, or None."""
    name = info.filename
    if "\\" in name:
        return f"member {name!r} contains a backslash"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return f"member {name!r} has an absolute path"
    if ".." in PurePosixPath(name).parts:
        return f"member {name!r} points outside the archive ('..' in its path)"
    kind = stat.S_IFMT(info.external_attr >> 16)  # unix file type; 0 when not recorded
    if info.create_system == 3 and kind and kind not in (stat.S_IFREG, stat.S_IFDIR):
        kind = "a symbolic link" if kind == stat.S_IFLNK else "a special file"
        return f"member {name!r} is {kind}"
    return None


def check_archive(path: Path) -> Archive:
    """Check an FMU archive's member list without extracting anything.

    Raises
    ------
    ArchiveError
        If the file is not a zip archive, has an unsafe member (absolute path, ``..``,
        link, special file), is larger than :data:`MAX_EXTRACTED_BYTES` unpacked, or has
        no ``modelDescription.xml``.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except zipfile.BadZipFile:
        raise ArchiveError(f"is not an FMU: {_not_zip(path)}") from None
    except OSError as exc:
        raise ArchiveError(f"cannot be read: {exc.strerror or exc}") from None
    unsafe = [p for p in map(_member_problem, infos) if p]
    if unsafe:
        more = f" (and {len(unsafe) - 1} more)" if len(unsafe) > 1 else ""
        raise ArchiveError(f"is refused as unsafe: {unsafe[0]}{more}")
    names = [i.filename for i in infos]
    twice = sorted(n for n, count in Counter(names).items() if count > 1)
    if twice:  # which copy a reader sees differs between tools
        raise ArchiveError(f"is refused as unsafe: member {twice[0]!r} appears more than once")
    total = sum(i.file_size for i in infos)
    if total > MAX_EXTRACTED_BYTES:
        raise ArchiveError(f"would unpack to {total / 1024 ** 3:.1f} GiB, more than the "
                           f"{MAX_EXTRACTED_BYTES / 1024 ** 3:.0f} GiB accepted")
    if "modelDescription.xml" not in names:
        raise ArchiveError("is not an FMU: the archive has no modelDescription.xml at its top level")
    return Archive(Path(path), tuple(names))


def _not_zip(path) -> str:
    """Why a file zipfile cannot open is no zip archive (a zip's first bytes are ``PK``)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError:
        head = b""
    if head in (b"PK\x03\x04", b"PK\x05\x06"):
        return "a damaged or truncated zip archive (its table of contents cannot be read)"
    return "not a zip archive"


def _damaged(name: str, exc: BaseException) -> ArchiveError:
    return ArchiveError(f"is damaged: member {name!r} cannot be unpacked ({exc})")


def verify(archive: Archive) -> None:
    """Read every member of a checked archive to its end, so that its checksum is tested.

    Raises
    ------
    ArchiveError
        If a member's data is truncated or corrupted (or longer than it declares).
    """
    with zipfile.ZipFile(archive.path) as zf:
        for info in zf.infolist():
            try:
                with zf.open(info) as src:
                    while src.read(1 << 20):
                        pass
            except _DAMAGED as exc:
                raise _damaged(info.filename, exc) from None


def extract(archive: Archive) -> Path:
    """Extract a checked archive into a new temporary folder and return the folder.

    The caller owns the folder and removes it with :func:`remove`.
    """
    folder = Path(tempfile.mkdtemp(prefix="simwire-fmu-"))
    try:
        check_archive(archive.path)  # the file may have changed since it was checked
        root = folder.resolve()
        with zipfile.ZipFile(archive.path) as zf:
            for info in zf.infolist():
                target = (root / info.filename).resolve()
                if target != root and root not in target.parents:
                    raise ArchiveError(f"is refused as unsafe: member {info.filename!r} "
                                       f"resolves outside the extraction folder")
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                # copy the bytes ourselves: a regular file, never a link or a device
                try:
                    with zf.open(info) as src, open(target, "xb") as dst:
                        shutil.copyfileobj(src, dst)
                except _DAMAGED as exc:
                    raise _damaged(info.filename, exc) from None
        for dirpath, dirnames, filenames in os.walk(root):
            for entry in dirnames + filenames:
                if os.path.islink(os.path.join(dirpath, entry)):
                    raise ArchiveError(f"is refused as unsafe: {entry!r} became a link when extracted")
    except BaseException:
        remove(folder)
        raise
    return folder


def remove(folder: Path | None) -> None:
    """Delete an extraction folder (never fails)."""
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
