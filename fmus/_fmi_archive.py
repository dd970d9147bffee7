"""FMU archives: checked before anything is read or extracted, extracted safely.

An FMU is a zip archive from an arbitrary source.  Before its model description is read,
every member name is checked: no absolute paths or drive letters, no backslashes, no
``..`` component (zip-slip), no symbolic links or other special files, and a bounded
total size.  A name may appear more than once only if every copy has the same bytes (some
tools write a member twice; which copy a reader sees then does not matter); copies that
differ are refused, wherever they are, since tools disagree on which copy they read.
Extraction then writes only regular files below a fresh temporary folder (each repeated
name once, after checking again that its bytes are those written) and checks again that
nothing resolves outside it.  Problems raise :class:`ArchiveError`,
which the FMU block reports as a :class:`~simwire.errors.DiagramError` (when compiling)
or a :class:`~simwire.errors.FMUError` (when a run starts), and ``simwire validate-fmu``
as a problem: the importer and the validator run the same :func:`check_archive`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
import threading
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
        link, special file), a name twice with different bytes, is larger than :data:`MAX_EXTRACTED_BYTES` unpacked, or has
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
    if twice:  # which copy a reader sees differs between tools: only identical copies are fine
        _check_duplicates(path, infos, twice)
    names = list(dict.fromkeys(names))
    total = sum(i.file_size for i in infos)
    if total > MAX_EXTRACTED_BYTES:
        raise ArchiveError(f"would unpack to {total / 1024 ** 3:.1f} GiB, more than the "
                           f"{MAX_EXTRACTED_BYTES / 1024 ** 3:.0f} GiB accepted")
    if "modelDescription.xml" not in names:
        raise ArchiveError("is not an FMU: the archive has no modelDescription.xml at its top level")
    return Archive(Path(path), tuple(names))


def _check_duplicates(path, infos, twice) -> None:
    """ArchiveError unless every copy of each name in ``twice`` has the same bytes.

    The bytes themselves are compared (not only sizes and CRC-32s, which can be forged to
    match); a copy that cannot be read is a damaged archive.
    """
    with zipfile.ZipFile(path) as zf:
        for name in twice:
            copies = [i for i in infos if i.filename == name]
            first = copies[0]
            for other in copies[1:]:
                if other.is_dir() and first.is_dir():
                    continue
                if other.file_size != first.file_size or not _same_bytes(zf, first, other):
                    raise ArchiveError(f"is refused as unsafe: member {name!r} appears "
                                       f"{len(copies)} times with different contents (tools "
                                       f"disagree on which copy they read)")


def _same_bytes(zf, a, b) -> bool:
    try:
        with zf.open(a) as fa, zf.open(b) as fb:
            while True:
                chunk = fa.read(1 << 20)
                if chunk != fb.read(len(chunk) or 1):
                    return False
                if not chunk:
                    return True
    except _DAMAGED as exc:
        raise _damaged(a.filename, exc) from None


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
        written = set()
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
                if info.filename in written:  # a copy (checked identical): the same bytes again?
                    _check_copy(zf, info, target)
                    continue
                # copy the bytes ourselves: a regular file, never a link or a device
                try:
                    with zf.open(info) as src, open(target, "xb") as dst:
                        shutil.copyfileobj(src, dst)
                except _DAMAGED as exc:
                    raise _damaged(info.filename, exc) from None
                written.add(info.filename)
        for dirpath, dirnames, filenames in os.walk(root):
            for entry in dirnames + filenames:
                if os.path.islink(os.path.join(dirpath, entry)):
                    raise ArchiveError(f"is refused as unsafe: {entry!r} became a link when extracted")
    except BaseException:
        remove(folder)
        raise
    return folder


_SHARED: dict = {}  # SHA-256 of an archive's bytes -> its folder, extracted once in this process
_SHARED_LOCK = threading.Lock()


def extract_shared(archive: Archive) -> Path:
    """The archive extracted once per process and shared by every run that loads it.

    Keyed by the SHA-256 of the archive's bytes (a changed file is extracted anew);
    folders are deleted when Python exits, never by the caller.  A population on Dask
    then unpacks each FMU once per worker process, however many chunks it runs.
    """
    digest = hashlib.sha256(Path(archive.path).read_bytes()).hexdigest()
    with _SHARED_LOCK:
        folder = _SHARED.get(digest)
        if folder is None or not folder.is_dir():
            if not _SHARED:
                import atexit
                atexit.register(_remove_shared)
            folder = _SHARED[digest] = extract(archive)
    return folder


def _remove_shared() -> None:
    for folder in list(_SHARED.values()):
        remove(folder)
    _SHARED.clear()


def _check_copy(zf, info, target: Path) -> None:
    """ArchiveError unless a repeated member has the bytes already extracted to ``target``
    (the archive may have changed since it was checked)."""
    try:
        with zf.open(info) as src, open(target, "rb") as done:
            while True:
                chunk = src.read(1 << 20)
                if chunk != done.read(len(chunk) or 1):
                    raise ArchiveError(f"is refused as unsafe: member {info.filename!r} appears "
                                       f"more than once with different contents")
                if not chunk:
                    return
    except _DAMAGED as exc:
        raise _damaged(info.filename, exc) from None


def remove(folder: Path | None) -> None:
    """Delete an extraction folder (never fails)."""
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
