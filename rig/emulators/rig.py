"""The whole rig emulated: GRBL and DAQ emulators on ptys, the emulated camera, real drivers.

`open_emulated_devices(config, clock, physics)` returns an `EmulatedRig` whose
`devices` the protocol runs on exactly as on hardware; the emulators stay
reachable for fault injection and for checking what the drivers sent. The
injected length that feeds the physics is the GRBL emulator's master axis.
"""

from __future__ import annotations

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

    def close(self) -> None:
        self.devices.close()
        self.grbl.close()
        self.daq.close()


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
    gport, dport = PtyPort(), PtyPort()
    grbl = GrblEmulator(gport, clock)
    cal = config.loadcell.calibration_model
    daq = DaqEmulator(
        dport,
        clock,
        physics,
        grbl.length_source(master),
        rate_hz=config.loadcell.rate_hz,
        counts_per_n=1.0 / cal.gain_n_per_count,
        zero_counts=round(cal.to_counts(0.0)),
        slack_tension_n=slack_tension_n,
        noise_n=noise_n,
        resolution_n=resolution_n,
        seed=seed,
    )
    camera = None
    if config.camera.enabled:
        w, h = camera_size_px or (config.camera.width_px, config.camera.height_px)
        camera = EmulatedCamera(
            clock,
            physics if hasattr(physics, "frame") else None,
            grbl.length_source(master),
            fps=config.camera.fps,
            width_px=w,
            height_px=h,
        )
    try:
        devices = connect(
            config,
            clock,
            gport.open_host(config.injector.baud),
            dport.open_host(config.loadcell.baud),
            camera,
            source,
        )
    except BaseException:
        grbl.close()
        daq.close()
        raise
    return EmulatedRig(devices, grbl, daq, camera)
