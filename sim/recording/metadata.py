"""The recording's metadata records, built and parsed in one place.

MCAP metadata values are strings: numbers are written with `repr` (they read
back exactly with `float`), the case also as its whole TOML text ("toml").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sim.errors import RecordingError
from sim.model import Case
from sim.recording import channels as ch


def to_text(value: Any) -> str:
    """A metadata value: repr for numbers (exact round trip), str otherwise."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float | int):
        return repr(value)
    return "" if value is None else str(value)


def case_record(case: Case) -> dict[str, str]:
    """The "case" record: section.field -> value, plus name and the TOML text."""
    out = {"name": case.name}
    for section, fields in case.to_dict().items():
        if isinstance(fields, dict):
            out.update({f"{section}.{k}": to_text(v) for k, v in fields.items()})
    out["toml"] = case.to_toml()
    return out


def case_from_record(record: Mapping[str, str]) -> Case:
    """The Case of a "case" record (from its TOML text)."""
    if "toml" not in record:
        raise RecordingError('the "case" metadata record has no "toml" entry')
    return Case.from_toml(record["toml"], source='recording metadata "case"')


def run_record(source: str, **fields: Any) -> dict[str, str]:
    """The "run" record: where the recording comes from, and anything else given."""
    if source not in ch.RUN_SOURCES:
        raise RecordingError(f"run source {source!r}: allowed values {', '.join(ch.RUN_SOURCES)}")
    return {"source": source, **{k: to_text(v) for k, v in fields.items()}}
