"""Shared helpers: write a diagram given as a dict, compile and run it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
DIAGRAMS = REPO / "diagrams"


def write_diagram(folder: Path, spec: dict, name: str = "d.yaml") -> Path:
    path = Path(folder) / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def compile_spec(folder, spec, batch=None, overrides=None, **options):
    from simwire.compiler import compile
    from simwire.diagram import load_diagram
    return compile(load_diagram(write_diagram(folder, spec), overrides=overrides), batch=batch, **options)


def run_spec(folder, spec, batch=None, overrides=None, out_dir=None, **options):
    return compile_spec(folder, spec, batch, overrides, **options).run(out_dir=out_dir)


@pytest.fixture
def winter_dir():
    """The folder holding Winter's gait tables, found through SIMWIRE_DATA_PATH."""
    for folder in os.environ.get("SIMWIRE_DATA_PATH", "").split(os.pathsep):
        if folder and (Path(folder) / "winter_knee_prosthesis_inputs.csv").is_file():
            return Path(folder)
    pytest.skip("Winter's gait data not found: set SIMWIRE_DATA_PATH to ../shared/data/winter "
                "(make test does this when the folder exists)")


# ----------------------------------------------------------------------------- test blocks
import numpy as _np

from simwire.block import Block, Param, Port


class FaultAt(Block):
    """Test block: passes its input through, then raises or outputs NaN from ``time`` on."""

    type_name = "test.fault"
    inputs = (Port("in", None),)
    output_ports = (Port("out", None),)
    params = (Param("time", 1.0), Param("mode", "raise", kind="choice", choices=("raise", "nan")))

    def outputs(self, t, x, u, p):
        if t >= p.time - 1e-12:
            if p.mode == "raise":
                raise ZeroDivisionError("simulated failure")
            return (_np.full_like(_np.asarray(u[0], float), _np.nan),)
        return (u[0],)
