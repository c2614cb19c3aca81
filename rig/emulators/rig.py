"""The whole rig emulated, or any mix of real, emulated and virtual devices.

`open_emulated_devices(config, clock, physics)` returns an `EmulatedRig` whose
`devices` the protocol runs on exactly as on hardware; the emulators stay
reachable for fault injection and for checking what the drivers sent. The
injected length that feeds the physics is the GRBL emulator's master axis.

`open_chosen_devices(config, clock)` builds what rig.toml's `device` fields
(or `--devices`) choose per device: real hardware, the emulator with
closed-form physics, or the emulator driven by the simulator (virtual). With
a real injector and an emulated sensor, the sensor's physics reads the
injected length from the injector's own status reports (extrapolated from the
last two to the sample's time), since nothing else knows where the rod is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rig.clock import Clock
from rig.config import RigConfig
from rig.devices import RigDevices, connect
from rig.emulators.camera import EmulatedCamera
from rig.emulators.daq import DaqEmulator
from rig.emulators.grbl import GrblEmulator
from rig.emulators.physics import TheoryPhysics
from rig.emulators.pty import PtyPort


@dataclass
class EmulatedRig:
    devices: RigDevices
    grbl: GrblEmulator
    daq: DaqEmulator
    camera: EmulatedCamera | None
    top_camera: EmulatedCamera | None = None

    def close(self) -> None:
        self.devices.close()
        self.grbl.close()
        self.daq.close()


def _daq_emulator(
    config: RigConfig,
    clock: Clock,
    physics: Any,
    length_source: Callable[[int], float],
    **kw: Any,
) -> tuple[DaqEmulator, PtyPort]:
    cal = config.loadcell.calibration_model
    dport = PtyPort()
    daq = DaqEmulator(
        dport,
        clock,
        physics,
        length_source,
        rate_hz=config.loadcell.rate_hz,
        counts_per_n=1.0 / cal.gain_n_per_count,
        zero_counts=round(cal.to_counts(0.0)),
        **kw,
    )
    return daq, dport


def _camera_emulator(
    config: RigConfig,
    clock: Clock,
    physics: Any,
    length_source: Callable[[int], float],
    size_px: tuple[int, int] | None,
    trigger: EmulatedCamera | None = None,
) -> EmulatedCamera:
    w, h = size_px or (config.camera.width_px, config.camera.height_px)
    return EmulatedCamera(
        clock,
        physics if hasattr(physics, "frame") else None,
        length_source,
        fps=config.camera.fps,
        width_px=w,
        height_px=h,
        trigger=trigger,
    )


def _top_physics(physics: Any) -> Any:
    """The top camera's picture: the physics' top view where it has one (the live twin),
    else the emulator's synthetic empty pipe."""
    top = getattr(physics, "top_physics", None)
    return top() if top is not None else None


def open_emulated_devices(
    config: RigConfig,
    clock: Clock,
    physics: Any = None,
    *,
    slack_tension_n: float = 0.15,
    noise_n: float = 0.003,
    resolution_n: float = 0.0,
    source: str = "emulated",
    camera_size_px: tuple[int, int] | None = None,
    seed: int = 0,
) -> EmulatedRig:
    """Emulators for every device in `config`, connected through the real drivers.

    `physics` has `force_n(t_ns, injected_length_m)` and optionally
    `frame(t_ns, injected_length_m)`; default: the closed-form `TheoryPhysics`.
    The DAQ emulator adds `slack_tension_n` and Gaussian noise `noise_n` to the
    force and rounds it to `resolution_n` (0: the ADC's own resolution only).
    """
    physics = physics if physics is not None else TheoryPhysics(config.case)
    master = config.injector.master_axis
    gport = PtyPort()
    grbl = GrblEmulator(gport, clock)
    daq, dport = _daq_emulator(
        config,
        clock,
        physics,
        grbl.length_source(master),
        slack_tension_n=slack_tension_n,
        noise_n=noise_n,
        resolution_n=resolution_n,
        seed=seed,
    )
    camera = top = None
    if config.camera.enabled:
        camera = _camera_emulator(
            config, clock, physics, grbl.length_source(master), camera_size_px
        )
        if config.camera.top_camera:  # on the side camera's trigger
            top = _camera_emulator(
                config, clock, _top_physics(physics), grbl.length_source(master),
                camera_size_px, trigger=camera,
            )  # fmt: skip
    try:
        devices = connect(
            config,
            clock,
            gport.open_host(config.injector.baud),
            dport.open_host(config.loadcell.baud),
            camera,
            source,
            top,
        )
    except BaseException:
        grbl.close()
        daq.close()
        raise
    return EmulatedRig(devices, grbl, daq, camera, top)


class ReportedLength:
    """Injected length at time t from a real injector's status reports (the last two,
    extrapolated at most `horizon_ns` beyond the newer): the emulated sensors' input."""

    def __init__(self, horizon_ns: int = 100_000_000) -> None:
        self.devices: RigDevices | None = None
        self.horizon_ns = horizon_ns
        self._last: tuple[Any, Any] = (None, None)

    def __call__(self, t_ns: int) -> float:
        if self.devices is None:
            return 0.0
        inj = self.devices.injector
        st = inj.driver.status
        if st is None:
            return 0.0
        prev, last = self._last
        if st is not last:
            self._last = prev, last = last, st
        length = inj.injected_length_m(st)
        if prev is None or st.t_ns <= prev.t_ns or not st.state.startswith(("Run", "Jog")):
            return length
        rate = (length - inj.injected_length_m(prev)) / (st.t_ns - prev.t_ns)
        return length + rate * min(max(t_ns - st.t_ns, 0), self.horizon_ns)


def open_chosen_devices(
    config: RigConfig,
    clock: Clock,
    *,
    camera_size_px: tuple[int, int] | None = None,
    progress: bool = True,
    seed: int = 0,
) -> RigDevices:
    """Each device as `config.devices` chooses: real, emulated or virtual."""
    from rig.devices import open_camera, open_serial

    kinds = config.devices
    if not config.camera.enabled:
        kinds["camera"] = "real"  # no camera at all: nothing to emulate
    closers: list[Callable[[], None]] = []
    physics: Any = None
    if "virtual" in (kinds["loadcell"], kinds["camera"]):
        from rig.virtual import LOADCELL_RESOLUTION_N, SimulationPhysics, camera_for, simulate_for

        result = simulate_for(config, progress=progress)
        cam_model = camera_for(config) if kinds["camera"] == "virtual" else None
        physics = SimulationPhysics(result, cam_model, seed=seed, progress=progress)
    theory = TheoryPhysics(config.case)

    def physics_for(kind: str) -> Any:
        return physics if kind == "virtual" else theory

    reported = ReportedLength()
    grbl: GrblEmulator | None = None
    try:
        if kinds["injector"] == "real":
            inj = config.injector
            injector_port = open_serial(inj.port, inj.baud, "GRBL board", "injector.port")
            length: Callable[[int], float] = reported
        else:
            gport = PtyPort()
            grbl = GrblEmulator(gport, clock)
            closers.append(grbl.close)
            injector_port = gport.open_host(config.injector.baud)
            length = grbl.length_source(config.injector.master_axis)
        if kinds["loadcell"] == "real":
            lc = config.loadcell
            loadcell_port = open_serial(lc.port, lc.baud, "load cell DAQ", "loadcell.port")
        else:
            virtual = kinds["loadcell"] == "virtual"
            daq, dport = _daq_emulator(
                config,
                clock,
                physics_for(kinds["loadcell"]),
                length,
                slack_tension_n=0.15,
                noise_n=0.003,
                resolution_n=LOADCELL_RESOLUTION_N if virtual else 0.0,
                seed=seed,
            )
            closers.append(daq.close)
            loadcell_port = dport.open_host(config.loadcell.baud)
        camera: Any = None
        top: Any = None
        if config.camera.enabled:
            if kinds["camera"] == "real":
                camera = open_camera(config, clock)
                if config.camera.top_camera:
                    top = open_camera(config, clock, top=True)
            else:
                camera = _camera_emulator(
                    config, clock, physics_for(kinds["camera"]), length, camera_size_px
                )
                if config.camera.top_camera:  # (the playback draws no top view)
                    top = _camera_emulator(
                        config, clock, None, length, camera_size_px, trigger=camera
                    )
    except BaseException:
        for close in closers:
            close()
        raise
    if all(k == "real" for k in kinds.values()):
        source = "rig"
    elif kinds["loadcell"] == "virtual" and kinds["injector"] != "real":
        source = "virtual-rig"
    else:
        source = "emulated"
    try:
        devices = connect(config, clock, injector_port, loadcell_port, camera, source, top)
    except BaseException:
        for close in closers:
            close()
        raise
    devices.closers += closers
    devices.kinds = dict(kinds)
    reported.devices = devices
    return devices
