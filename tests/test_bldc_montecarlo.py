"""--monte-carlo batches and envelopes (runner/montecarlo.py)."""

from __future__ import annotations

import numpy as np
import pytest

from simwire.cli import main
from simwire.diagram import find_diagram, load_diagram
from simwire.errors import DiagramError
from simwire.montecarlo import envelope, monte_carlo_batch, parse_monte_carlo

P = np.array([3.473, 0.193, 0.242, 5.3, 1.1])


def test_parse():
    assert parse_monte_carlo("plant.p=normal(1, 0.2)x200") == ("plant.p", "normal", False, (1.0, 0.2), 200)
    assert parse_monte_carlo("plant.l1=uniform+(-0.01, 0.01)x5")[1:3] == ("uniform", True)
    for bad in ("plant.p=normal(1)x3", "plant.p=gauss(1, 2)x3", "p=normal(1, 0.2)x3", "plant.p=normal(1, -1)x3"):
        with pytest.raises(DiagramError):
            parse_monte_carlo(bad)


def test_multiplicative_draws_are_seeded_and_distributed():
    d = load_diagram(find_diagram("bldc_adaptive"))
    a = monte_carlo_batch(["plant.p=normal(1, 0.2)x4000"], d, seed=3)
    b = monte_carlo_batch(["plant.p=normal(1, 0.2)x4000"], d, seed=3)
    assert a.size == 4000 and a.values == b.values
    factors = np.array(a.values["plant.p"]) / P
    # 4000 draws: the sample mean is within 4 standard errors (0.2/sqrt(4000) = 3.2e-3)
    assert np.all(np.abs(factors.mean(0) - 1) < 0.0127)
    assert np.all(np.abs(factors.std(0) - 0.2) < 0.012)
    # independent per entry
    assert abs(np.corrcoef(factors[:, 0], factors[:, 1])[0, 1]) < 0.07


def test_envelope():
    data = np.arange(24.0).reshape(2, 4, 3)
    env = envelope(data)
    assert np.array_equal(env["min"], data[:, 0]) and np.array_equal(env["max"], data[:, -1])
    assert np.allclose(env["p50"], data[:, 1:3].mean(1))


def test_cli_runs_a_batch_of_plants(tmp_path, capsys):
    code = main(["run", "bldc_adaptive", "--set", "time.stop=0.002", "--monte-carlo",
                 "plant.p=normal(1, 0.2)x3", "--seed", "1", "-q", "-o", str(tmp_path)])
    assert code == 0
    text = capsys.readouterr().out
    assert "batch 3" in text and "| rec.Va[0] |" in text
    # 3 members of this arm record more than 64 columns: npz only, unless --csv
    assert not (tmp_path / "results.csv").exists()
    assert "rec.e[0]@2" in np.load(tmp_path / "results.npz").files
