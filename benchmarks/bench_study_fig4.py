"""The Fig. 4 study (the paper's six pipes, one seed each) on a local Dask cluster.

Prints the study's wall time (target: under 5 minutes on a 2-core machine), the
parallel speed-up against the sum of the cases' own wall times measured in the
same run, and the table of l_h against Eq. 7 / Eq. 21; draws Figs. 4 and 5.

    .venv/bin/python benchmarks/bench_study_fig4.py [--workers N] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from analysis.figures import fig4, fig5
from sim.commands.study import format_rows
from sim.study import load_spec, run_study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=None, help="keep the table and figures here")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="fig4-"))
    out.mkdir(parents=True, exist_ok=True)
    table_path = out / "fig4.results.csv"
    if table_path.exists():
        table_path.unlink()  # a benchmark measures every case
    spec = load_spec("fig4", seeds=(0,))
    t0 = time.perf_counter()
    table = run_study(spec, table_path, workers=args.workers)
    wall = time.perf_counter() - t0
    rows = table.rows()
    serial = sum(float(r["wall_time_s"]) for r in rows)
    print(format_rows(rows))
    print(f"\nfig4 study: {len(rows)} cases on {args.workers} workers in {wall:.1f} s "
          f"(target < 300 s); sum of case times {serial:.1f} s; "
          f"parallel speed-up {serial / wall:.2f}x")  # fmt: skip
    print(f"figures: {fig4(table, out / 'fig4.png')}, {fig5(table, out / 'fig5.png')}")


if __name__ == "__main__":
    main()
