"""Labelled simulation results, their writers, and streaming to disk during a run.

A :class:`Result` holds the time vector, every recorded signal (shape
``(n_times, batch, width)``), their units, the batch's parameter values and metadata
(diagram hash, solver, step, versions, wall time, completion status).  While a model runs,
a :class:`ResultStream` appends finished chunks to ``results.csv`` so that a fault or
Ctrl-C leaves a valid file holding every step computed before it; ``results.npz`` and
``meta.json`` are written when the run ends, however it ends.
"""

from __future__ import annotations

import io
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CSV_FORMAT = "%.17g"


def column_names(name: str, width: int, batch: int) -> list[str]:
    """CSV column names of one signal: ``rec.y``, ``rec.y[i]``, with ``@k`` per batch member."""
    elems = [name] if width == 1 else [f"{name}[{i}]" for i in range(width)]
    if batch == 1:
        return elems
    return [f"{e}@{k}" for k in range(batch) for e in elems]


@dataclass
class Result:
    """Time, named signals (with units), batch values and metadata of one run.

    ``result["rec.y"]`` gives the signal with batch and width axes of length 1 squeezed
    away: shape ``(n,)`` for a scalar signal of a single run, ``(n, batch)`` for a scalar
    signal of a batch, ``(n, batch, width)`` in general.  :meth:`signal` gives the full
    3-D array.
    """

    time: np.ndarray
    signals: dict
    units: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    batch_values: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    @property
    def batch(self) -> int:
        first = next(iter(self.signals.values()), None)
        return 1 if first is None else first.shape[1]

    @property
    def completed(self) -> bool:
        return self.meta.get("status") == "completed"

    def signal(self, name: str) -> np.ndarray:
        """The signal as ``(n_times, batch, width)``."""
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no recorded signal '{name}' (recorded: {', '.join(self.signals)})") from None

    def __getitem__(self, name: str) -> np.ndarray:
        data = self.signal(name)
        if data.shape[2] == 1:
            data = data[:, :, 0]
        if data.shape[1] == 1:
            data = data[:, 0]
        return data

    def __contains__(self, name):
        return name in self.signals

    # ------------------------------------------------------------------ writers
    def columns(self) -> tuple[list[str], np.ndarray]:
        names, blocks = ["time"], [self.time[:, None]]
        for name, data in self.signals.items():
            n, batch, width = data.shape
            names += column_names(name, width, batch)
            blocks.append(data.reshape(n, batch * width))
        return names, np.hstack(blocks) if blocks else np.empty((0, 1))

    def to_csv(self, path) -> Path:
        """Write ``time`` then one column per recorded element (and batch member)."""
        names, table = self.columns()
        path = Path(path)
        with path.open("w", encoding="utf-8") as f:
            f.write(",".join(names) + "\n")
            np.savetxt(f, table, delimiter=",", fmt=CSV_FORMAT)
        return path

    def to_npz(self, path) -> Path:
        """Write the same columns as :meth:`to_csv` as named arrays (plus the raw signals)."""
        names, table = self.columns()
        arrays = {name: table[:, i] for i, name in enumerate(names)}
        np.savez(Path(path), **arrays)
        return Path(path)

    def to_dict(self) -> dict:
        """Column name -> 1-D array, as in the CSV file."""
        names, table = self.columns()
        return {name: table[:, i] for i, name in enumerate(names)}

    @classmethod
    def read(cls, folder) -> "Result":
        """Read a result folder written by ``simwire run`` (``results.npz`` + ``meta.json``)."""
        folder = Path(folder)
        meta = json.loads((folder / "meta.json").read_text())
        data = np.load(folder / "results.npz")
        signals = {}
        batch = int(meta.get("batch", 1))
        for name, info in meta.get("signals", {}).items():
            width = int(info["width"])
            cols = column_names(name, width, batch)
            stacked = np.stack([data[c] for c in cols], axis=1) if cols else np.empty((len(data["time"]), 0))
            signals[name] = stacked.reshape(len(data["time"]), batch, width)
        units = {n: i.get("unit") for n, i in meta.get("signals", {}).items()}
        return cls(np.asarray(data["time"]), signals, units, meta)

    # ------------------------------------------------------------------ plotting
    def plot(self, names=None, file=None, members=None, title=None):
        """Plot recorded signals against time, one axis per signal.

        Parameters
        ----------
        names : list of str, optional
            Signals to plot (default: all).
        file : str or Path, optional
            Save the figure there (PNG, SVG, PDF by extension) instead of only returning it.
        members : sequence of int, optional
            Batch members to draw (default: all, up to 50).

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib
        if file is not None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        names = list(names or self.signals)
        fig, axes = plt.subplots(len(names) or 1, 1, sharex=True, squeeze=False,
                                 figsize=(8, 2.2 * max(1, len(names)) + 0.6))
        for ax, name in zip(axes[:, 0], names):
            data = self.signal(name)
            chosen = list(members) if members is not None else list(range(min(data.shape[1], 50)))
            for k in chosen:
                for i in range(data.shape[2]):
                    label = (f"[{i}]" if data.shape[2] > 1 else "") + (f"@{k}" if data.shape[1] > 1 else "")
                    ax.plot(self.time, data[:, k, i], lw=1, label=label or None)
            unit = self.units.get(name)
            ax.set_ylabel(f"{name}" + (f" [{unit}]" if unit else ""))
            ax.grid(True, alpha=0.3)
            if data.shape[2] > 1 and data.shape[1] == 1:
                ax.legend(loc="best", fontsize="small")
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(title or self.meta.get("diagram", ""))
        fig.tight_layout()
        if file is not None:
            fig.savefig(file, dpi=110)
            plt.close(fig)
        return fig

    def summary(self) -> str:
        """A few lines for the terminal: status, time span, final values."""
        lines = [f"{self.meta.get('diagram', 'diagram')}: {self.meta.get('status', '?')}"
                 f" - {len(self.time)} samples, t = {self.time[0] if len(self.time) else 0:g}"
                 f" .. {self.time[-1] if len(self.time) else 0:g} s, batch {self.batch}, "
                 f"{self.meta.get('solver', '')} h = {self.meta.get('step', 0):g} s, "
                 f"{self.meta.get('wall_time_s', 0):.2f} s wall"]
        for name, data in self.signals.items():
            if not len(data):
                continue
            final = data[-1]
            unit = self.units.get(name) or ""
            if final.size <= 4:
                text = ", ".join(f"{v:.6g}" for v in final.ravel())
            else:
                text = f"min {final.min():.6g}, max {final.max():.6g}"
            lines.append(f"  {name}(end) = {text} {unit}".rstrip())
        return "\n".join(lines)


def versions() -> dict:
    """Versions of simwire, Python and the numeric libraries (read without importing them)."""
    from importlib.metadata import PackageNotFoundError, version
    from . import __version__
    out = {"simwire": __version__, "python": platform.python_version()}
    for package in ("numpy", "scipy", "control", "fmpy", "networkx"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            pass
    return out


class ResultStream:
    """Recorded rows in one preallocated array; every ``chunk`` rows go to ``results.csv``.

    Parameters
    ----------
    signals : list of (name, width, unit)
        What is recorded, in column order.
    batch : int
    rows : int
        How many rows the run records at most.
    out_dir : Path or None
        Where to stream; None keeps everything in memory only.
    chunk : int
        Rows per flush to disk.
    """

    def __init__(self, signals, batch, rows, out_dir=None, chunk=2048):
        self.specs = list(signals)
        self.batch = batch
        self.width = sum(w for _, w, _ in self.specs)
        self.chunk = chunk
        self.buf = np.empty((rows, batch, self.width))
        self.tbuf = np.empty(rows)
        self.fill = 0
        self.flushed = 0
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.csv = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            for stale in ("results.csv", "results.npz", "meta.json"):
                (self.out_dir / stale).unlink(missing_ok=True)
            self.csv = (self.out_dir / "results.csv").open("w", encoding="utf-8")
            names = ["time"]
            for name, width, _ in self.specs:
                names += column_names(name, width, batch)
            self.csv.write(",".join(names) + "\n")
            self.csv.flush()

    def commit(self):
        """The row at ``fill`` is complete."""
        self.fill += 1
        if self.csv is not None and self.fill - self.flushed >= self.chunk:
            self.flush()

    def advance(self, fill):
        """Rows up to ``fill`` were written into :attr:`buf` / :attr:`tbuf` directly (the
        native engine); stream the completed chunks."""
        self.fill = max(self.fill, int(fill))
        if self.csv is not None and self.fill - self.flushed >= self.chunk:
            self.flush()

    def flush(self):
        if self.csv is None or self.fill == self.flushed:
            return
        t = self.tbuf[self.flushed:self.fill]
        data = self.buf[self.flushed:self.fill]
        text = io.StringIO()
        np.savetxt(text, np.hstack([t[:, None], self._member_major(data)]), delimiter=",", fmt=CSV_FORMAT)
        # one write call: a Ctrl-C lands before or after it, never inside a row
        self.csv.write(text.getvalue())
        self.csv.flush()
        self.flushed = self.fill

    def _member_major(self, data):
        """Reorder ``(n, batch, width)`` into the CSV's per-signal, per-member columns."""
        n = data.shape[0]
        parts, start = [], 0
        for _, width, _ in self.specs:
            parts.append(data[:, :, start:start + width].reshape(n, self.batch * width))
            start += width
        return np.hstack(parts) if parts else np.empty((n, 0))

    def result(self, meta, batch_values=None) -> Result:
        self.flush()
        time, data = self.tbuf[:self.fill], self.buf[:self.fill]
        signals, units, start = {}, {}, 0
        for name, width, unit in self.specs:
            signals[name] = data[:, :, start:start + width]
            units[name] = unit
            start += width
        return Result(time, signals, units, meta, batch_values or {})

    def close(self, meta, batch_values=None) -> Result:
        """Flush, then write ``results.npz`` and ``meta.json``; return the :class:`Result`."""
        result = self.result(meta, batch_values)
        if self.csv is not None:
            self.csv.close()
            self.csv = None
            result.to_npz(self.out_dir / "results.npz")
            meta = dict(meta)
            meta["signals"] = {n: {"width": int(w), "unit": u} for n, w, u in self.specs}
            meta["batch"] = self.batch
            meta["files"] = ["results.csv", "results.npz", "meta.json"]
            (self.out_dir / "meta.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
            result.meta = meta
        return result
