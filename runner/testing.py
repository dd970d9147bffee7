"""Helpers for driving single blocks in tests (the compiler does the same steps)."""

from __future__ import annotations

import numpy as np

from .block import Context, block_class
from .errors import DiagramError


def make_block(type_name: str, params: dict | None = None, in_widths: dict | None = None,
               batch: int = 1, name: str = "blk", names: dict | None = None, base_dir=None,
               step: float | None = None):
    """Construct, configure and prepare one block as the compiler would.

    Parameters
    ----------
    type_name : str
        Registered block type, e.g. ``"math.gain"``.
    params : dict
        Raw parameter values as they would appear in YAML.
    in_widths : dict
        Width of each input port (default 1 for every declared input).
    step : float, optional
        The master step, for blocks whose sample time defaults to it (:attr:`Block.master_step`).
    """
    cls = block_class(type_name)
    if cls is None:
        raise DiagramError(f"unknown block type '{type_name}'")
    blk = cls(name, params or {}, ctx=Context(names=names or {}, base_dir=base_dir))
    widths = {n: 1 for n in blk.input_names()}
    widths.update(in_widths or {})
    blk.bind(widths, batch, step=step)
    return blk


def out(blk, t, x, u):
    """Outputs of ``blk`` as a list of float arrays, with inputs given as plain lists."""
    u = [np.atleast_2d(np.asarray(v, dtype=float)) for v in u]
    return [np.asarray(y) for y in blk.outputs(t, x, u, blk.p)]


def batched(blk, **members):
    """Give ``blk`` batched parameters as the compiler does, then prepare it again.

    ``batched(blk, kp=[1, 2, 3])`` makes a batch of three members.
    """
    size = None
    for name, values in members.items():
        blk.set_batched(name, values)
        size = len(values)
    blk.prepare(blk.p, size)
    return blk
