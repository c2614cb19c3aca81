"""Parameter studies: grids of cases run on Dask, resumable, with a results table.

    from sim.study import load_spec, run_study
    spec = load_spec("fig4")            # a built-in spec, or a path to a TOML file
    table = run_study(spec)             # a local cluster with one worker per core

See `sim/study/spec.py` for the spec format and `sim/study/specs/` for the
built-in studies that reproduce the paper's Figs. 4-8.
"""

from sim.study.results import ResultsTable
from sim.study.runner import run_study
from sim.study.spec import StudySpec, load_spec

__all__ = ["ResultsTable", "StudySpec", "load_spec", "run_study"]
