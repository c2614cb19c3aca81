"""`lockup compare RECORDING... [-o FILE.rrd]`: several injection runs side by side on
P(l) in one .rrd: the runs of a test (one recording, several injections), simulations
across seeds (one recording each), or both.

    write_comparison(["test.mcap"], "test-runs.rrd")   # -> Comparison (path, runs)

What the .rrd holds (on "injected_mm", the injected length in millimetres, and
"time", s since each run's injection began):

    /plots/P/<run>           Scalars: each run's P(l) in 1 mm bins, mN, a colour per run
    /plots/P/theory          Scalars: Eqs. 6 and 8 with the first run's case
    /plots/P/events/l_h      points: every run's l_h on its curve (one entity, one colour)
    /plots/P/events/l_l      points: every run's lock-up on its curve
    /summary                 TextDocument: l_h, P_h, l_l, mu per run, their mean and
                             spread, and the theory

The blueprint opens on the whole injection, the P axis on the comparison.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis import pipeline as pl
from analysis.errors import AnalysisError
from analysis.replay import (
    LENGTH,
    THEORY_RGBA,
    Rerun,
    discards_unfinished,
    open_viewer,
    quiet_panels,
    rrd_output,
    whole_run_axis,
)
from sim import theory
from sim.model import Case

RUN_COLOURS = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (127, 127, 127),
)  # fmt: skip
"""One colour per run (matplotlib's tab10), repeated beyond ten."""
L_H_RGBA = (255, 255, 255, 255)
L_L_RGBA = (255, 90, 90, 255)
MN = 1e3


@dataclass(frozen=True)
class Run:
    """One injection run in the comparison."""

    label: str
    analysis: pl.RunAnalysis

    @property
    def l_l_m(self) -> float | None:
        """Lock-up: the recording's own event, else where the force runs away."""
        return self.analysis.columns()["events"]["l_l"] or self.analysis.l_l_force_m


@dataclass(frozen=True)
class Comparison:
    path: Path
    runs: list[Run]
    blueprint: Any = None

    def table(self) -> str:
        return _table(self.runs, markdown=False)


def analyse_runs(
    recordings: Sequence[str | os.PathLike[str]], *, case: Case | None = None, video: bool = True
) -> list[Run]:
    """Every injection run of every recording, labelled "name run N" (or "name" where
    a recording holds one run)."""
    runs: list[Run] = []
    for rec in recordings:
        with pl.open_recording(rec) as reader:
            n = len(pl.list_runs(reader))
            for i in range(n):
                a = pl.analyse(reader, case=case, run=i, video=video)
                name = Path(rec).stem
                runs.append(Run(f"{name} run {a.run.index}" if n > 1 else name, a))
    if not runs:
        raise AnalysisError("compare: give at least one recording")
    return runs


def comparison_blueprint(p_top_n: float, speed_m_s: float) -> Any:
    import rerun.blueprint as rrb

    top = p_top_n * MN
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(
                name="P (mN, 1 mm means) against injected length (mm), every run",
                origin="/plots/P",
                axis_x=whole_run_axis(),
                axis_y=rrb.ScalarAxis(range=(-0.04 * top, top)),
                plot_legend=rrb.PlotLegend(corner="LeftTop"),
            ),
            rrb.TextDocumentView(name="l_h, P_h, l_l, mu of every run", origin="/summary"),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(
            timeline=LENGTH,
            fps=max(speed_m_s * 1e3, 1.0),
            play_state="following",
            state="collapsed",
        ),  # fmt: skip
        *quiet_panels(),
    )


@discards_unfinished
def write_comparison(
    recordings: Sequence[str | os.PathLike[str]],
    rrd_path: str | os.PathLike[str] | None = None,
    *,
    case: Case | None = None,
    video: bool = True,
    spawn: bool = False,
) -> Comparison:
    """Write the comparison of every run of `recordings` (default path: beside the
    first, "-runs.rrd")."""
    if not recordings:
        raise AnalysisError("compare: give at least one recording")
    src = Path(recordings[0])
    out = rrd_output(rrd_path, src.with_name(src.stem + "-runs.rrd"), list(recordings))
    runs = analyse_runs(recordings, case=case, video=video)
    first = runs[0].analysis
    blueprint = comparison_blueprint(_p_top(runs), first.case.injection.speed_m_s)
    log = Rerun(out, "lockup-compare", blueprint)
    for i, run in enumerate(runs):
        _log_run(log, run, (*RUN_COLOURS[i % len(RUN_COLOURS)], 255), i)
    _log_events(log, runs)
    _log_theory(log, first, max(r.analysis.injected_length_max_m for r in runs))
    log.markdown("/summary", _table(runs, markdown=True))
    path = log.close()
    if spawn:
        open_viewer(path)
    return Comparison(path, runs, blueprint)


def _p_top(runs: Sequence[Run]) -> float:
    """The P axis's top: twice the largest P_h or the theory's, or the force at lock-up."""
    cands = [2.0 * runs[0].analysis.theory["P_h"]]
    for r in runs:
        a = r.analysis
        if a.P_h_n is not None:
            cands.append(2.0 * a.P_h_n)
        if r.l_l_m is not None:
            cands.append(1.15 * float(np.interp(r.l_l_m, a.curve.l_m, a.curve.P_n)))
    return max(c for c in cands if math.isfinite(c))


def _times(a: pl.RunAnalysis, l_m: Any) -> np.ndarray:
    """Seconds since the run's injection began at which it reached the lengths `l_m`."""
    return np.asarray(l_m, dtype=np.float64) / a.case.injection.speed_m_s


def _log_run(log: Rerun, run: Run, color: tuple[int, ...], i: int) -> None:
    c = run.analysis.curve
    entity = f"/plots/P/run_{i:02d}"
    log.scalars(entity, _times(run.analysis, c.l_m), c.l_m, c.P_n * MN, name=run.label,
                color=color, size=1.5)  # fmt: skip


def _log_events(log: Rerun, runs: Sequence[Run]) -> None:
    """Every run's l_h and l_l, each kind one entity (one legend entry), on its curve."""
    for key, color, shape in (("l_h", L_H_RGBA, "up"), ("l_l", L_L_RGBA, "down")):
        ls, ps, ts = [], [], []
        for r in runs:
            a = r.analysis
            value = a.l_h_m if key == "l_h" else r.l_l_m
            if value is None:
                continue
            ls.append(value)
            ps.append(float(np.interp(value, a.curve.l_m, a.curve.P_n)) * MN)
            ts.append(float(_times(a, value)))
        if not ls:
            continue
        order = np.argsort(ls)
        name = "l_h of each run" if key == "l_h" else "lock-up of each run"
        log.scalars(f"/plots/P/events/{key}", np.asarray(ts)[order], np.asarray(ls)[order],
                    np.asarray(ps)[order], name=name, color=color, points=True, marker=shape,
                    size=8.0)  # fmt: skip


def _log_theory(log: Rerun, a: pl.RunAnalysis, l_max_m: float) -> None:
    th = a.theory
    grid = np.arange(0.0, min(l_max_m, 0.999 * th["l_l"]), pl.BIN_M)
    p = [theory.force_after_helix(x, th["EI"], th["w"], th["dr"], th["mu"]) for x in grid]
    log.scalars("/plots/P/theory", _times(a, grid), grid, np.asarray(p) * MN,
                name="theory (Eqs. 6, 8)", color=THEORY_RGBA, size=1.5)  # fmt: skip


def _table(runs: Sequence[Run], *, markdown: bool) -> str:
    """l_h, P_h, l_l, mu per run, mean and standard deviation over the runs, theory."""
    rows: list[tuple[str, list[float | None]]] = []
    for r in runs:
        a = r.analysis
        rows.append((r.label, [a.l_h_m, None if a.P_h_n is None else a.P_h_n * MN, r.l_l_m, a.mu]))
    # Mean and spread per source (a test's runs apart from simulations across seeds).
    sources = list(dict.fromkeys(r.analysis.source for r in runs))
    stat_rows: list[tuple[str, list[tuple[float, float] | None]]] = []
    for source in sources:
        group = [v for (_, v), r in zip(rows, runs) if r.analysis.source == source]
        stats: list[tuple[float, float] | None] = []
        for col in zip(*group):
            vals = np.array([v for v in col if v is not None], dtype=np.float64)
            stats.append((float(vals.mean()), float(vals.std())) if vals.size else None)
        name = "mean +- std" if len(sources) == 1 else f"mean +- std, {source} ({len(group)})"
        stat_rows.append((name, stats))
    th = runs[0].analysis.theory
    theory_row = [th["l_h"], th["P_h"] * MN, th["l_l"], th["mu"]]
    fmts = ("{:.4f}", "{:.2f}", "{:.4f}", "{:.3f}")

    def cell(v: float | None, fmt: str) -> str:
        return "-" if v is None or not math.isfinite(v) else fmt.format(v)

    header = ["run", "l_h (m)", "P_h (mN)", "l_l (m)", "mu"]
    body = [[name, *(cell(v, f) for v, f in zip(vals, fmts))] for name, vals in rows]
    for name, stats in stat_rows:
        body.append([name, *(
            "-" if s is None else f"{fmt.format(s[0])} +- {fmt.format(s[1])}"
            for s, fmt in zip(stats, fmts)
        )])  # fmt: skip
    body.append(["theory (Eqs. 7, 3, 9)", *(cell(v, f) for v, f in zip(theory_row, fmts))])
    if markdown:
        a = runs[0].analysis
        title = (f"{len(runs)} runs, case {a.case.name}, D = {a.case.pipe.inner_diameter_m * 1e3:.1f}"
                 f" mm, v = {a.case.injection.speed_m_s:g} m/s")  # fmt: skip
        lines = [f"**{title}**", "", "| " + " | ".join(header) + " |",
                 "|" + "---|" * len(header)]  # fmt: skip
        lines += ["| " + " | ".join(r) + " |" for r in body]
        lines += ["", "- l_h: video, else rod shapes, else the recorded event; l_l: the "
                  "recording's lock-up event, else where the force runs away"]  # fmt: skip
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [header, *body])
