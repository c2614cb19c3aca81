"""Running a study on Dask: a local cluster by default, or an existing scheduler.

Each case is one task (`run_case`), pure apart from the engine's numba cache:
workers return a results row, the client appends it to the table as it arrives.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sim.errors import ConfigError, LockupError
from sim.study.results import ResultsTable
from sim.study.spec import StudyCase, StudySpec


def planned_cost(sc: StudyCase) -> float:
    """The case's expected work in element-steps, for scheduling: injected to the
    finite column's l_h ("helical") or Eq. 9's l_l ("lockup"), the active length
    growing as l, so l^2 / (2 l0 v dt). Only its order matters; a case whose cost
    cannot be estimated counts as infinite (it starts first)."""
    from sim.column import onset_delay
    from sim.engine.run import explicit_part
    from sim.engine.stability import choose_dt
    from sim.theory import predict

    case = sc.case
    try:
        th = predict(case)
        delay = onset_delay(th["xi_dr"], th["mu"], injector=case.numerics.injector)
        length = th["l_h"] * delay if sc.stop == "helical" else max(th["l_l"], th["l_h"] * delay)
        length = min(length, case.injection.target_length_m)
        dt = choose_dt(explicit_part(case))
        cost = length**2 / (2 * case.numerics.element_length_m * case.injection.speed_m_s * dt)
    except Exception:  # noqa: BLE001 - scheduling only: the run reports the problem
        return math.inf
    return cost if math.isfinite(cost) else math.inf


def longest_first(cases: list[StudyCase]) -> list[StudyCase]:
    """`cases` by decreasing planned cost (ties in their given order): on a few
    workers the long cases start first and the short ones fill the gaps (longest
    processing time first), instead of a long case starting last."""
    return sorted(cases, key=lambda c: -planned_cost(c))


def run_case(sc: StudyCase) -> dict[str, Any]:
    """Simulate one case and compare it with the theory; a results row.

    A case that fails, for whatever reason, gives a row with its "error" (one
    line) instead of raising: one failing case never aborts a study."""
    t0 = time.perf_counter()
    try:
        return _run_case(sc)
    except Exception as exc:  # noqa: BLE001 - recorded in the row, the study goes on
        return error_row(sc, exc, time.perf_counter() - t0)


def error_row(sc: StudyCase, exc: BaseException, wall_time_s: float = 0.0) -> dict[str, Any]:
    """The results row of a case that failed: its identity and the error, one line."""
    import json

    text = str(exc).splitlines()[0] if str(exc) else ""
    if not isinstance(exc, LockupError):
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    case = sc.case
    return {
        "key": sc.key, "name": case.name, "seed": case.numerics.seed,
        "params": json.dumps(sc.params, sort_keys=True, default=str),
        "D_m": case.pipe.inner_diameter_m, "error": text or "failed", "wall_time_s": wall_time_s,
    }  # fmt: skip


def _run_case(sc: StudyCase) -> dict[str, Any]:
    import json

    from sim import __version__
    from sim.column import onset_delay
    from sim.engine import simulate
    from sim.events import P_H_HALF_WINDOW_M
    from sim.theory import predict

    case = sc.case
    th = predict(case)
    row: dict[str, Any] = {
        "key": sc.key, "name": case.name, "seed": case.numerics.seed,
        "params": json.dumps(sc.params, sort_keys=True), "injector": case.numerics.injector,
        "D_m": case.pipe.inner_diameter_m, "d_m": case.rod.diameter_m, "dr_m": case.dr_m,
        "v_m_s": case.injection.speed_m_s, "mu": case.friction.mu,
        "kappa_n_1_m": case.rod.natural_curvature_1_m, "lambda_m": th["lambda"],
        "xi_r": th["xi_r"], "xi_dr": th["xi_dr"], "eta": th["eta"],
        "kappa_n_bar": th["kappa_n_bar"], "l_h_theory_m": th["l_h"], "P_h_theory_n": th["P_h"],
        "l_l_theory_m": th["l_l"], "l_l_curved_theory_m": th["l_l_curved"],
        "l_h_bar_eq21": th["l_h_bar_eq21"], "version": __version__,
        "l_h_column_m": th["l_h"] * onset_delay(th["xi_dr"], th["mu"], injector=case.numerics.injector),
    }  # fmt: skip
    t0 = time.perf_counter()
    try:
        # "helical": stop 2 cm after l_h, enough for the P_h window of section 5.2
        result = simulate(
            case, stop_after_helical_m=P_H_HALF_WINDOW_M if sc.stop == "helical" else None
        )
    except LockupError as exc:
        row["error"] = str(exc)
        row["wall_time_s"] = time.perf_counter() - t0
        return row
    row["wall_time_s"] = time.perf_counter() - t0
    ev = result.events
    lam = th["lambda"]
    row.update(
        l_h_m=ev.l_h_m, P_h_n=ev.P_h_n, P_h_std_n=ev.P_h_std_n,
        l_l_self_contact_m=ev.l_l_self_contact_m, l_l_tip_stop_m=ev.l_l_tip_stop_m,
        stop_reason=ev.stop_reason,
        max_penetration_over_dr=result.metadata.get("max_penetration_over_dr"),
        n_elements=result.metadata.get("n_elements"), dt_s=result.metadata.get("dt_s"),
        P_h_before_n=result.metadata.get("P_h_before_n"),
        l_top_first_m=result.metadata.get("l_top_first_m"),
    )  # fmt: skip
    if ev.l_h_m is not None:
        row["l_h_ratio"] = ev.l_h_m / th["l_h"]
        row["l_h_column_ratio"] = ev.l_h_m / row["l_h_column_m"]
        row["l_h_bar"] = ev.l_h_m / lam
    if ev.P_h_n is not None:
        row["P_h_ratio"] = ev.P_h_n / th["P_h"]
        row["P_h_bar"] = ev.P_h_n * (case.dr_m / (th["EI"] * th["w"])) ** 0.5
    if ev.l_l_self_contact_m is not None:
        row["l_l_ratio"] = ev.l_l_self_contact_m / th["l_l"]
        row["l_l_bar"] = ev.l_l_self_contact_m / lam
    return row


@contextlib.contextmanager
def dask_client(
    scheduler: str | None, workers: int | None, *, connect_timeout_s: float = 10.0
) -> Iterator[Any]:
    """A client of `scheduler` (given up after `connect_timeout_s`), or of a local
    cluster bound to localhost."""
    import logging
    import os

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{connect_timeout_s:g}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: unreachable ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ConfigError(f"--workers = {n}: allowed range [1, inf)")
    cluster = LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
    )  # fmt: skip
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run_study(
    spec: StudySpec,
    out: str | Path | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    schedule: str = "longest-first",
) -> ResultsTable:
    """Run every case of `spec` not already in the results table; return the table.

    `schedule`: "longest-first" (default: by `planned_cost`, as Dask priorities)
    or "spec" (the spec's order, the reference of benchmarks/bench_field_speed.py).

    The table is `out`, or `<spec name>.results.csv` next to the spec file (in
    the current directory for a built-in spec).
    """
    from distributed import as_completed
    from tqdm import tqdm

    if schedule not in ("longest-first", "spec"):
        raise ConfigError(f"schedule = {schedule!r}: allowed 'longest-first' or 'spec'")

    table = ResultsTable(out or default_results_path(spec))
    cases = spec.expand()
    done = table.keys()
    todo = [c for c in cases if c.key not in done]
    if not todo:
        return table
    todo = longest_first(todo) if schedule == "longest-first" else todo
    with dask_client(scheduler, workers) as client:
        futures = [
            client.submit(
                run_case, c, key=f"{spec.name}-{c.key}", pure=False, priority=len(todo) - i
            )
            for i, c in enumerate(todo)
        ]
        bar = tqdm(
            total=len(cases),
            initial=len(cases) - len(todo),
            unit="case",
            desc=spec.name,
            disable=not progress,
        )
        by_future = dict(zip(futures, todo))
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker, a pickling error: one row
                row = error_row(by_future[fut], exc)
            table.append(row)
            bar.update()
        bar.close()
    return table


def default_results_path(spec: StudySpec) -> Path:
    from sim.study.spec import builtin_specs

    if spec.source is not None and spec.source not in builtin_specs().values():
        return spec.source.parent / f"{spec.source.stem}.results.csv"
    return Path.cwd() / f"{spec.name}.results.csv"
