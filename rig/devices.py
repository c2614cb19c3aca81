"""The set of devices a test runs on, and how it is built from the configuration.

`open_devices(config, clock)` opens what rig.toml chooses: the real hardware
it names, or per device (`device = "real" | "emulated" | "virtual"` in the
injector, loadcell and camera sections) the project's emulator with
closed-form physics or driven by the simulator
(`rig.emulators.rig.open_chosen_devices`). The emulated rig
(`open_emulated_devices`) and the virtual rig build the same `RigDevices`
from emulators: the protocol cannot tell.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import serial

from rig.camera import Camera, OpenCvCamera
from rig.clock import Clock
from rig.config import RigConfig
from rig.daq import DaqLoadCell
from rig.errors import DeviceError
from rig.grbl import GrblDriver, GrblInjector
from sim.errors import EXIT_USAGE


@dataclass
class RigDevices:
    """Connected devices: the injectors, the load cell, the camera (optional)."""

    clock: Clock
    injector: GrblInjector
    loadcell: DaqLoadCell
    camera: Camera | None
    source: str = "rig"  # the recording's run.source: "rig" | "emulated" | "virtual-rig"
    closers: list[Callable[[], None]] = field(default_factory=list)
    notice_sources: list[Any] = field(default_factory=list)
    """Objects with `subscribe(fn)` delivering notices (t_ns, kind, text, value, fatal) that
    the protocol records as events, e.g. the live twin's lag (rig.live_twin.Notice)."""
    kinds: dict[str, str] = field(default_factory=dict)  # device -> real | emulated | virtual
    top_camera: Camera | None = None
    """A two-camera rig's second camera, filming from the top (camera.top_camera)."""

    def describe(self) -> dict[str, dict[str, str]]:
        """What `lockup rig check` prints and the recording stores."""
        drv, daq = self.injector.driver, self.loadcell
        cal = daq.calibration
        out = {
            "injector": {
                "port": str(getattr(drv.port, "port", "?")),
                "firmware": f"Grbl {drv.version}",
                "build": " ".join(drv.build_info),
                "mode": self.injector.config.mode,
                "slave_axis": self.injector.config.slave_axis,
                "master_axis": self.injector.config.master_axis,
                "slave_steps_per_mm": f"{self.injector.config.slave_steps_per_mm:g}",
                "master_steps_per_mm": f"{self.injector.config.master_steps_per_mm:g}",
            },
            "loadcell": {
                "port": str(getattr(daq.port, "port", "?")),
                "firmware": daq.info.firmware if daq.info else "?",
                "build": daq.info.build if daq.info else "?",
                "device_id": daq.info.device_id if daq.info else "?",
                "protocol": str(daq.info.protocol) if daq.info else "?",
                "rate_hz": f"{daq.info.rate_hz:g}" if daq.info else "?",
                "gain_n_per_count": f"{cal.gain_n_per_count:.6g}",
                "offset_n": f"{cal.offset_n:.6g}",
                "calibration_max_residual_n": f"{cal.max_residual_n:.3g}",
            },
        }
        if self.camera is not None:
            out["camera"] = self.camera.describe()
        if self.top_camera is not None:
            out["camera_top"] = self.top_camera.describe()
        return out

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.loadcell.close()
        with contextlib.suppress(Exception):
            self.injector.driver.close()
        for cam in (self.camera, self.top_camera):
            if cam is not None:
                with contextlib.suppress(Exception):
                    cam.close()
        for close in reversed(self.closers):
            with contextlib.suppress(Exception):
                close()


def open_serial(port: str, baud: int, what: str, key: str) -> serial.SerialBase:
    if not port:
        raise DeviceError(  # a missing config value: a usage error, exit 2
            f"{key} is not set: name the {what}'s serial port in rig.toml", exit_code=EXIT_USAGE
        )
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=0.02)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise DeviceError(f"{key} = {port!r}: cannot open the {what} ({exc})") from None


def connect(
    config: RigConfig,
    clock: Clock,
    injector_port: serial.SerialBase,
    loadcell_port: serial.SerialBase,
    camera: Camera | None,
    source: str,
    top_camera: Camera | None = None,
) -> RigDevices:
    """Drivers on already-open transports: handshakes, GRBL settings, cameras open."""
    driver = GrblDriver(injector_port, clock, response_timeout_s=config.injector.response_timeout_s)
    lc = config.loadcell
    daq = DaqLoadCell(
        loadcell_port,
        clock,
        lc.calibration_model,
        rate_hz=lc.rate_hz,
        stall_timeout_s=lc.stall_timeout_s,
    )
    devices = RigDevices(clock, GrblInjector(driver, config.injector), daq, camera, source)
    devices.top_camera = top_camera
    try:
        driver.connect()
        if config.injector.write_settings:
            devices.injector.configure()
        daq.handshake()
        if camera is not None:
            camera.open()
        if top_camera is not None:
            top_camera.open()
    except BaseException:
        devices.close()
        raise
    return devices


def open_camera(config: RigConfig, clock: Clock, *, top: bool = False) -> Camera:
    """The real camera named by camera.source, or with top=True the top camera named by
    camera.top_source (opened by `connect`)."""
    cam = config.camera
    return OpenCvCamera(
        cam.top_source if top else cam.source,
        clock,
        width_px=cam.width_px,
        height_px=cam.height_px,
        fps=cam.fps,
    )


def open_devices(config: RigConfig, clock: Clock) -> RigDevices:
    """The devices rig.toml chooses: each of injector, loadcell and camera real, emulated or
    virtual (`device` in its section; all real by default)."""
    if any(k != "real" for k in config.devices.values()):
        from rig.emulators.rig import open_chosen_devices

        return open_chosen_devices(config, clock)
    inj = open_serial(config.injector.port, config.injector.baud, "GRBL board", "injector.port")
    try:
        daq = open_serial(
            config.loadcell.port, config.loadcell.baud, "load cell DAQ", "loadcell.port"
        )
    except DeviceError:
        inj.close()
        raise
    camera = open_camera(config, clock) if config.camera.enabled else None
    top = open_camera(config, clock, top=True) if camera and config.camera.top_camera else None
    return connect(config, clock, inj, daq, camera, "rig", top)


DeviceFactory = Callable[[RigConfig, Clock], RigDevices]
"""What builds the devices for a test (real, emulated, virtual): the CLI's seam."""
