"""Subcommands of `lockup` owned by `sim`, and the case options they share."""

from __future__ import annotations

import argparse
import json
import math
import re
from typing import Any, NoReturn

from sim.model import Case

_INT = re.compile(r"[+-]?\d+")
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(inf|nan)", re.IGNORECASE)


def _parse_value(text: str) -> Any:
    """A --set value: an integer, a decimal number, true/false, or else a string.

    Only plain decimal notation counts as a number ("2_4" and "0x10" stay strings,
    refused by a numeric field), so no value is read as something else."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if _INT.fullmatch(text):
        return int(text)
    if _FLOAT.fullmatch(text):
        return float(text)
    return text


def add_case_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose a case: a preset or a TOML file, then overrides."""
    from sim.presets import PRESETS

    src = parser.add_mutually_exclusive_group()
    src.add_argument(
        "--preset", metavar="NAME", help=f"a named case ({', '.join(PRESETS)}; default paper-D12.0)"
    )
    src.add_argument("--config", metavar="FILE", help="a case TOML file")
    g = parser.add_argument_group("overrides (SI units)")
    g.add_argument("--pipe-diameter", type=float, metavar="M", help="pipe inner diameter D, m")
    g.add_argument("--speed", type=float, metavar="M/S", help="injection speed v, m/s")
    g.add_argument("--mu", type=float, help="dynamic friction coefficient")
    g.add_argument("--natural-curvature", type=float, metavar="1/M", help="kappa_n, 1/m")
    g.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="any field of the data model, e.g. --set numerics.seed=3 (repeatable)",
    )


def case_from_args(args: argparse.Namespace) -> Case:
    """Build the case the options describe (the paper's Fig. 3 case by default)."""
    from sim.presets import DEFAULT, preset

    if args.config:
        case = Case.load(args.config)
    elif args.preset:
        case = preset(args.preset)
    else:
        case = DEFAULT
    overrides: dict[str, Any] = {}
    named = {
        "pipe_diameter": "pipe.inner_diameter_m",
        "speed": "injection.speed_m_s",
        "mu": "friction.dynamic",
        "natural_curvature": "rod.natural_curvature_1_m",
    }
    for attr, key in named.items():
        if getattr(args, attr) is not None:
            overrides[key] = getattr(args, attr)
    overrides.update(parse_set_options(args.set))
    return case.with_overrides(overrides) if overrides else case


def parse_set_options(items: list[str]) -> dict[str, Any]:
    """`--set SECTION.FIELD=VALUE` options as {"section.field": value}."""
    from sim.errors import ConfigError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--set {item!r}: expected SECTION.FIELD=VALUE")
        out[key.strip()] = _parse_value(value.strip())
    return out


def _finite(value: Any) -> Any:
    """JSON has no inf or NaN: they are written as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def print_json(data: Any) -> None:
    print(json.dumps(_finite(data), indent=2, sort_keys=True, default=float))


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (exit 2), not the usage block;
    subcommands' parsers are of the same class."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class Interrupts:
    """Ctrl-C and SIGTERM during a long command (a context manager).

    While `soft` is true the first signal only sets `signal` (its name): the work
    polls `requested` and stops cleanly at its next check (the engine's stop
    callback). Otherwise, or at a second signal, it raises KeyboardInterrupt
    where the program is, so that `with` blocks (the recording writer) end the
    output as interrupted. The previous handlers come back on exit.
    """

    def __init__(self) -> None:
        self.signal: str | None = None
        self.soft = False
        self._old: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def _handle(self, signum: int, _frame: Any) -> None:
        import signal

        first = self.signal is None
        if first:
            self.signal = signal.Signals(signum).name
        if not (self.soft and first):
            raise KeyboardInterrupt(self.signal)

    def __enter__(self) -> Interrupts:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
