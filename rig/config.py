"""The rig's configuration (`rig.toml`): ports, calibrations, limits, protocol, the case.

Frozen dataclasses validated on construction (one-line `ConfigError` naming the
field, the value and the allowed range), in SI units. A `rig.toml` has one table
per section, all optional except where the rig needs a port::

    name = "desk rig"
    [injector]        # GRBL 1.1 board driving the slave and master injectors
    port = "/dev/ttyACM0"
    [loadcell]        # the DAQ streaming the load cell at 1 kHz (docs/daq-protocol.md)
    port = "/dev/ttyUSB0"
    calibration = [[12345, 0.0], [32345, 2.0]]   # [ADC counts, newtons] pairs
    [camera]
    source = "0"      # a device index, a URL or a video file
    [protocol]
    runs = 10
    [case]            # the sim.model.Case (rod, pipe, friction, injection); or
    # case = "my-case.toml" at the top level

See rig/examples/rig.toml for every field with its meaning.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from sim.errors import ConfigError
from sim.events import LOCKUP_SPAN_M
from sim.model import FRAME_RATE_HZ, RIG_MAX_SPEED_M_S, Case, Section, choice, num, short_repr
from sim.presets import DEFAULT


def text(default: str, doc: str) -> Any:
    """A free-text field (port name, path, URL)."""
    return field(default=default, metadata={"doc": doc})


DEVICE_KINDS = ("real", "emulated", "virtual")
"""Each device is real hardware, emulated (on a pty: closed-form force, synthetic frames),
or virtual (emulated, driven by the simulator)."""


def device_choice(what: str) -> Any:
    return choice(
        "real",
        f"{what}: real (the hardware), emulated (the project's emulator on a pty, closed-form "
        "physics) or virtual (the emulator driven by the simulator)",
        DEVICE_KINDS,
    )


@dataclass(frozen=True)
class InjectorConfig(Section):
    """The GRBL 1.1 controller that drives the slave and the master injector."""

    SECTION: ClassVar[str] = "injector"

    device: str = device_choice("the GRBL board")
    port: str = text("", "serial port of the GRBL board, e.g. /dev/ttyACM0")
    baud: int = num(115200, "GRBL's serial rate (115200 for stock GRBL 1.1)", lo=1200, hi=4e6)
    mode: str = choice(
        "two-axis",
        "two-axis: slave and master on their own axes, moved by one G1; "
        "ganged: GRBL's dual-axis build drives both motors from one axis",
        ("two-axis", "ganged"),
    )
    slave_axis: str = choice("X", "GRBL axis of the slave injector", ("X", "Y", "Z"))
    master_axis: str = choice("Y", "GRBL axis of the master injector", ("X", "Y", "Z"))
    slave_steps_per_mm: float = num(
        93.0, "slave drive wheel calibration ($100.. setting)", lo=0, hi=1e5, lo_open=True
    )
    master_steps_per_mm: float = num(
        93.0, "master drive wheel calibration", lo=0, hi=1e5, lo_open=True
    )
    max_speed_m_s: float = num(
        RIG_MAX_SPEED_M_S, "per-axis max rate ($110..)", lo=0, hi=RIG_MAX_SPEED_M_S, lo_open=True
    )
    acceleration_m_s2: float = num(
        2.0,
        "per-axis acceleration ($120..); the stopping distance v^2/2a must fit the stream window",
        lo=0,
        hi=50,
        lo_open=True,
    )
    stream_window_m: float = num(
        0.02,
        "most motion queued in GRBL at once: what still runs if the host dies",
        lo=1e-3,
        hi=0.1,
    )
    stream_segment_m: float = num(
        0.00125, "length of each streamed G1 segment of an injection", lo=1e-4, hi=0.05
    )
    status_rate_hz: float = num(100.0, "status polling rate ('?')", lo=1, hi=200)
    response_timeout_s: float = num(2.0, "longest wait for ok/error or a status report", lo=0.01)
    write_settings: bool = field(
        default=True, metadata={"doc": "write the calibration and limits ($100..$121) on connect"}
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        # Streaming: GRBL's planner must be able to stop within what it holds, the window
        # less a segment being refilled and a status period of travel, or it slows down.
        v = self.max_speed_m_s
        need = v * v / (2 * self.acceleration_m_s2) + 2 * self.stream_segment_m
        need += v / self.status_rate_hz
        if self.stream_window_m < need:
            raise ConfigError(
                f"injector.stream_window_m = {self.stream_window_m!r}: allowed range "
                f"[{need:.4g}, 0.1] (the stopping distance at injector.max_speed_m_s, "
                f"v^2/2a = {v * v / (2 * self.acceleration_m_s2):.4g} m, two segments and a "
                f"status period; or raise injector.acceleration_m_s2)"
            )
        if self.mode == "two-axis" and self.slave_axis == self.master_axis:
            raise ConfigError(
                f"injector.master_axis = {self.master_axis!r}: must differ from "
                f"injector.slave_axis in two-axis mode"
            )


@dataclass(frozen=True)
class LoadCellCalibration:
    """counts -> newtons from two or more (counts, newtons) points: a least-squares line."""

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = self.points
        if len(pts) < 2 or any(len(p) != 2 for p in pts):
            raise ConfigError(
                f"loadcell.calibration = {list(map(list, pts))!r}: need 2 or more [counts, newtons]"
            )
        counts = [float(p[0]) for p in pts]
        if not all(math.isfinite(c) and math.isfinite(float(p[1])) for c, p in zip(counts, pts)):
            raise ConfigError(f"loadcell.calibration = {pts!r}: values must be finite numbers")
        if max(counts) == min(counts):
            raise ConfigError(
                f"loadcell.calibration = {pts!r}: the counts of the points must differ"
            )

    @property
    def gain_n_per_count(self) -> float:
        return self._fit()[0]

    @property
    def offset_n(self) -> float:
        return self._fit()[1]

    def _fit(self) -> tuple[float, float]:
        c = np.array([p[0] for p in self.points], dtype=float)
        f = np.array([p[1] for p in self.points], dtype=float)
        gain, offset = np.polyfit(c, f, 1)
        return float(gain), float(offset)

    @property
    def max_residual_n(self) -> float:
        """Largest deviation of a calibration point from the line (non-linearity)."""
        gain, offset = self._fit()
        return max(abs(gain * c + offset - f) for c, f in self.points)

    def to_newtons(self, counts: np.ndarray) -> np.ndarray:
        gain, offset = self._fit()
        return np.asarray(counts, dtype=np.float64) * gain + offset

    def to_counts(self, force_n: float) -> float:
        gain, offset = self._fit()
        return (force_n - offset) / gain


@dataclass(frozen=True)
class LoadCellConfig(Section):
    """The load cell behind the air bearing and the DAQ that streams it."""

    SECTION: ClassVar[str] = "loadcell"

    device: str = device_choice("the load cell's DAQ")
    port: str = text("", "serial port of the DAQ board, e.g. /dev/ttyUSB0")
    baud: int = num(230400, "DAQ serial rate (115200 is 95 % full at 1 kHz)", lo=1200, hi=1e7)
    rate_hz: float = num(1000.0, "expected sample rate (checked in the handshake)", lo=1, hi=1e5)
    capacity_n: float = num(4.5, "load cell capacity", lo=0, lo_open=True)
    force_limit_n: float = num(4.0, "feed hold when |force| exceeds this", lo=0, lo_open=True)
    stall_timeout_s: float = num(0.5, "no sample for this long: link lost", lo=0.005, hi=60)
    stall_distance_m: float = num(
        0.005,
        "injection stopped when the injector has moved this far past the newest force sample",
        lo=1e-4,
        hi=0.1,
    )
    calibration: tuple[tuple[float, float], ...] = field(
        default=((0.0, 0.0), (20000.0, 2.0)),
        metadata={"doc": "[ADC counts, newtons] points (two-point or multi-point)"},
    )

    def __post_init__(self) -> None:
        cal = self.calibration
        ok = isinstance(cal, list | tuple) and all(
            isinstance(p, list | tuple)
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
            for p in cal
        )
        if not ok:
            raise ConfigError(
                f"loadcell.calibration = {short_repr(cal)}: must be a list of "
                "[counts, newtons] number pairs"
            )
        try:
            points = tuple(tuple(float(v) for v in p) for p in cal)
        except OverflowError:
            raise ConfigError(
                f"loadcell.calibration = {short_repr(cal)}: values must be finite numbers"
            ) from None
        object.__setattr__(self, "calibration", points)
        super().__post_init__()
        LoadCellCalibration(self.calibration)
        if self.force_limit_n > self.capacity_n:
            raise ConfigError(
                f"loadcell.force_limit_n = {self.force_limit_n!r}: allowed range "
                f"(0, loadcell.capacity_n = {self.capacity_n!r}]"
            )

    @property
    def calibration_model(self) -> LoadCellCalibration:
        return LoadCellCalibration(self.calibration)

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out["calibration"] = [list(p) for p in self.calibration]
        return out


@dataclass(frozen=True)
class CameraConfig(Section):
    """The camera filming the 30 cm of pipe next to the injector."""

    SECTION: ClassVar[str] = "camera"

    device: str = device_choice("the camera")
    source: str = text("0", "OpenCV source: a device index, a URL or a video file")
    enabled: bool = field(default=True, metadata={"doc": "record video"})
    width_px: int = num(640, "requested frame width", lo=16, hi=8192)
    height_px: int = num(480, "requested frame height", lo=16, hi=8192)
    fps: float = num(FRAME_RATE_HZ, "requested frame rate (59.94)", lo=1, hi=1000)
    jpeg_quality: int = num(90, "JPEG quality of recorded frames", lo=10, hi=100)
    view: str = choice("top", "the camera's view of the pipe (paper: top)", ("top", "side"))
    field_start_m: float = num(0.0, "x of the first filmed column", lo=-1, hi=10)
    field_length_m: float = num(0.30, "length of pipe in view", lo=0, lo_open=True, hi=10)
    top_camera: bool = field(
        default=False,
        metadata={
            "doc": "a second camera films the same field from the top (view must then be "
            "side): recorded on /camera/top/image, for the 3-D centreline (analysis.stereo)"
        },
    )
    top_source: str = text("1", "the top camera's OpenCV source (real hardware)")
    optics: str = choice(
        "ideal",
        "how the virtual rig draws its frames: ideal (sim.camera's idealised picture), glass "
        "(sim.optics' physically based picture, tabulated: real time) or glass_rays "
        "(sim.optics ray by ray each frame: exact, far slower than real time)",
        ("ideal", "glass", "glass_rays"),
    )
    optics_effect: str = text(
        "fresnel", "with optics = glass(_rays): the effect of sim.optics.EFFECTS to draw"
    )
    optics_strength: int = num(1, "the effect's strength (1 = weakest)", lo=1, hi=3)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.top_camera and self.view != "side":
            raise ConfigError(
                f"camera.view = {self.view!r}: with camera.top_camera = true the first camera "
                "is the side camera (view = 'side')"
            )
        if self.optics != "ideal":
            from sim.optics import EFFECTS

            if self.optics_effect not in EFFECTS:
                raise ConfigError(
                    f"camera.optics_effect = {self.optics_effect!r}: allowed values "
                    f"{', '.join(EFFECTS)}"
                )
            n = len(EFFECTS[self.optics_effect])
            if self.optics_strength > n:
                raise ConfigError(
                    f"camera.optics_strength = {self.optics_strength!r}: allowed range [1, {n}] "
                    f"for {self.optics_effect}"
                )

    def optics_model(self) -> Any:
        """The `sim.optics.Optics` of optics_effect at optics_strength (None: ideal)."""
        if self.optics == "ideal":
            return None
        from sim.optics import EFFECTS

        return EFFECTS[self.optics_effect][self.optics_strength - 1]


@dataclass(frozen=True)
class ProtocolConfig(Section):
    """The test sequence of the paper's section 3.3."""

    SECTION: ClassVar[str] = "protocol"

    runs: int = num(10, "injections per test", lo=1, hi=1000)
    tare_s: float = num(5.0, "slack-loop tension recorded before each injection", lo=0.05, hi=600)
    withdraw_speed_m_s: float = num(
        0.1, "speed of the withdrawal", lo=0, hi=RIG_MAX_SPEED_M_S, lo_open=True
    )
    settle_s: float = num(0.5, "pause after each withdrawal", lo=0, hi=600)
    lockup_slope_n_per_m: float = num(
        2.0,
        "lock-up: force rising faster than this per injected length (40 mu w for the "
        "paper's rod, sim.events.LOCKUP_SLOPE_FACTOR)",
        lo=0,
        lo_open=True,
    )
    lockup_window_m: float = num(
        LOCKUP_SPAN_M, "lock-up: injected length the rise is taken over", lo=1e-4
    )
    lockup_min_force_n: float = num(0.1, "lock-up: ignored below this force", lo=0)
    output_dir: str = text("recordings", "folder of the test recordings")


@dataclass(frozen=True)
class RigConfig:
    """Everything `lockup rig run` needs."""

    name: str = "rig"
    injector: InjectorConfig = field(default_factory=InjectorConfig)
    loadcell: LoadCellConfig = field(default_factory=LoadCellConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    case: Case = DEFAULT
    source: str = field(default="<defaults>", compare=False)

    SECTIONS: ClassVar[dict[str, type[Section]]] = {
        "injector": InjectorConfig,
        "loadcell": LoadCellConfig,
        "camera": CameraConfig,
        "protocol": ProtocolConfig,
    }

    def __post_init__(self) -> None:
        # every section's fields are type- and range-checked by sim.model.Section
        # (strict pydantic validators built from the annotations: new fields too)
        for section, cls in {**self.SECTIONS, "case": Case}.items():
            if not isinstance(getattr(self, section), cls):
                raise ConfigError(
                    f"{section} = {short_repr(getattr(self, section))}: must be a {cls.__name__}"
                )
        if not isinstance(self.name, str):
            raise ConfigError(f"name = {short_repr(self.name)}: must be a string")
        if self.injection_speed_m_s > self.injector.max_speed_m_s:
            raise ConfigError(
                f"case injection.speed_m_s = {self.injection_speed_m_s!r}: allowed range "
                f"(0, injector.max_speed_m_s = {self.injector.max_speed_m_s!r}]"
            )
        if self.protocol.withdraw_speed_m_s > self.injector.max_speed_m_s:
            raise ConfigError(
                f"protocol.withdraw_speed_m_s = {self.protocol.withdraw_speed_m_s!r}: allowed "
                f"range (0, injector.max_speed_m_s = {self.injector.max_speed_m_s!r}]"
            )

    @property
    def devices(self) -> dict[str, str]:
        """Which device is real, emulated or virtual: {"injector": .., "loadcell": .., "camera": ..}."""
        return {s: getattr(self, s).device for s in ("injector", "loadcell", "camera")}

    @property
    def injection_speed_m_s(self) -> float:
        return self.case.injection.speed_m_s

    @property
    def reach_m(self) -> float:
        """The longest injection allowed: the pipe's length and the spool's, the shorter."""
        return min(self.case.pipe.length_m, self.case.rod.spool_length_m)

    def with_overrides(self, overrides: Mapping[str, Any]) -> RigConfig:
        """A copy with dotted fields replaced: {"protocol.runs": 2, "case.pipe.length_m": 1}."""
        data = self.to_dict()
        for key, value in overrides.items():
            parts = key.split(".")
            node = data
            for p in parts[:-1]:
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ConfigError(f"{key}: {p} is not a table (use section.field)")
            node[parts[-1]] = value
        return RigConfig.from_dict(data, source=self.source)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for s in self.SECTIONS:
            out[s] = getattr(self, s).to_dict()
        out["case"] = self.case.to_dict()
        return out

    def flat(self) -> dict[str, str]:
        """section.field -> str, for a recording's metadata."""
        out = {"name": self.name, "source": self.source}
        for s in self.SECTIONS:
            for k, v in getattr(self, s).to_dict().items():
                out[f"{s}.{k}"] = str(v)
        return out

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], source: str = "<dict>", base: Path | None = None
    ) -> RigConfig:
        allowed = {"name", "case", *cls.SECTIONS}
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: must be a table of sections")
        for key in data:
            if key not in allowed:
                raise ConfigError(
                    f"{source}: {key}: unknown section (allowed: {', '.join(sorted(allowed))})"
                )
        kwargs: dict[str, Any] = {s: c.from_dict(data.get(s, {})) for s, c in cls.SECTIONS.items()}
        case_data = data.get("case", None)
        if isinstance(case_data, str):
            path = Path(case_data)
            if base is not None and not path.is_absolute():
                path = base / path
            case = Case.load(path)
        elif isinstance(case_data, Mapping):
            case = Case.from_dict(case_data)
        elif case_data is None:
            case = DEFAULT
        else:
            raise ConfigError(
                f"{source}: case = {short_repr(case_data)}: a [case] table or a file path"
            )
        return cls(name=data.get("name", "rig"), case=case, source=source, **kwargs)

    @classmethod
    def load(cls, path: str | Path) -> RigConfig:
        p = Path(path)
        try:
            text_ = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{p}: cannot read rig config ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{p}: not a UTF-8 text file (byte {exc.start})") from None
        try:
            data = tomllib.loads(text_)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
        return cls.from_dict(data, source=str(p), base=p.parent)

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())


def field_docs() -> dict[str, str]:
    """`section.field` -> one-line description (for the example config and the README)."""
    return {
        f"{s}.{f.name}": f.metadata.get("doc", "")
        for s, c in RigConfig.SECTIONS.items()
        for f in dataclasses.fields(c)  # type: ignore[arg-type]
    }
