"""On-disk cache of generated model code, keyed by a hash of the model's parameters.

The derivation (sympy) takes seconds; loading its generated Python takes milliseconds.
Files live in ``$SIMWIRE_CACHE/robotics`` (default ``~/.cache/simwire/robotics``), one
per model: ``arm_<key>.py``, where ``key`` is the sha256 of the model's parameters, the
generator version and the sympy version (and ``arm_<key>.c`` beside it, the C of the
same functions for the native engine, written when a native block first asks).  The
file's first line records the key and the sha256 of the rest of the file; a file whose
line does not match what it holds (an interrupted write, an edit) is ignored and
rewritten.

Nothing is unpickled and nothing is passed to ``eval``: the file holds only source that
sympy's code printers produced from simwire's own expressions, and it is compiled from
the very bytes whose hash was checked (no second read between check and import).
Writes are atomic (temporary file + rename), so parallel workers deriving the same model
at once are safe.  An unwritable cache just means the code is compiled in memory.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.util
import os
import tempfile
from pathlib import Path

_MAGIC = "# simwire.robotics generated code"


def cache_dir() -> Path:
    """``$SIMWIRE_CACHE/robotics``, or ``~/.cache/simwire/robotics``."""
    root = os.environ.get("SIMWIRE_CACHE") or Path.home() / ".cache" / "simwire"
    return Path(root) / "robotics"


def _stamp(key: str, body: str, suffix: str = ".py") -> str:
    digest = hashlib.sha256(body.encode()).hexdigest()
    if suffix == ".c":                                          # a comment in either language
        return f"/* {_MAGIC[2:]} key={key} sha256={digest} */\n"
    return f"{_MAGIC} key={key} sha256={digest}\n"


class _VerifiedLoader(importlib.abc.SourceLoader):
    """Loads a module from source bytes already read and checked (no second read)."""

    def __init__(self, path: str, data: bytes):
        self.path, self.data = path, data

    def get_filename(self, fullname):
        return self.path

    def get_data(self, path):
        return self.data


def _module(key: str, text: str, path: str):
    name = f"simwire.robotics._generated_{key[:16]}"
    loader = _VerifiedLoader(path, text.encode())
    spec = importlib.util.spec_from_loader(name, loader, origin=path)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def read(key: str, folder: Path | None = None, suffix: str = ".py") -> str | None:
    """The cached source for ``key`` if present and intact, else None.

    ``suffix`` chooses the file: ``.py`` (the module) or ``.c`` (the native engine's C).
    """
    path = (folder or cache_dir()) / f"arm_{key}{suffix}"
    try:
        text = path.read_bytes().decode()
    except (OSError, UnicodeDecodeError):
        return None
    first, _, body = text.partition("\n")
    if first + "\n" != _stamp(key, body, suffix):
        return None
    return body


def write(key: str, body: str, folder: Path | None = None, suffix: str = ".py") -> Path | None:
    """Store ``body`` atomically (as ``arm_<key><suffix>``); None when the cache folder
    cannot be written."""
    folder = folder or cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".arm_", suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(_stamp(key, body, suffix) + body)
        path = folder / f"arm_{key}{suffix}"
        os.replace(tmp, path)
        return path
    except OSError:
        return None


def load(key: str, generate, folder: Path | None = None):
    """The module for ``key``: from the cache, or made by ``generate()`` (source text)
    and stored.

    Returns
    -------
    module, bool
        The loaded module and whether it came from the cache.
    """
    folder = folder or cache_dir()
    body = read(key, folder)
    cached = body is not None
    if body is None:
        body = generate()
        write(key, body, folder)
    # compile the stamp line too, so that tracebacks point at the file's own lines
    return _module(key, _stamp(key, body) + body, str(folder / f"arm_{key}.py")), cached
