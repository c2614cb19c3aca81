"""The virtual rig: the emulated devices with the simulator as their physics.

The rig software runs unchanged (same drivers, protocol, safety, recording); only
the devices differ. By default the physics is the live twin (`rig.live_twin`): the
engine runs during the test, stepped with the injector's actual motion.

The playback (`live=False`, the virtual rig before the live twin) is described
here. Before the test the simulator injects the case's rod at the
speed the rig will command (`simulate_for`). During the test the emulators read
the injected length from the GRBL emulator's motion model (commanded speed and
acceleration ramp on the shared clock) and ask `SimulationPhysics` for

- the injection force P(l) of that run (the DAQ emulator then adds the slack-loop
  tension, the sensor's noise and its 0.01 N resolution, and sends counts), and
- the camera's picture of the rod at l, rendered with the shared camera model
  (`sim.camera`) from the snapshot taken at that injected length.

What the simulation does not cover is modelled simply and said so: beyond the
simulated length (the run ended at lock-up) the jammed rod is compressed
elastically (P grows by EA / l per metre); during withdrawal the rod slides back
in tension against friction, P = -mu w l (Eq. 6 with the sign of the motion),
and the camera shows the shape it had at that length on the way in.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from rig.clock import Clock
from rig.config import RigConfig
from rig.devices import RigDevices
from rig.emulators.rig import EmulatedRig
from rig.live_twin import EmulatorMotion, LiveTwin, ReportedMotion
from sim.camera import CameraModel, render_frame
from sim.engine import SimResult, simulate
from sim.model import Case
from sim.recording.simulated import visible_nodes

LOADCELL_RESOLUTION_N = 0.01
"""The paper's load cell resolves 0.01 N (section 3.1)."""


def rig_case(config: RigConfig) -> Case:
    """The case the virtual rig simulates: the rig's case, injected to its reach."""
    case = config.case
    return case.with_overrides({"injection.target_length_m": config.reach_m})


def simulate_for(config: RigConfig, *, progress: bool = False) -> SimResult:
    """The simulation behind a virtual test: the rig's case at the commanded speed,
    to lock-up or the reach of pipe and spool."""
    return simulate(rig_case(config), progress=progress)


def camera_for(config: RigConfig, *, top: bool = False) -> CameraModel:
    """The shared camera model placed as the rig's camera is configured (top=True: the
    two-camera rig's top camera, same field and sensor, looking down)."""
    cam = config.camera
    return CameraModel.for_case(
        config.case,
        view="top" if top else cam.view,
        width_px=cam.width_px,
        height_px=cam.height_px,
        field_start_m=cam.field_start_m,
        field_length_m=cam.field_length_m,
    )


class SimulationPhysics:
    """A simulation run as the emulators' physics: `force_n(t, l)` and `frame(t, l)`."""

    def __init__(
        self,
        result: SimResult,
        camera: CameraModel | None = None,
        *,
        seed: int = 0,
        progress: bool = False,
    ) -> None:
        case = result.case
        # P against injected length: l(t) grows monotonically, so P(l) is a function.
        self._l = np.maximum.accumulate(np.asarray(result.injected_length_m, dtype=np.float64))
        self._p = np.asarray(result.force_n, dtype=np.float64)
        self._l_end = float(self._l[-1])
        self._p_end = float(self._p[-1])
        rod = case.rod
        self._locked_n_per_m = rod.youngs_modulus_pa * rod.area_m2 / max(self._l_end, 1e-3)
        self._mu_w = case.friction.mu * rod.weight_per_length
        self._last_l = 0.0
        self._withdrawing = False
        self.camera = camera
        self._snap_l = np.asarray(result.snapshot_length_m, dtype=np.float64)
        self._frames: list[np.ndarray] = []
        self._empty: np.ndarray | None = None
        if camera is not None:
            self._prerender(result, camera, seed, progress)

    def _prerender(self, result: SimResult, cam: CameraModel, seed: int, progress: bool) -> None:
        """Render every snapshot once, before the test: the camera then keeps any pace."""
        rng = np.random.default_rng(seed)
        d = result.case.rod.diameter_m
        self._empty = render_frame(cam, None, d, rng)
        bar = tqdm(result.centreline_m, desc="rendering frames", unit="frame", disable=not progress,
                   leave=False)  # fmt: skip
        for nodes in bar:
            visible = visible_nodes(nodes)
            self._frames.append(
                self._empty if visible is None else render_frame(cam, visible, d, rng)
            )

    # -- ForcePhysics ------------------------------------------------------------
    def force_n(self, t_ns: int, injected_length_m: float) -> float:
        length = max(0.0, float(injected_length_m))
        if abs(length - self._last_l) > 1e-6:  # moving: which way (a pause keeps the last)
            self._withdrawing = length < self._last_l
            self._last_l = length
        if self._withdrawing:  # sliding back in tension against friction
            return -self._mu_w * length
        if length <= self._l[0]:
            return self._mu_w * length  # Eq. 6 over the first centimetre (before the run's start)
        if length <= self._l_end:
            return float(np.interp(length, self._l, self._p))
        return self._p_end + self._locked_n_per_m * (length - self._l_end)

    # -- FramePhysics ------------------------------------------------------------
    def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        if self.camera is None or not self._frames:
            return None
        if injected_length_m <= 0:
            return self._empty
        i = int(np.searchsorted(self._snap_l, injected_length_m, side="right")) - 1
        return self._frames[min(max(i, 0), len(self._frames) - 1)]


def open_virtual_devices(
    config: RigConfig,
    clock: Clock,
    *,
    result: SimResult | None = None,
    progress: bool = True,
    seed: int = 0,
    live: bool = True,
    max_real_time_factor: float | None = None,
) -> RigDevices:
    """The devices of `config`, emulated, with the simulator as their physics.

    live (default): the live twin (`rig.live_twin`), the engine stepped during the
    test with the GRBL emulator's motion; its notices (lag, engine failure) reach the
    protocol through `RigDevices.notice_sources`. live=False: the playback of one
    simulation at the commanded speed (`result`, or simulated now), as before the
    live twin. `max_real_time_factor` throttles the live engine (tests).
    """

    if live:
        emu, _ = open_live_rig(config, clock, seed=seed, max_real_time_factor=max_real_time_factor)
        return emu.devices
    return open_playback_rig(config, clock, result=result, progress=progress, seed=seed).devices


def open_playback_rig(
    config: RigConfig,
    clock: Clock,
    *,
    result: SimResult | None = None,
    progress: bool = False,
    seed: int = 0,
) -> EmulatedRig:
    """The virtual rig playing back one simulation at the commanded speed (`result`, or
    simulated now), with the emulators exposed (tests); `devices.close()` closes all."""
    from rig.emulators.rig import open_emulated_devices

    camera = camera_for(config) if config.camera.enabled else None
    if result is None:
        result = simulate_for(config, progress=progress)
    physics = SimulationPhysics(result, camera, seed=seed, progress=progress)
    emu = open_emulated_devices(
        config, clock, physics, source="virtual-rig", resolution_n=LOADCELL_RESOLUTION_N, seed=seed
    )
    emu.devices.closers += [emu.grbl.close, emu.daq.close]
    return emu


def open_live_rig(
    config: RigConfig,
    clock: Clock,
    *,
    seed: int = 0,
    max_real_time_factor: float | None = None,
    motion: str = "emulator",
) -> tuple[EmulatedRig, LiveTwin]:
    """The virtual rig on the live twin, with the emulators and the twin exposed (tests,
    benchmarks); `devices.close()` closes all of it.

    motion: "emulator" (the GRBL emulator's motion model) or "reported" (the machine
    positions in the status reports the rig's driver receives, as with genuine GRBL
    firmware as the controller: a composition with a real controller starts the twin
    with `ReportedMotion(devices.injector.driver, master_axis)` the same way)."""
    from rig.emulators.rig import open_emulated_devices

    cam = config.camera
    camera = camera_for(config) if cam.enabled else None
    top = camera_for(config, top=True) if cam.enabled and cam.top_camera else None
    twin = LiveTwin(
        rig_case(config),
        clock,
        camera,
        seed=seed,
        max_real_time_factor=max_real_time_factor,
        top_camera=top,
        optics=cam.optics,
        optics_model=cam.optics_model(),
    )
    emu = open_emulated_devices(
        config, clock, twin, source="virtual-rig", resolution_n=LOADCELL_RESOLUTION_N, seed=seed
    )
    emu.devices.closers += [emu.grbl.close, emu.daq.close]
    axis = config.injector.master_axis
    try:
        if motion == "emulator":
            twin.start(EmulatorMotion(emu.grbl, axis, clock))
        elif motion == "reported":
            twin.start(ReportedMotion(emu.devices.injector.driver, axis))
        else:
            raise ValueError(f"motion = {motion!r}: allowed values emulator, reported")
    except BaseException:
        emu.devices.close()
        raise
    emu.devices.closers.append(twin.close)
    emu.devices.notice_sources.append(twin)
    return emu, twin
