"""Generators of bad inputs for every entry point, and the check every one must pass.

Shared by tests/test_fuzz_inputs.py (a short hypothesis run in CI) and
benchmarks/fuzz_inputs.py (>= 500 inputs per entry point, with counts). Every
generated input is invalid by construction (a wrong type, a value out of its
declared range, a broken structure, a damaged recording), so the check is
strict: exit status 2, exactly one line on stderr naming the problem, no
traceback, and no file that existed before changed (recover may add its one
output).

Fields and ranges come from the data model's own metadata (sim.model.SECTIONS,
rig.config.RigConfig.SECTIONS), so new fields are fuzzed automatically.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import math
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from hypothesis import strategies as st

from rig.config import RigConfig
from sim.cli import main
from sim.model import SECTIONS
from sim.presets import DEFAULT

# -- fields and their bad values ----------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FieldInfo:
    key: str  # section.field
    kind: str  # "number", "integer", "bool", "choice", "text"
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    options: tuple[str, ...] = ()


def _fields(sections: dict[str, Any], prefix: str = "") -> list[FieldInfo]:
    out = []
    for name, cls in sections.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            m = f.metadata
            hint = hints[f.name]
            args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
            key = f"{prefix}{name}.{f.name}"
            if "options" in m:
                out.append(FieldInfo(key, "choice", options=tuple(m["options"])))
            elif "lo" in m:
                kind = "integer" if args[0] is int else "number"
                out.append(FieldInfo(key, kind, m["lo"], m["hi"], m["lo_open"], m["hi_open"]))
            elif args[0] is bool:
                out.append(FieldInfo(key, "bool"))
            elif args[0] is str:
                out.append(FieldInfo(key, "text"))
    return out


CASE_FIELDS = _fields(SECTIONS)
RIG_FIELDS = _fields(RigConfig.SECTIONS)

_junk_text = st.text(
    alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), min_size=0, max_size=12
)
_not_number_text = _junk_text.filter(lambda t: not _is_plain_number(t))


def _is_plain_number(text: str) -> bool:
    from sim.commands import _parse_value

    return isinstance(_parse_value(text.strip()), int | float) and not isinstance(
        _parse_value(text.strip()), bool
    )


def _out_of_range(f: FieldInfo) -> st.SearchStrategy[Any]:
    """Numbers outside a field's declared range (or not finite)."""
    options: list[st.SearchStrategy[Any]] = [st.sampled_from([math.nan, math.inf, -math.inf])]
    if math.isfinite(f.hi):
        above = st.floats(min_value=float(f.hi), max_value=1e300, exclude_min=True)
        options.append(above)
        if f.kind == "integer":
            options.append(st.integers(min_value=int(f.hi) + 1, max_value=10**400))
    if math.isfinite(f.lo):
        below = st.floats(min_value=-1e300, max_value=float(f.lo), exclude_max=True)
        options.append(below)
        if f.kind == "integer":
            options.append(st.integers(min_value=-(10**400), max_value=math.ceil(f.lo) - 1))
    if f.kind == "integer":
        options.append(st.floats(allow_nan=False, allow_infinity=False).filter(
            lambda x: x != int(x)))  # fmt: skip
    return st.one_of(options)


def _wrong_type(f: FieldInfo) -> st.SearchStrategy[Any]:
    """TOML values of another type than the field's."""
    lists = st.lists(st.integers(min_value=-5, max_value=5), max_size=3)
    tables = st.dictionaries(st.sampled_from(["a", "b"]), st.integers(), max_size=2)
    if f.kind in ("number", "integer"):
        return st.one_of(_junk_text, st.booleans(), lists, tables)
    if f.kind == "bool":
        return st.one_of(_junk_text, st.integers(), st.floats(allow_nan=False), lists, tables)
    if f.kind == "choice":
        return st.one_of(
            _junk_text.filter(lambda t: t not in f.options), st.integers(), st.booleans(), lists
        )
    return st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans(), lists, tables)


def bad_value(f: FieldInfo) -> st.SearchStrategy[Any]:
    if f.kind in ("number", "integer"):
        return st.one_of(_out_of_range(f), _wrong_type(f))
    return _wrong_type(f)


def _bad_set_text(f: FieldInfo) -> st.SearchStrategy[str]:
    """A --set VALUE text that is wrong for the field."""
    if f.kind in ("number", "integer"):

        def as_text(v: Any) -> str:
            return repr(v) if isinstance(v, float) else str(v)

        return st.one_of(
            _out_of_range(f).map(as_text),
            _not_number_text.filter(lambda t: t.strip().lower() not in ("true", "false")),
            st.sampled_from(["2_4", "0x10", "1e", "--1", "1,5", "true", "false", "1.2.3"]),
        )
    if f.kind == "bool":
        return st.one_of(
            _junk_text.filter(lambda t: t.strip().lower() not in ("true", "false")),
            st.sampled_from(["no", "yes", "1", "0", "False!", "off"]),
        )
    if f.kind == "choice":
        return _junk_text.filter(lambda t: t.strip() not in f.options)
    return st.sampled_from(["5", "1.5", "true", "false"])


# -- documents ------------------------------------------------------------------------


def _replace(data: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    parts = key.split(".")
    node = out
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return out


def _toml(data: dict[str, Any]) -> bytes:
    return tomli_w.dumps(data).encode()


def _not_utf8(b: bytes) -> bool:
    try:
        b.decode("utf-8")
    except UnicodeDecodeError:
        return True
    return False


BROKEN_FILES = st.one_of(
    st.binary(min_size=1, max_size=40).filter(_not_utf8),
    st.sampled_from(
        [b"[rod\n", b"rod = = 1\n", b"\x00\x01", b"name = 'x'\nname = 'y'\n", b"= 3\n"]
    ),
)


def _structural(sections: tuple[str, ...], allowed_top: tuple[str, ...]) -> st.SearchStrategy[Any]:
    """A section replaced by a scalar or a list, an unknown key or section."""
    scalar = st.one_of(st.integers(), _junk_text, st.booleans(), st.floats(allow_nan=False))
    return st.one_of(
        st.tuples(st.sampled_from(sections), st.one_of(scalar, st.lists(scalar, max_size=2))),
        st.tuples(st.sampled_from(sections).map(lambda s: f"{s}.no_such_field"), st.integers()),
        st.tuples(
            st.sampled_from(["colour", "rods", "Pipe", "numeric"]).filter(
                lambda k: k not in allowed_top
            ),
            st.just({"a": 1}),
        ),
    )


@st.composite
def case_files(draw: Any) -> bytes:
    """A case TOML (bytes) with exactly one thing wrong."""
    base = DEFAULT.to_dict()
    how = draw(st.sampled_from(["field", "field", "field", "structure", "name", "file"]))
    if how == "field":
        f = draw(st.sampled_from(CASE_FIELDS))
        return _toml(_replace(base, f.key, draw(bad_value(f))))
    if how == "structure":
        key, value = draw(_structural(tuple(SECTIONS), ("name", *SECTIONS)))
        return _toml(_replace(base, key, value))
    if how == "name":
        return _toml({**base, "name": draw(st.one_of(st.integers(), st.booleans(),
                                                      st.lists(st.integers(), max_size=2)))})  # fmt: skip
    return draw(BROKEN_FILES)


@st.composite
def set_options(draw: Any) -> list[str]:
    """`--set` arguments, one of them wrong."""
    how = draw(st.sampled_from(["value", "value", "value", "key", "form"]))
    if how == "value":
        f = draw(st.sampled_from(CASE_FIELDS))
        return [f"--set={f.key}={draw(_bad_set_text(f))}"]
    if how == "key":
        key = draw(st.one_of(
            st.sampled_from(["rod.colour", "pipe", "nope.x", "rod.diameter_m.x", ".x", "rod."]),
            _junk_text.filter(lambda t: "=" not in t and "." not in t),
        ))  # fmt: skip
        return [f"--set={key}=1"]
    return [f"--set={draw(_junk_text.filter(lambda t: '=' not in t))}"]


@st.composite
def rig_files(draw: Any) -> bytes:
    """A rig.toml (bytes) with exactly one thing wrong."""
    base = {s: {} for s in RigConfig.SECTIONS}
    how = draw(st.sampled_from(["field", "field", "field", "structure", "case", "file"]))
    if how == "field":
        f = draw(st.sampled_from(RIG_FIELDS))
        return _toml(_replace(base, f.key, draw(bad_value(f))))
    if how == "structure":
        key, value = draw(
            _structural(tuple(RigConfig.SECTIONS), ("name", "case", *RigConfig.SECTIONS))
        )
        return _toml(_replace(base, key, value))
    if how == "case":
        f = draw(st.sampled_from(CASE_FIELDS))
        return _toml({**base, "case": _replace({}, f.key, draw(bad_value(f)))})
    return draw(BROKEN_FILES)


_SPEC_BASE: dict[str, Any] = {
    "name": "fuzz",
    "base": "paper-D21.7",
    "seeds": [0],
    "stop": "helical",
    "grid": {"pipe.inner_diameter_m": [21.7e-3]},
}


@st.composite
def spec_files(draw: Any) -> bytes:
    """A study spec (bytes) with exactly one thing wrong."""
    how = draw(st.sampled_from(["top", "top", "grid", "set", "case", "file"]))
    scalar = st.one_of(st.integers(), _junk_text, st.booleans(), st.floats(allow_nan=False))
    if how == "top":
        key, value = draw(st.sampled_from([
            ("base", st.one_of(st.integers(), st.booleans(), _junk_text.filter(_not_base))),
            ("grid", st.one_of(scalar, st.lists(scalar, max_size=2))),
            ("seeds", st.one_of(scalar, st.lists(st.one_of(_junk_text, st.floats(),
                                                          st.integers(max_value=-1)), min_size=1, max_size=2),
                                st.just([]))),
            ("case", st.lists(scalar, min_size=1, max_size=2)),
            ("stop", _junk_text.filter(lambda t: t not in ("helical", "lockup"))),
            ("name", st.one_of(st.integers(), st.lists(st.integers(), max_size=1))),
            ("description", st.integers()),
            ("field", st.one_of(st.integers(), _junk_text.filter(_not_base))),
            ("colour", st.just("red")),
        ]).map(lambda kv: (kv[0], draw(kv[1]))))  # fmt: skip
        return _toml({**_SPEC_BASE, key: value})
    if how in ("grid", "set", "case"):
        f = draw(st.sampled_from(CASE_FIELDS))
        value = draw(bad_value(f))
        if how == "grid":
            return _toml({**_SPEC_BASE, "grid": {f.key: [value]}})
        if how == "set":  # (no grid: a grid key would shadow the [set] one)
            no_grid = {k: v for k, v in _SPEC_BASE.items() if k != "grid"}
            return _toml({**no_grid, "set": {f.key: value}})
        dimless = draw(st.sampled_from(["xi_r", "xi_dr", "elements_per_lambda", "kappa_n_bar"]))
        bad = draw(st.one_of(_junk_text, st.booleans(), st.just(-1.0), st.just(math.nan)))
        pick = draw(st.booleans())
        row = {f.key: value} if pick else {dimless: bad, "xi_r": 0.01, "xi_dr": 0.03}
        if not pick and dimless in ("xi_r", "xi_dr"):
            row[dimless] = bad
        return _toml({k: v for k, v in _SPEC_BASE.items() if k != "grid"} | {"case": [row]})
    return draw(BROKEN_FILES)


def _not_base(text: str) -> bool:
    from sim.presets import PRESETS

    return text not in PRESETS and text.strip() != "" and "/" not in text and "." not in text


# -- recordings ---------------------------------------------------------------------------


def make_recording(path: Path) -> Path:
    """A small recording with every channel in several chunks (force, frames, shapes)."""
    import cv2

    from sim.recording import RecordingWriter

    img = (np.random.default_rng(0).random((24, 32)) * 255).astype(np.uint8)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    with RecordingWriter(path, metadata={"case": {"name": "fuzz"}},
                         attachments={"case.toml": DEFAULT.to_toml().encode()}) as w:  # fmt: skip
        for i in range(8):
            t = np.arange(i * 50, (i + 1) * 50) * 1_000_000
            w.force(t, np.arange(i * 50, (i + 1) * 50), np.zeros(50), np.linspace(0, 1, 50))
            w.frame(int(t[0]), jpeg, i)
            w.rod(int(t[0]), np.zeros((3, 4)), np.zeros(4, bool), i * 0.01)
            w.injector(int(t[0]), 0.1, i * 0.01, i * 0.01, "Run")
            w.event(int(t[0]), "note", f"step {i}")
            w.flush()
    return path


@st.composite
def damaged_recordings(draw: Any, blob: bytes) -> tuple[str, bytes]:
    """(what was done, the bytes) of a recording truncated or with flipped bytes."""
    size = len(blob)
    summary = int.from_bytes(blob[size - 8 - 29 + 9 : size - 8 - 29 + 17], "little")
    how = draw(st.sampled_from(["truncate", "flip", "flip-summary", "flip-data", "flips"]))
    if how == "truncate":
        cut = draw(st.integers(min_value=0, max_value=size - 1))
        return f"truncated at {cut}", blob[:cut]
    b = bytearray(blob)
    if how == "flip-summary":
        positions = [draw(st.integers(min_value=summary, max_value=size - 1))]
    elif how == "flip-data":
        positions = [draw(st.integers(min_value=8, max_value=summary - 1))]
    elif how == "flip":
        positions = [draw(st.integers(min_value=0, max_value=size - 1))]
    else:
        positions = draw(st.lists(st.integers(min_value=0, max_value=size - 1), min_size=2,
                                  max_size=5, unique=True))  # fmt: skip
    for pos in positions:
        b[pos] ^= draw(st.integers(min_value=1, max_value=255))
    return f"{how} at {positions}", bytes(b)


def foreign_recording(path: Path, kind: str, data: bytes) -> Path:
    """A recording whose channels are foreign (no lockup channel), or whose lockup
    channel holds messages that do not decode (kind "undecodable")."""
    from mcap.writer import Writer as McapWriter

    from sim.recording import channels

    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="", library="fuzz")
        if kind == "foreign":
            sid = w.register_schema("acme.Thing", "protobuf", b"")
            cid = w.register_channel("/acme", "protobuf", sid)
        else:
            spec = channels.EVENTS
            sid = w.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
            cid = w.register_channel(spec.topic, spec.message_encoding, sid)
        w.add_message(cid, 1, data, 1)
        w.finish()
    return path


def _undecodable(b: bytes) -> bool:
    from sim.recording import channels

    try:
        channels.EVENTS.message_type.FromString(b)
    except Exception:
        return True
    return False


UNDECODABLE = st.one_of(
    st.sampled_from([b"\xff", b"\x0a\x05ab", b"\x08", b"\x12\x80\x80\x80\x80\x10"]),
    st.binary(min_size=1, max_size=40).filter(_undecodable),
)


# -- the check ------------------------------------------------------------------------------


def snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@dataclasses.dataclass
class Outcome:
    rc: int
    err: str
    out: str
    added: list[str]


def run_cli(
    argv: list[str], folder: Path, allowed_new: Callable[[str], bool] = lambda _: False
) -> Outcome:
    """Run `lockup ARGV` in-process; check that no existing file in `folder` changed."""
    before = snapshot(folder)
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse usage errors
            rc = int(exc.code or 0)
    after = snapshot(folder)
    changed = [k for k in before if after.get(k) != before[k]]
    assert not changed, f"{argv}: changed {changed}"
    added = [k for k in after if k not in before]
    assert all(allowed_new(k) for k in added), f"{argv}: left {added}"
    return Outcome(rc, err.getvalue(), out.getvalue(), added)


def assert_one_line_error(o: Outcome, what: str) -> None:
    assert o.rc == 2, f"{what}: exit {o.rc}, stderr {o.err!r}"
    assert o.err.count("\n") == 1 and o.err.endswith("\n"), f"{what}: stderr {o.err!r}"
    assert "Traceback" not in o.err and ": error: " in o.err, f"{what}: {o.err!r}"
