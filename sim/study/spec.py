"""The study spec: which cases to run.

A spec is a TOML file (or one of the built-ins in `sim/study/specs/`)::

    name = "fig4"
    description = "l_h / lambda against xi_dr (paper Fig. 4)"
    base = "paper-D12.0"          # a preset name, or a case TOML path (relative to the spec)
    seeds = [0, 1, 2]             # numerics.seed of each case (default [0])
    stop = "helical"              # end each run at helical initiation, or "lockup"

    [set]                         # fixed overrides for every case
    "numerics.element_length_m" = 4e-3

    [grid]                        # the cartesian product of these lists
    "pipe.inner_diameter_m" = [6.6e-3, 12.0e-3, 18.5e-3]

    [[case]]                      # and/or an explicit list of cases
    xi_r = 0.01                   # dimensionless targets: see sim/study/scaling.py
    xi_dr = 0.03

Keys are any field of the data model as `section.field`, or the dimensionless
targets xi_r, xi_dr, kappa_n_bar, elements_per_lambda.
"""

from __future__ import annotations

import hashlib
import itertools
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from sim.errors import ConfigError
from sim.model import Case, short_repr
from sim.presets import PRESETS
from sim.study.scaling import DIMENSIONLESS_KEYS, apply_dimensionless

STOPS = ("helical", "lockup")
_SPEC_KEYS = {"name", "description", "base", "seeds", "stop", "set", "grid", "case", "field"}


Scalar = bool | int | float | str
"""A value a spec may give a field: TOML's scalars (the data model checks the rest)."""


class _SpecFile(BaseModel):
    """The types of a spec file's keys, checked strictly (pydantic) before anything
    else: `seeds = 5`, `grid = 5`, `case = [5]`, `base = 5` are refused in one line."""

    model_config = ConfigDict(strict=True, extra="forbid")

    name: str | None = None
    description: str = ""
    base: str = "paper-D12.0"
    seeds: list[int] = [0]
    stop: str = "helical"
    set: dict[str, Scalar] = {}
    grid: dict[str, list[Scalar]] = {}
    case: list[dict[str, Scalar]] = []
    field: str | None = None


def _spec_error(where: object, exc: ValidationError, data: Any) -> ConfigError:
    """The first problem of a ValidationError as one line: key, value, expected type."""
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"])
    if err["type"] == "extra_forbidden":
        return ConfigError(
            f"{where}: {loc}: unknown key (allowed: {', '.join(sorted(_SPEC_KEYS))})"
        )
    value = err.get("input")
    what = {
        "list_type": "a list",
        "dict_type": "a table",
        "int_type": "an integer",
        "string_type": "a string",
    }.get(err["type"], err["msg"].lower().removeprefix("input should be "))
    return ConfigError(f"{where}: {loc} = {short_repr(value)}: must be {what}")


@dataclass(frozen=True)
class StudyCase:
    """One run of a study: the resolved case, and the overrides that made it."""

    case: Case
    params: dict[str, Any]
    stop: str

    @property
    def key(self) -> str:
        """Content key: the same case and stop rule always give the same key."""
        text = f"stop = {self.stop!r}\n" + self.case.to_toml()
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StudySpec:
    name: str
    base: Case
    seeds: tuple[int, ...] = (0,)
    stop: str = "helical"
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    cases: tuple[dict[str, Any], ...] = ()
    description: str = ""
    source: Path | None = None
    field_preset: str | None = None

    def expand(self) -> list[StudyCase]:
        """Every case of the study, in a stable order; validated before anything runs."""
        rows: list[dict[str, Any]] = []
        if self.grid:
            keys = list(self.grid)
            rows += [dict(zip(keys, values)) for values in itertools.product(*self.grid.values())]
        rows += [dict(c) for c in self.cases]
        if not rows:
            rows = [{}] if not (self.grid or self.cases) else []
        out = []
        for row in rows:
            for seed in self.seeds:
                params = {**self.fixed, **row, "numerics.seed": seed}
                out.append(StudyCase(resolve(self.base, params, self.name), params, self.stop))
        return out


STUDY_SNAPSHOT_RATE_HZ = 10.0
"""A study keeps events, not shapes: snapshots at 10 Hz unless the spec sets the rate
(long runs at 59.94 Hz would need gigabytes). Not lower: the engine checks its stop
conditions (2 cm past l_h, lock-up) between snapshots."""


def resolve(base: Case, params: dict[str, Any], name: str) -> Case:
    """Apply a study row: data-model fields first, then the dimensionless targets."""
    dimless = {k: v for k, v in params.items() if k in DIMENSIONLESS_KEYS}
    fields = {k: v for k, v in params.items() if k not in DIMENSIONLESS_KEYS}
    fields.setdefault("numerics.snapshot_rate_hz", STUDY_SNAPSHOT_RATE_HZ)
    case = base.with_overrides({**fields, "name": name})
    return apply_dimensionless(case, dimless) if dimless else case


def _columns(data: dict[str, Any]) -> dict[str, list[Any]]:
    """Every value each key takes in the grid and the [[case]] entries."""
    out: dict[str, list[Any]] = {k: list(v) for k, v in data.get("grid", {}).items()}
    for row in data.get("case", []):
        for k, v in row.items():
            out.setdefault(k, []).append(v)
    return out


def builtin_specs() -> dict[str, Path]:
    folder = resources.files("sim.study") / "specs"
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir() if str(p).endswith(".toml")}


def load_spec(name_or_path: str | Path, seeds: tuple[int, ...] | None = None) -> StudySpec:
    """A built-in spec by name (fig4, fig6, ...) or a spec TOML file."""
    builtins = builtin_specs()
    path = Path(name_or_path)
    if str(name_or_path) in builtins and not path.exists():
        path = builtins[str(name_or_path)]
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(
            f"{name_or_path}: no such spec file or built-in study "
            f"(built-in: {', '.join(sorted(builtins))})"
        ) from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the spec ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {exc.start}); not a spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    return spec_from_dict(data, path, seeds)


def spec_from_dict(
    data: dict[str, Any], path: Path | None = None, seeds: tuple[int, ...] | None = None
) -> StudySpec:
    where = path or "<spec>"
    try:
        _SpecFile.model_validate(data)
    except ValidationError as exc:
        raise _spec_error(where, exc, data) from None
    if seeds is not None:
        bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int)]
        if bad:
            raise ConfigError(f"--seeds {short_repr(bad[0])}: must be integers")
    for key, values in {**data.get("set", {}), **_columns(data)}.items():
        if key in DIMENSIONLESS_KEYS:
            for v in values if isinstance(values, list) else [values]:
                if isinstance(v, bool) or not isinstance(v, int | float):
                    raise ConfigError(f"{where}: {key} = {short_repr(v)}: must be a number")
    if "numerics.seed" in {**data.get("set", {}), **_columns(data)}:
        raise ConfigError(
            f"{where}: numerics.seed: give the seeds as seeds = [0, 1, ...] (a seed in "
            "[set], [grid] or [[case]] would be overridden by them)"
        )
    base_name = data.get("base", "paper-D12.0")
    if base_name in PRESETS:
        base = PRESETS[base_name]
    else:
        base_path = Path(base_name) if path is None else path.parent / base_name
        if not base_path.exists():
            raise ConfigError(
                f"{where}: base = {base_name!r}: neither a preset ({', '.join(PRESETS)}) "
                "nor a case file"
            )
        base = Case.load(base_path)
    stop = data.get("stop", "helical")
    if stop not in STOPS:
        raise ConfigError(f"{where}: stop = {stop!r}: allowed values {', '.join(STOPS)}")
    grid = data.get("grid", {})
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: grid.{key}: must be a non-empty list of values")
    seed_list = tuple(seeds) if seeds is not None else tuple(data.get("seeds", [0]))
    if not seed_list or not all(0 <= s < 2**64 for s in seed_list):
        raise ConfigError(
            f"{where}: seeds = {list(seed_list)!r}: a non-empty list of integers >= 0"
        )
    cases = tuple(data.get("case", ()))
    fixed = dict(data.get("set", {}))
    field_name = data.get("field")
    if field_name is not None:
        if field_name not in PRESETS:
            raise ConfigError(
                f"{where}: field = {field_name!r}: not a preset ({', '.join(PRESETS)})"
            )
        # section 4.3: match the groups that matter, xi_dr and mu
        groups = PRESETS[field_name].groups()
        fixed.setdefault("xi_dr", groups["xi_dr"])
        fixed.setdefault("friction.dynamic", groups["mu"])
        fixed.setdefault("xi_r", base.groups()["xi_r"])  # xi_r does not matter (Fig. 8)
    if "grid" in data and not grid and not cases:
        raise ConfigError(f"{where}: grid is empty: give at least one list, or [[case]] entries")
    spec = StudySpec(
        name=str(data.get("name", path.stem if path else "study")),
        base=base,
        seeds=seed_list,
        stop=stop,
        fixed=fixed,
        grid=dict(grid),
        cases=cases,
        description=str(data.get("description", "")),
        source=path,
        field_preset=field_name,
    )
    spec.expand()  # validate every case now: a bad field fails before any work starts
    return spec
