"""The paper's figures are drawn from results tables (content checked elsewhere)."""

import math

import numpy as np
import pytest

from analysis import figures
from analysis.errors import AnalysisError
from sim import theory
from sim.presets import paper_case
from sim.study.results import ResultsTable


def _table(tmp_path):
    """A results table whose rows are the theory itself (Eq. 21 x 1.2, Eq. 22 x 1.5)."""
    t = ResultsTable(tmp_path / "r.csv")
    for D in (6.6e-3, 12e-3, 21.7e-3):
        for seed in (0, 1):
            case = paper_case(D)
            p = theory.predict(case)
            t.append({
                "key": f"{D}-{seed}", "name": "fig4", "seed": seed, "D_m": D, "dr_m": p["dr"],
                "mu": p["mu"], "xi_dr": p["xi_dr"], "xi_r": p["xi_r"], "eta": p["eta"],
                "lambda_m": p["lambda"], "kappa_n_bar": 0.5 * seed,
                "l_h_bar": 1.2 * p["l_h_bar"] * (1 + 0.01 * seed), "P_h_bar": 1.5 * 2 * math.sqrt(2),
                "l_l_bar": p["l_l"] / p["lambda"],
            })  # fmt: skip
    return t


@pytest.mark.parametrize("name", sorted(figures.STUDY_FIGURES))
def test_study_figures_are_written(tmp_path, name):
    path = figures.STUDY_FIGURES[name](_table(tmp_path), tmp_path / f"{name}.png")
    assert path.exists() and path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fig3b(tmp_path):
    p = theory.predict(paper_case())
    l = np.linspace(0, 0.9, 900)
    P = np.array([theory.force_after_helix(x, p["EI"], p["w"], p["dr"], p["mu"]) for x in l])
    s = figures.Series("simulation", l, 1.1 * P, l_h_m=0.7)
    out = figures.fig3b([s], tmp_path / "f3.png", EI=p["EI"], w=p["w"], dr=p["dr"], mu=p["mu"])
    assert out.stat().st_size > 10_000


def test_empty_table_is_an_error(tmp_path):
    with pytest.raises(AnalysisError, match="no finished case"):
        figures.fig4(tmp_path / "none.csv", tmp_path / "x.png")


def test_an_existing_figure_is_kept_and_the_new_one_numbered(tmp_path):
    first = figures.fig4(_table(tmp_path), tmp_path / "fig4.png")
    before = first.read_bytes()
    second = figures.fig4(_table(tmp_path), tmp_path / "fig4.png")
    assert first == tmp_path / "fig4.png" and second == tmp_path / "fig4-1.png"
    assert first.read_bytes() == before and second.stat().st_size > 10_000
    assert not list(tmp_path.glob("*.part"))
