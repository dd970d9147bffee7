"""One BLAS thread for the small matrix work around a run.

Fusing linear groups and their step matrices (``expm`` of a few dozen states per batch
member) are many small products.  OpenBLAS runs each on all cores and leaves its threads
spinning afterwards, which then compete with the native engine's own threads: a tuning
iteration of ``exo_cascade`` took 0.45 s instead of 0.19 s.  :func:`one_thread` sets the
thread count of numpy's and scipy's OpenBLAS to 1 for a block of code and back after.

This is what threadpoolctl does for every BLAS; here only the OpenBLAS builds of the
numpy and scipy wheels are looked for (by their exported ``*set_num_threads*``), and the
context does nothing where they are not found.
"""

from __future__ import annotations

import ctypes
import glob
import os
from contextlib import contextmanager

_FOUND = None


def _controls() -> list:
    """``[(get, set)]`` of the OpenBLAS libraries loaded by numpy and scipy."""
    global _FOUND
    if _FOUND is not None:
        return _FOUND
    _FOUND = []
    import numpy
    folders = [os.path.dirname(numpy.__file__) + ".libs"]
    try:
        import scipy
        folders.append(os.path.dirname(scipy.__file__) + ".libs")
    except ImportError:
        pass
    for folder in folders:
        for path in glob.glob(os.path.join(folder, "*openblas*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for suffix in ("64_", ""):
                get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None)
                put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    get.restype, put.argtypes = ctypes.c_int, [ctypes.c_int]
                    _FOUND.append((get, put))
                    break
    return _FOUND


@contextmanager
def one_thread():
    """Run the block with one OpenBLAS thread (numpy's and scipy's), then restore."""
    controls = _controls()
    saved = [get() for get, _put in controls]
    for _get, put in controls:
        put(1)
    try:
        yield
    finally:
        for (_get, put), n in zip(controls, saved):
            put(n)
