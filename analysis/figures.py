"""The paper's figures, from recordings and from parameter-study results tables.

Each function writes one PNG and returns its path:

- `fig3b`: P against l for one or more force curves, l_h marked, Eq. 6 and Eq. 8;
- `fig4`: l_h / lambda against xi_dr with Eq. 21 and its envelope for mu +- dmu,
  and Eq. 21 times the finite-column delay of the onset (`sim/column.py`);
- `fig5`: the dimensionless P_h of Eq. 22 against xi_dr;
- `fig6`: l_h / lambda against the dimensionless speed eta, per clearance;
- `fig7`: l_l / lambda against kappa_n lambda, with Eq. 10;
- `fig8`: the collapse of l_h / lambda over xi_r, with the field range shaded.

The study figures read `sim.study.ResultsTable` CSVs (the columns of
`sim/study/results.py`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import AnalysisError
from sim import theory
from sim.column import onset_delay
from sim.presets import PAPER_MU, PAPER_MU_UNCERTAINTY
from sim.study.results import ResultsTable

FIELD_XI_DR = (0.002, 0.003)  # section 5.4


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class Series:
    """One P(l) curve for Fig. 3b."""

    label: str
    l_m: np.ndarray
    P_n: np.ndarray
    l_h_m: float | None = None
    style: str = "o"
    l_l_m: float | None = None
    """Lock-up (the recording's own event, else the force's runaway)."""


def _save(fig: Any, path: Path) -> Path:
    """Publish the figure atomically; an existing PNG is kept and the new one numbered
    (NAME-1.png, ...): the path written is returned."""
    from sim.recording.files import atomic_output

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    try:
        with atomic_output(path, overwrite="rename") as (final, fh):
            fig.savefig(fh, format="png", dpi=130)
    finally:
        _pyplot().close(fig)
    return final


def fig3b(
    series: Sequence[Series], path: str | Path, *, EI: float, w: float, dr: float, mu: float
) -> Path:
    """Fig. 3b: injection force against injected length, l_h and lock-up marked, with
    the theory. Measured curves (circles) are drawn over simulated ones (lines), so
    that neither hides the other."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    l_max = max(float(s.l_m.max()) for s in series) if series else 1.0
    l_th = np.linspace(0, min(l_max, 0.999 * theory.lockup_length(EI, w, dr, mu)), 400)
    P_th = [theory.force_after_helix(x, EI, w, dr, mu) for x in l_th]
    ax.plot(l_th, np.array(P_th) * 1e3, "k-", lw=1.2, label="theory (Eqs. 6, 8)", zorder=2)
    l_h = theory.helical_initiation_length(EI, w, dr, mu)
    ax.axvline(l_h, color="k", ls=":", lw=1, label=f"Eq. 7: $l_h$ = {l_h:.3f} m")
    for i, (s, color) in enumerate(zip(series, ("C0", "C3", "C2", "C1"))):
        step = max(1, len(s.l_m) // 400)
        measured = s.style == "o"
        kw: dict[str, Any] = (
            {"ms": 3.0, "mfc": "none", "mew": 0.9, "zorder": 4}
            if measured
            else {"lw": 1.3, "alpha": 0.8, "zorder": 3}
        )
        ax.plot(s.l_m[::step], s.P_n[::step] * 1e3, "o" if measured else "-", color=color,
                label=s.label, **kw)  # fmt: skip
        if s.l_h_m is not None:
            ax.axvline(s.l_h_m, color=color, ls="--", lw=1,
                       label=f"{_short(s.label)}: $l_h$ = {s.l_h_m:.3f} m")  # fmt: skip
        if s.l_l_m is not None and len(s.l_m):
            p = float(np.interp(s.l_l_m, s.l_m, s.P_n)) * 1e3
            ax.plot([s.l_l_m], [p], "v" if measured else "X", ms=9, color=color, mec="k",
                    zorder=5 + i, label=f"{_short(s.label)}: lock-up $l_l$ = {s.l_l_m:.3f} m")  # fmt: skip
    ax.set_xlabel("injected length $l$ (m)")
    ax.set_ylabel("injection force $P$ (mN)")
    finite = [np.nanmax(s.P_n) for s in series if len(s.P_n)]
    top = max([*finite, 3 * theory.helical_load(EI, w, dr)]) * 1e3
    lowest = min([0.0, *(float(np.nanmin(s.P_n)) for s in series if len(s.P_n))]) * 1e3
    ax.set_ylim(bottom=lowest - 0.03 * top, top=1.1 * top)  # not the diverging theory's
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Injection force (paper Fig. 3b)")
    return _save(fig, Path(path))


def _short(label: str) -> str:
    """A series' kind without its file name: "virtual rig (demo-...)" -> "virtual rig"."""
    return label.split(" (")[0]


def _log_ticks(axis: Any, lo: float, hi: float) -> None:
    """Plain-number ticks on a log axis at 1, 2, 3, 5 per decade, thinned to at most
    six, with no minor labels (matplotlib's defaults overlap, e.g. 3e-2 and 4e-2)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    decades = range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
    ticks = [m * 10.0**d for d in decades for m in (1, 2, 3, 5) if lo <= m * 10.0**d <= hi]
    while len(ticks) > 6:
        ticks = ticks[::2]
    axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _rows(table: ResultsTable | str | Path) -> list[dict[str, str]]:
    t = table if isinstance(table, ResultsTable) else ResultsTable(table)
    rows = [r for r in t.rows() if not r.get("error")]
    if not rows:
        raise AnalysisError(f"{t.path}: no finished case in the results table")
    return rows


def _col(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r.get(key) not in ("", None) else math.nan for r in rows])


XI_DR = r"$\xi_{\delta r} = \delta r / \lambda$"
L_H_BAR = r"$l_h / \lambda$"


def _eq21_axes(
    ax: Any, xi: np.ndarray, mu: float = PAPER_MU, dmu: float = PAPER_MU_UNCERTAINTY
) -> None:
    x = np.geomspace(max(1e-3, 0.8 * np.nanmin(xi)), 1.25 * np.nanmax(xi), 200)
    f = theory.helical_initiation_length_dimensionless
    ax.plot(x, [f(mu, v) for v in x], "k-", lw=1.2, label=rf"Eq. 21, $\mu$ = {mu:g}")
    ax.plot(x, [f(mu + dmu, v) for v in x], "k--", lw=0.8,
            label=rf"$\mu$ = {mu:g} $\pm$ {dmu:g}")  # fmt: skip
    ax.plot(x, [f(mu - dmu, v) for v in x], "k--", lw=0.8)


def _column_curve(ax: Any, xi: np.ndarray, mu: float) -> None:
    """Eq. 21 times the finite-column delay of the onset (sim/column.py), dotted."""
    x = np.geomspace(max(1e-3, 0.8 * np.nanmin(xi)), 1.25 * np.nanmax(xi), 25)
    f = theory.helical_initiation_length_dimensionless
    ax.plot(x, [f(mu, v) * onset_delay(v, mu) for v in x], "C1:", lw=1.5,
            label=r"Eq. 21 $\times$ finite-column delay")  # fmt: skip


def _seed_spread(ax: Any, x: np.ndarray, y: np.ndarray, color: str, what: str) -> None:
    """Every run as a small open square; where several seeds share an x, their mean
    (filled) with a bar from the lowest to the highest."""
    keys = np.unique(np.round(x[np.isfinite(x)], 6))
    groups = [np.isclose(np.round(x, 6), k) & np.isfinite(y) for k in keys]
    n_max = max((int(g.sum()) for g in groups), default=0)
    if n_max <= 1:
        ax.plot(x, y, "s", mfc="none", color=color, label=what)
        return
    ax.plot(x, y, "s", ms=4, mfc="none", color=color, alpha=0.6, label=f"{what}, each seed")
    mean = np.array([np.nanmean(y[g]) if g.any() else np.nan for g in groups])
    lo = np.array([np.nanmin(y[g]) if g.any() else np.nan for g in groups])
    hi = np.array([np.nanmax(y[g]) if g.any() else np.nan for g in groups])
    spread = float(np.nanmax((hi - lo) / np.abs(mean))) * 100
    ax.errorbar(keys, mean, yerr=[mean - lo, hi - mean], fmt="o", ms=5, color=color, capsize=3,
                label=f"{what}, mean and range of {n_max} seeds (range up to {spread:.1f} %)")  # fmt: skip


def fig4(table: ResultsTable | str | Path, path: str | Path) -> Path:
    """Fig. 4: l_h / lambda against xi_dr, simulations (each seed, mean and range)
    against Eq. 21 and its envelope."""
    rows = _rows(table)
    xi, lh = _col(rows, "xi_dr"), _col(rows, "l_h_bar")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    _eq21_axes(ax, xi)
    _column_curve(ax, xi, PAPER_MU)
    _seed_spread(ax, xi, lh, "C0", "simulation")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _log_ticks(ax.xaxis, *ax.get_xlim())
    _log_ticks(ax.yaxis, *ax.get_ylim())
    ax.set_xlabel(XI_DR)
    ax.set_ylabel(L_H_BAR)
    ax.legend(fontsize=8)
    ax.set_title("Helical initiation against clearance (paper Fig. 4)")
    return _save(fig, Path(path))


def fig5(table: ResultsTable | str | Path, path: str | Path) -> Path:
    """Fig. 5: P_h sqrt(dr / (EI w)) against xi_dr, with Eq. 22's 2 sqrt 2."""
    rows = _rows(table)
    xi, ph = _col(rows, "xi_dr"), _col(rows, "P_h_bar")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    ax.axhline(2 * math.sqrt(2), color="k", lw=1.2, label=r"Eq. 22: $2\sqrt{2}$")
    _seed_spread(ax, xi, ph, "C0", "simulation")
    ax.set_xscale("log")
    _log_ticks(ax.xaxis, *ax.get_xlim())
    ax.set_xlabel(XI_DR)
    ax.set_ylabel(r"$P_h \sqrt{\delta r / (EI\, w)}$")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("Force at helical initiation (paper Fig. 5)")
    return _save(fig, Path(path))


def fig6(table: ResultsTable | str | Path, path: str | Path) -> Path:
    """Fig. 6: l_h / lambda against eta = v / v_sound, one series per clearance."""
    rows = _rows(table)
    eta, lh, D = _col(rows, "eta"), _col(rows, "l_h_bar"), _col(rows, "D_m")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    for i, d in enumerate(np.unique(np.round(D, 6))):
        sel = np.round(D, 6) == d
        color = f"C{i}"
        ax.plot(eta[sel], lh[sel], "s", mfc="none", color=color, label=f"D = {d * 1e3:.1f} mm")
        xi = float(_col([r for r, s in zip(rows, sel) if s], "xi_dr")[0])
        mu = float(_col([r for r, s in zip(rows, sel) if s], "mu")[0])
        ax.axhline(theory.helical_initiation_length_dimensionless(mu, xi), color=color, ls="--",
                   lw=1)  # fmt: skip
    ax.set_xscale("log")
    _log_ticks(ax.xaxis, *ax.get_xlim())
    ax.set_xlabel(r"$\eta = v / v_{sound}$")
    ax.set_ylabel(L_H_BAR)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, title="dashed: Eq. 21", title_fontsize=8)
    ax.set_title("Helical initiation against speed (paper Fig. 6)")
    return _save(fig, Path(path))


def fig7(table: ResultsTable | str | Path, path: str | Path) -> Path:
    """Fig. 7: l_l / lambda against kappa_n lambda, with Zheng & Sarmad's Eq. 10."""
    rows = _rows(table)
    kb, lam_col = _col(rows, "kappa_n_bar"), _col(rows, "lambda_m")
    # lock-up: self-contact (the simulation's definition), else the tip stop (the experiment's)
    ll = np.where(np.isnan(_col(rows, "l_l_self_contact_m")), _col(rows, "l_l_tip_stop_m"),
                  _col(rows, "l_l_self_contact_m")) / lam_col  # fmt: skip
    lam, dr, mu = lam_col[0], _col(rows, "dr_m")[0], _col(rows, "mu")[0]
    # EI / w from lambda and dr (Eq. 2): EI / w = (lambda / 2 pi)^4 / dr
    EI_over_w = (lam / (2 * math.pi)) ** 4 / dr
    k = np.linspace(0, max(1.0, np.nanmax(kb)) * 1.05, 200)
    eq10 = [theory.lockup_length_curved(EI_over_w, 1.0, dr, mu, x / lam) / lam for x in k]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    ax.plot(k, eq10, "k--", lw=1, label="Eq. 10 (Zheng & Sarmad)")
    ax.plot(kb, ll, "s", mfc="none", color="C0", label="simulation (self-contact or tip stop)")
    ax.set_xlabel(r"$\kappa_n \lambda$")
    ax.set_ylabel(r"$l_l / \lambda$")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("Lock-up against natural curvature (paper Fig. 7)")
    return _save(fig, Path(path))


def fig8(table: ResultsTable | str | Path, path: str | Path) -> Path:
    """Fig. 8: l_h / lambda against xi_dr for several xi_r: the collapse onto Eq. 21."""
    rows = _rows(table)
    xi, lh, xr, mu = (_col(rows, k) for k in ("xi_dr", "l_h_bar", "xi_r", "mu"))
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    ax.axvspan(*FIELD_XI_DR, color="0.85", label="field range")
    _eq21_axes(ax, xi, mu=float(np.nanmedian(mu)))
    _column_curve(ax, xi, float(np.nanmedian(mu)))
    for i, r in enumerate(np.unique(np.round(xr, 4))):
        sel = np.round(xr, 4) == r
        ax.plot(xi[sel], lh[sel], "s", mfc="none", color=f"C{i}", label=rf"$\xi_r$ = {r:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _log_ticks(ax.xaxis, *ax.get_xlim())
    _log_ticks(ax.yaxis, *ax.get_ylim())
    ax.set_xlabel(XI_DR)
    ax.set_ylabel(L_H_BAR)
    ax.legend(fontsize=7)
    ax.set_title("Collapse over rod slenderness (paper Fig. 8)")
    return _save(fig, Path(path))


STUDY_FIGURES = {"fig4": fig4, "fig5": fig5, "fig6": fig6, "fig7": fig7, "fig8": fig8}
