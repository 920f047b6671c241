"""The scaling study (`morphik scaling`): the power-law fit and its inverse, and a run over the shipped export's
own learning curve."""
import math
import os

import numpy as np

from morphik.commands.scaling import main, power_fit, samples_to_reach

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_power_fit_recovers_a_power_law_and_its_inverse():
    n = np.geomspace(1e5, 1e8, 12)
    a, b = power_fit(n, 80.0 * n ** -0.15 * np.exp(np.sin(np.arange(12)) * 1e-3))
    assert abs(a / 80.0 - 1) < 0.02 and abs(b - 0.15) < 1e-3
    assert math.isclose(samples_to_reach(80.0, 0.15, 80.0 * 1e7 ** -0.15), 1e7, rel_tol=1e-9)
    assert samples_to_reach(5.0, -0.1, 1.0) == math.inf  # a curve that does not fall never gets there


def test_the_study_runs_on_the_shipped_curve(tmp_path, capsys):
    out, png = tmp_path / "scaling.md", tmp_path / "scaling.png"
    assert main([os.path.join(ROOT, "models", "morphik-cpu-fast.pt"), "--min-samples", "5e7",
                 "--out", str(out), "--plot", str(png)]) == 0
    text = out.read_text()
    row = [line for line in text.splitlines() if line.startswith("| morphik-cpu-fast |")]
    assert len(row) == 1 and "564,873" in row[0]
    assert png.stat().st_size > 10_000
