"""The system C compiler, and a cache of the shared objects simwire builds with it.

Native code (the compiled regressors of the BLDC controller, the native engine's step
loops) is built once and cached in ``$SIMWIRE_CACHE/native`` (default
``~/.cache/simwire/native``) under the sha256 of its source, so a second process loads it
in milliseconds.  The key also covers the compiler and its flags.  Writes are atomic, so
parallel builders of one source are safe.

Caches of code generated from a model (the arm derivations, the BLDC regressors) key on
:func:`generator_key` of the modules that generate it as well, so that a change to a
generator can never be hidden by code it generated before.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

#: ``SIMWIRE_CLONES``: put before a function, an AVX2 copy of it beside the baseline one
#: on x86-64, the one the CPU runs chosen when the library is loaded (vector loops then
#: use 4 doubles; no FMA, so the arithmetic is the baseline's)
CLONES_C = """#ifndef SIMWIRE_CLONES
#if defined(__x86_64__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define SIMWIRE_CLONES __attribute__((target_clones("avx2", "default")))
#endif
#endif
#endif
#ifndef SIMWIRE_CLONES
#define SIMWIRE_CLONES
#endif"""
#: no FMA contraction: the native engine must do the same IEEE arithmetic as numpy;
#: ``#pragma omp simd`` loops (members in lanes) vectorized, without OpenMP's runtime;
#: no errno from libm, so that ``sqrt`` is one instruction in a vectorized loop (the
#: values are the same)
CFLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fopenmp-simd", "-fno-math-errno")


def cache_dir() -> Path:
    root = os.environ.get("SIMWIRE_CACHE") or Path.home() / ".cache" / "simwire"
    return Path(root) / "native"


def generator_key(*files) -> str:
    """A short sha256 of the generator source ``files`` (paths), part of a cache key."""
    digest = hashlib.sha256()
    for file in files:
        digest.update(Path(file).read_bytes())
    return digest.hexdigest()[:16]


def find_compiler() -> str | None:
    """``$CC``, else ``cc``, else ``gcc`` (None when there is none)."""
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


class BuildError(RuntimeError):
    """The C compiler rejected generated code (a simwire bug: the message has its output)."""


def build_cached(source: str, prefix: str = "fn") -> Path | None:
    """The shared object of ``source``, built if not cached; None without a compiler.

    The source is kept beside it (``.c``) so that other generated code can include it.
    """
    cc = find_compiler()
    key = hashlib.sha256("\n".join([source, str(cc), *CFLAGS]).encode()).hexdigest()[:32]
    target = cache_dir() / f"{prefix}_{key}.so"
    if target.is_file() and target.with_suffix(".c").is_file():
        return target
    if cc is None:
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        c_file, so_file = Path(tmp) / "f.c", Path(tmp) / "f.so"
        c_file.write_text(source)
        done = subprocess.run([cc, *CFLAGS, "-o", str(so_file), str(c_file), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise BuildError(f"{cc} failed on generated code:\n{done.stderr[-4000:]}")
        os.replace(c_file, target.with_suffix(".c"))
        os.replace(so_file, target)
    return target
