"""The results table of a study: one CSV row per finished case, keyed by content.

Rows are appended (and flushed) as cases finish, so a killed study loses only the
cases that were running; on a rerun the keys already present are skipped.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

COLUMNS = (
    "key", "name", "seed", "params", "injector",
    "D_m", "d_m", "dr_m", "v_m_s", "mu", "kappa_n_1_m",
    "lambda_m", "xi_r", "xi_dr", "eta", "kappa_n_bar",
    "l_h_m", "P_h_n", "P_h_std_n", "l_l_self_contact_m", "l_l_tip_stop_m",
    "l_h_theory_m", "P_h_theory_n", "l_l_theory_m", "l_l_curved_theory_m",
    "l_h_column_m", "l_h_ratio", "l_h_column_ratio", "P_h_ratio", "l_l_ratio",
    "l_h_bar", "l_h_bar_eq21", "P_h_bar", "l_l_bar",
    "stop_reason", "max_penetration_over_dr", "n_elements", "dt_s", "wall_time_s",
    "version", "error", "P_h_before_n", "l_top_first_m",
)  # fmt: skip


class ResultsTable:
    """A CSV results table at `path` (created with a header on first write)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def keys(self) -> set[str]:
        return {row["key"] for row in self.rows() if not row.get("error")}

    def rows(self) -> list[dict[str, str]]:
        if not self.path.exists():
            return []
        with self.path.open(newline="") as fh:
            return list(csv.DictReader(fh))

    def append(self, row: dict[str, Any]) -> None:
        new = not self.path.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow({k: _cell(row.get(k)) for k in COLUMNS})
            fh.flush()

    def column(self, name: str) -> np.ndarray:
        """A numeric column as floats (NaN where empty), finished cases only."""
        return np.array(
            [float(r[name]) if r.get(name) not in ("", None) else math.nan
             for r in self.rows() if not r.get("error")]
        )  # fmt: skip


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return value
