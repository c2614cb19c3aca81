"""The live twin: the simulator stepped alongside the test, with the injector's actual motion.

The virtual rig's physics is a simulation that runs while the test runs. On the rig's
clock, in chunks of `GRID_NS` (1 ms), the engine is advanced to the rig's time with
the injected length that the injector controller actually produced over that chunk:

* `EmulatorMotion`: the GRBL emulator's motion model (speed, acceleration ramps, feed
  hold, resume, feed override, safety stops, the withdrawal), exact at any time;
* `ReportedMotion`: the machine positions an injector controller reports (genuine
  GRBL firmware), interpolated between reports. The engine then waits for the report
  after each chunk, so force and frames arrive about one poll interval late.

What the devices get from the engine (`LiveTwin` is the emulators' physics):

* the load cell's sample at t is the injection force averaged over the millisecond
  before t (the engine's 1 kHz output bins, interpolated to the sample time);
* the camera's frame at t is rendered with the shared camera model from the rod's
  centreline at t (interpolated between the chunk ends around t).

Real-time honesty: a device asking for time t waits until the engine has reached t;
nothing is ever extrapolated or held over. If the engine falls behind the clock by
more than `LAG_LIMIT_S` while a device waits (speed-up too high, machine loaded), the
twin sends a "twin_lag" notice with the lag (the protocol records it as an event
and shows it) and again when the lag doubles, and a note when it has caught up. A
failed engine (blow-up) is a fatal notice: the protocol stops the test with it.

The engine lives behind one adapter, the one place that touches sim.engine:
`InjectionAdapter`, on the stepping API (`sim.engine.Injection`, rod-rod contact
through lock-up); its kernel releases the GIL, so the engine thread steps while the
rig's threads (acquisition, emulators, camera, recording) run.
"""

from __future__ import annotations

import array
import collections
import contextlib
import functools
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from rig.clock import Clock
from sim.camera import CameraModel, Lighting, rod_coverage, static_scene
from sim.errors import SimulationError
from sim.model import Case
from sim.recording.simulated import visible_nodes

GRID_NS = 1_000_000
"""Engine chunk: the injected length is taken from the controller's motion about every
1 ms of rig time (a whole number of time steps) and varies linearly in between."""

LAG_LIMIT_S = 0.05
"""A device waiting for an engine more than this far (rig s) behind the clock is
reported: 1 cm of injection at 0.2 m/s, 3 camera frames."""

SNAPSHOT_KEEP_S = 2.0
"""Rod states kept for the camera (rig seconds back from the engine's time); a camera
further behind gets no picture of the rod, and the twin says so."""

REST_LENGTH_M = 1e-4
"""Injected length below which the rod counts as fully withdrawn."""


# -- the engine -------------------------------------------------------------------------
class InjectionAdapter:
    """The engine, stepped to a time with a given injected length (everything the twin
    asks of sim.engine, in one place), on the stepping API of the engine with rod-rod
    contact (`sim.engine.Injection`: named kernel arguments, `Stepper.set_speed` re-bases
    the injected length at each speed change, self-contact through lock-up). Each
    `advance` sets the speed of its chunk so that the injected length is continuous and
    exact at the chunk's end; driven at constant speed from rest it reproduces
    `sim.engine.simulate` (same parameters, time step and seeded imperfection). The twin uses
    the Injection's set-up (parameters, time step, self-contact lists) and steps its
    `Stepper` itself, chunk by chunk: `Injection.advance` would also keep snapshots at
    59.94 Hz for the whole test, which the twin does not need."""

    def __init__(self, case: Case, *, seed: int | None = None) -> None:
        from sim.engine import Injection
        from sim.engine import kernels as K
        from sim.engine.run import START_ELEMENTS

        self._K = K
        if seed is not None and seed != case.numerics.seed:
            case = case.with_overrides({"numerics.seed": seed})
        self.case = case
        self.seed = case.numerics.seed
        self.injection = Injection(case, max_time_s=60.0)
        self.stepper = st = self.injection.stepper
        st.set_speed(0.0)
        self.el = case.numerics.element_length_m
        self.dt = float(st.dt)
        self.n = int(self.injection.n)
        self.start_elements = START_ELEMENTS
        self.l_start_m = float(self.injection.l_start)
        self.force_rate_hz = case.numerics.force_rate_hz
        self.z_inj = float(self.injection.z_inj)
        self._bins_read = 0
        self._self_contact_m: float | None = None

    @property
    def t_s(self) -> float:
        return float(self.stepper.t_s)

    @property
    def length_m(self) -> float:
        return float(self.stepper.length)

    def chunk_end_s(self, period_s: float) -> float:
        steps = max(1, int(round(period_s / self.dt)))
        return (self.stepper.it + steps) * self.dt

    def advance(self, t_s: float, length_m: float) -> None:
        K, st = self._K, self.stepper
        it0, it1 = st.it, int(round(t_s / self.dt))
        if it1 <= it0:
            return
        length_m = max(float(length_m), self.l_start_m)
        st.set_speed((length_m - st.length) / ((it1 - it0) * self.dt))
        while True:
            status = st.advance(it1)  # the kernel releases the GIL (nogil=True)
            if status != K.OUTPUT_FULL:
                break
            self._grow_output()
        if status in (K.NON_FINITE, K.STRAIN):
            from sim.engine.run import _blow_up

            raise _blow_up(self.case, st, status, st.length)
        if status == K.SELF_LIST_FULL:
            raise SimulationError(
                f"self-contact list full at injected length {st.length:.3f} m: use longer "
                "elements (numerics.element_length_m)"
            )

    def _grow_output(self) -> None:
        out = self.stepper.out
        grown = [np.concatenate([a, np.zeros(len(a))]) for a in out]
        self.stepper.out = type(out)(*grown)

    def new_force_bins(self) -> np.ndarray:
        k1 = int(self.stepper.n_samples)
        bins = self.stepper.out.force[self._bins_read : k1].copy()
        self._bins_read = k1
        return bins

    @property
    def bins_read(self) -> int:
        return self._bins_read

    def centreline(self) -> np.ndarray:
        st = self.stepper
        x = st.state.x.copy()
        i0 = int(st.i0) if st.it > 0 else self.n - self.start_elements
        idx = np.arange(i0)
        x[0, :i0] = st.length - (self.n - idx) * self.el
        x[1, :i0] = 0.0
        x[2, :i0] = self.z_inj
        return x

    def tip_x_m(self) -> float:
        return float(self.stepper.state.x[0, -1])

    def first_self_contact_m(self) -> float | None:
        cnt = self.stepper.counters
        if self._self_contact_m is None and int(cnt.self_it[0]) >= 0:
            self._self_contact_m = float(cnt.self_length[0])
        return self._self_contact_m


def make_engine(case: Case, *, seed: int | None = None) -> InjectionAdapter:
    """The engine for the twin (a fresh rod at rest, seed `seed` or the case's)."""
    return InjectionAdapter(case, seed=seed)


# -- where the injected length comes from ----------------------------------------------
class Motion(Protocol):
    def known_until_ns(self) -> int:
        """Rig time up to which the motion is known."""
        ...

    def length_m(self, t_ns: int) -> float:
        """Injected length at rig time t (<= known_until_ns())."""
        ...


class EmulatorMotion:
    """The GRBL emulator's motion model: the master axis at any past rig time."""

    def __init__(self, grbl: Any, axis: str, clock: Clock) -> None:
        self.grbl, self.axis, self.clock = grbl, axis, clock

    def known_until_ns(self) -> int:
        return self.clock.now_ns()

    def length_m(self, t_ns: int) -> float:
        return float(self.grbl.axis_mm(self.axis, t_ns)) * 1e-3


class ReportedMotion:
    """Machine positions reported by the injector controller (genuine firmware), as the
    rig's driver received them (`driver.status`, stamped mid round trip); linear between
    reports. `poll()` collects new reports; the motion is known up to the latest one."""

    def __init__(self, driver: Any, axis: str) -> None:
        self.driver, self.axis = driver, axis
        self._t: array.array[int] = array.array("q")
        self._l: array.array[float] = array.array("d")
        self._lock = threading.Lock()

    def poll(self) -> None:
        st = self.driver.status
        if st is None:
            return
        with self._lock:
            if self._t and st.t_ns <= self._t[-1]:
                return
            self._t.append(int(st.t_ns))
            self._l.append(st.axis_mm(self.axis) * 1e-3)

    def known_until_ns(self) -> int:
        self.poll()
        with self._lock:
            return self._t[-1] if self._t else -(1 << 62)

    def length_m(self, t_ns: int) -> float:
        with self._lock:
            n = len(self._t)
            if n == 0:
                return 0.0
            i = int(np.searchsorted(np.frombuffer(self._t, dtype=np.int64), t_ns))
            if i <= 0:
                return self._l[0]
            if i >= n:
                return self._l[-1]
            t0, t1 = self._t[i - 1], self._t[i]
            w = (t_ns - t0) / (t1 - t0)
            return self._l[i - 1] + w * (self._l[i] - self._l[i - 1])


# -- the twin's physics, stepped on a grid ----------------------------------------------
@dataclass(frozen=True)
class Notice:
    """What the twin tells the rig: "twin_lag" (value: lag, rig s) or "note"."""

    t_ns: int
    kind: str
    text: str
    value: float = math.nan
    fatal: bool = False


class TwinCore:
    """The engine on the rig's time grid: a fresh rod each time an injection starts
    from the fully withdrawn position, force bins and rod states stamped in rig time.
    Shared by the live twin (threaded) and `offline_run` (the reference)."""

    def __init__(
        self,
        case: Case,
        t0_ns: int,
        *,
        keep_snapshots_s: float = SNAPSHOT_KEEP_S,
        lock: Any = None,
    ) -> None:
        self.case = case
        # guards what readers see (bins, states, t_ns); only the stepping thread writes
        self.lock: Any = lock if lock is not None else threading.Lock()
        self.t0_ns = int(t0_ns)
        self.t_ns = self.t0_ns  # engine time, rig ns
        self.rods = 0  # fresh rods started (injections from rest)
        self.engine = make_engine(case)
        self._base_ns = self.t0_ns  # rig time of the current rod's engine t = 0
        self.bin_end_ns = array.array("q")
        self.bin_p = array.array("d")
        self.snapshots: collections.deque[tuple[int, np.ndarray]] = collections.deque(
            maxlen=max(2, int(keep_snapshots_s * 1e9 / GRID_NS))
        )
        self.snapshots.append((self.t_ns, self.engine.centreline()))
        self.last_rig_length_m = 0.0

    def _fresh_rod(self, at_ns: int) -> None:
        """Start a new rod at rest at the injector (seed + number of rods before)."""
        with self.lock:
            self._collect()
        self.rods += 1
        self.engine = make_engine(self.case, seed=self.case.numerics.seed + self.rods - 1)
        self._base_ns = at_ns

    def next_t_ns(self) -> int:
        """Rig time at the end of the next chunk."""
        return self._base_ns + round(self.engine.chunk_end_s(GRID_NS * 1e-9) * 1e9)

    def step(self, length_at: Callable[[int], float]) -> None:
        """Advance one chunk, to `next_t_ns()`, reaching the injected length
        `length_at(next_t_ns())`. An injection from the fully withdrawn position
        starts a fresh rod (the rig's step (iii): the rod re-threaded straight)."""
        t1 = self.next_t_ns()
        rig_length_m = length_at(t1)
        eng = self.engine
        at_rest = eng.length_m <= eng.l_start_m + 1e-12
        withdrawn = self.last_rig_length_m <= eng.l_start_m
        if at_rest and withdrawn and rig_length_m > eng.l_start_m:
            self._fresh_rod(self.t_ns)
            eng = self.engine
            t1 = self.next_t_ns()
            rig_length_m = length_at(t1)
        eng.advance((t1 - self._base_ns) * 1e-9, rig_length_m)
        self.last_rig_length_m = rig_length_m
        x = eng.centreline()
        with self.lock:
            self._collect()
            self.snapshots.append((t1, x))
            self.t_ns = t1

    def _collect(self) -> None:
        eng = self.engine
        k0 = eng.bins_read
        bins = eng.new_force_bins()
        if len(bins):
            period = 1e9 / eng.force_rate_hz
            ends = self._base_ns + ((np.arange(len(bins)) + k0 + 1) * period).astype(np.int64)
            self.bin_end_ns.extend(ends.tolist())
            self.bin_p.extend(bins.tolist())

    # -- what the devices read (callers make sure the engine is past t) -----------------
    def force_at(self, t_ns: int) -> float:
        """Mean injection force over the bin ending at t (interpolated), N."""
        ends = np.frombuffer(self.bin_end_ns, dtype=np.int64)
        if len(ends) == 0:
            return 0.0
        i = int(np.searchsorted(ends, t_ns))
        if i <= 0:
            return float(self.bin_p[0])
        if i >= len(ends):
            return float(self.bin_p[-1])
        t0, t1 = int(ends[i - 1]), int(ends[i])
        w = (t_ns - t0) / (t1 - t0) if t1 > t0 else 1.0
        return float(self.bin_p[i - 1] + w * (self.bin_p[i] - self.bin_p[i - 1]))

    def centreline_at(self, t_ns: int) -> np.ndarray | None:
        """The rod's centreline at rig time t, linear between chunk ends; None if t is
        older than the states kept."""
        snaps = self.snapshots
        if not snaps or t_ns < snaps[0][0]:
            return None
        # the newest first: the camera asks for recent times
        for k in range(len(snaps) - 1, -1, -1):
            ta, xa = snaps[k]
            if ta <= t_ns:
                if k + 1 >= len(snaps):
                    return xa.copy()
                tb, xb = snaps[k + 1]
                w = (t_ns - ta) / (tb - ta)
                return xa + w * (xb - xa)
        return None


@dataclass
class OfflineRun:
    """The reference: the twin's physics for a given motion, computed without threads."""

    t_ns: np.ndarray  # force bin ends
    force_n: np.ndarray
    snapshot_t_ns: np.ndarray
    centreline_m: np.ndarray  # (k, 3, n+1)
    core: TwinCore

    def force_at(self, t_ns: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t_ns, dtype=np.float64), self.t_ns, self.force_n)


def offline_run(
    case: Case,
    length_m: Callable[[int], float],
    t0_ns: int,
    t1_ns: int,
    *,
    snapshot_every_ns: int = 0,
    snapshot_at_ns: Sequence[int] = (),
) -> OfflineRun:
    """The twin's physics driven by `length_m(t_ns)` from t0 to t1 on the same grid as
    the live twin (the same motion gives the same force, step for step); rod states
    every `snapshot_every_ns` and at the times `snapshot_at_ns` (as the camera gets them)."""
    core = TwinCore(case, t0_ns, keep_snapshots_s=3 * GRID_NS * 1e-9)
    wanted = list(snapshot_at_ns)
    if snapshot_every_ns:
        wanted += range(t0_ns, t1_ns, snapshot_every_ns)
    wanted.sort()
    snap_t: list[int] = []
    snaps: list[np.ndarray] = []
    k = 0
    while core.next_t_ns() <= t1_ns:
        core.step(length_m)
        while k < len(wanted) and wanted[k] <= core.t_ns:
            x = core.centreline_at(wanted[k])
            if x is not None:
                snap_t.append(wanted[k])
                snaps.append(x)
            k += 1
    return OfflineRun(
        np.frombuffer(core.bin_end_ns, dtype=np.int64).copy(),
        np.frombuffer(core.bin_p, dtype=np.float64).copy(),
        np.array(snap_t, dtype=np.int64),
        np.stack(snaps) if snaps else np.zeros((0, 3, core.engine.n + 1)),
        core,
    )


# -- the camera's renderer --------------------------------------------------------------
class FrameRenderer:
    """`sim.camera.render_frame`'s picture of a centreline, made cheaper for 120 frames
    per real second: the blurred empty pipe is computed once and only the rows the rod
    covers (plus the blur's reach) are re-blurred, which gives the same pixels; the
    sensor noise comes from a pre-drawn field read at a random offset per frame
    (drawing 330 k Gaussian numbers per frame cost half the rendering)."""

    BLUR_PX = 1.0  # render_frame's default
    NOISE_DN = 2.0  # render_frame's default
    MARGIN_ROWS = 10  # > twice the reach of OpenCV's kernel for sigma 1 (4 px)

    def __init__(self, camera: CameraModel, rod_diameter_m: float, seed: int = 0) -> None:
        import cv2

        self._cv2 = cv2
        self.camera = camera
        self.d = rod_diameter_m
        self.lighting = Lighting()
        self.rng = np.random.default_rng(seed)
        self._scene = static_scene(camera, self.lighting)
        self._empty = self._blur(self._scene)
        size = camera.width_px * camera.height_px
        self._noise = (self.rng.standard_normal(2 * size, dtype=np.float32) * self.NOISE_DN).astype(
            np.float32
        )

    def _blur(self, image: np.ndarray) -> np.ndarray:
        return self._cv2.GaussianBlur(
            image, (0, 0), sigmaX=self.BLUR_PX, borderType=self._cv2.BORDER_REFLECT
        )

    def clean(self, centreline_m: np.ndarray | None) -> np.ndarray:
        """The noise-free picture (float32 grey levels)."""
        nodes = None if centreline_m is None else visible_nodes(centreline_m)
        if nodes is None:
            return self._empty
        cover = rod_coverage(self.camera, nodes, self.d)
        rows = np.flatnonzero(cover.any(axis=1))
        if rows.size == 0:
            return self._empty
        h, m = cover.shape[0], self.MARGIN_ROWS
        r0, r1 = max(int(rows[0]) - m, 0), min(int(rows[-1]) + m + 1, h)
        crop = self._scene[r0:r1] * (1.0 - self.lighting.rod_opacity * cover[r0:r1]).astype(
            np.float32
        )
        blurred = self._blur(crop)
        i0 = r0 if r0 == 0 else r0 + m // 2  # rows near a cut edge are taken from the
        i1 = r1 if r1 == h else r1 - m // 2  # empty pipe, which the rod does not reach
        out = self._empty.copy()
        out[i0:i1] = blurred[i0 - r0 : i1 - r0]
        return out

    def render(self, centreline_m: np.ndarray | None) -> np.ndarray:
        """A camera frame (uint8), with sensor noise."""
        clean = self.clean(centreline_m)
        off = int(self.rng.integers(0, len(self._noise) - clean.size))
        out = clean + self._noise[off : off + clean.size].reshape(clean.shape)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)


class GlassFrameRenderer:
    """`sim.optics`' physically based picture for the live twin: tabulated
    (`sim.optics_table.GlassRenderer`, a few ms a frame) or, with `rays=True`, traced ray
    by ray each frame (`sim.optics.render`: exact, 0.2-0.5 s a 1280x256 frame)."""

    def __init__(
        self,
        camera: CameraModel,
        rod_diameter_m: float,
        optics: Any,
        seed: int = 0,
        *,
        rays: bool = False,
    ) -> None:
        self.camera = camera
        self.d = rod_diameter_m
        self.optics = optics
        self.rays = rays
        self.rng = np.random.default_rng(seed)
        if rays:
            from sim import optics as O

            self._scene = O.make_scene(camera, optics)
            self._render_rays = O.render
        else:
            self._table = glass_renderer(camera, optics, rod_diameter_m)

    def render(self, centreline_m: np.ndarray | None) -> np.ndarray:
        """A camera frame (uint8) of the rod's centreline (None: the empty pipe)."""
        nodes = None if centreline_m is None else visible_nodes(centreline_m)
        if self.rays:
            return self._render_rays(self._scene, nodes, self.d, self.rng)
        return self._table.render(nodes, self.rng)


@functools.lru_cache(maxsize=4)
def glass_renderer(camera: CameraModel, optics: Any, rod_diameter_m: float) -> Any:
    """The tabulated renderer of one camera and optics (built once per process: 1-7 s)."""
    from sim.optics_table import GlassRenderer

    return GlassRenderer(camera, optics, rod_diameter_m)


def frame_renderer(
    camera: CameraModel,
    rod_diameter_m: float,
    seed: int = 0,
    *,
    optics: str = "ideal",
    optics_model: Any = None,
) -> FrameRenderer | GlassFrameRenderer:
    """The renderer of `camera.optics`: "ideal" (`FrameRenderer`), "glass" (tabulated
    `sim.optics`) or "glass_rays" (`sim.optics` ray by ray)."""
    if optics == "ideal":
        return FrameRenderer(camera, rod_diameter_m, seed)
    if optics_model is None:
        from sim.optics import BASE

        optics_model = BASE
    if optics in ("glass", "glass_rays"):
        return GlassFrameRenderer(
            camera, rod_diameter_m, optics_model, seed, rays=optics == "glass_rays"
        )
    raise ValueError(f"optics = {optics!r}: allowed values ideal, glass, glass_rays")


def wall_contact(centreline_m: np.ndarray, case: Case) -> np.ndarray:
    """Per node: the rod's axis within 2 % of dr of the wall (touching it)."""
    return np.hypot(centreline_m[1], centreline_m[2]) >= 0.98 * case.dr_m


# -- the live twin ----------------------------------------------------------------------
class LiveTwin:
    """The engine running beside the test: the emulators' `ForcePhysics` and `FramePhysics`.

    `start(motion)` starts the engine thread at the clock's current time; the devices
    call `force_n(t, l)` and `frame(t, l)` (l is ignored: the twin has its own motion
    source), which wait until the engine has reached t. `subscribe(fn)` delivers the
    twin's notices (past ones first). `max_real_time_factor` throttles the engine
    (engine seconds per real second), for the lag test.
    """

    def __init__(
        self,
        case: Case,
        clock: Clock,
        camera: CameraModel | None = None,
        *,
        seed: int = 0,
        max_real_time_factor: float | None = None,
        wait_timeout_s: float = 30.0,
        top_camera: CameraModel | None = None,
        optics: str = "ideal",
        optics_model: Any = None,
    ) -> None:
        self.case = case
        self.clock = clock
        self.camera = camera
        self.top_camera = top_camera
        d = case.rod.diameter_m
        kw = {"optics": optics, "optics_model": optics_model}
        self.renderer = frame_renderer(camera, d, seed, **kw) if camera else None
        self.top_renderer = frame_renderer(top_camera, d, seed + 1, **kw) if top_camera else None
        self._shape_subscribers: list[Callable[[int, np.ndarray, np.ndarray, float], None]] = []
        self.max_rtf = max_real_time_factor
        self.wait_timeout_s = wait_timeout_s
        self.core: TwinCore | None = None
        self.motion: Motion | None = None
        self.error: Exception | None = None
        self.notices: list[Notice] = []
        self._subscribers: list[Callable[[Notice], None]] = []
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frames_missed = 0
        self._force_served_ns = -(1 << 62)  # the latest load-cell sample served
        self._last_read_real = -math.inf  # when a device last asked (time.monotonic)
        self._worst_lag_s = 0.0  # since the last check
        self._reported_lag_s = 0.0  # the lag last reported (0: not lagging)
        self.max_lag_s = 0.0
        self.engine_wall_s = 0.0  # real seconds spent stepping
        # (real s, rig now ns, engine ns, engine_wall_s) every 50 ms of rig time
        self.progress: list[tuple[float, int, int, float]] = []
        self._contact_rod = -1  # the rod whose self-contact was reported

    @property
    def frames_missed(self) -> int:
        """Frames that showed no rod because the camera fell too far behind the engine."""
        return self._frames_missed

    # -- lifecycle ---------------------------------------------------------------------
    def start(self, motion: Motion) -> None:
        """Load the compiled engine and renderer (seconds when cold), then run the engine
        thread from the clock's current time."""
        warm = make_engine(self.case)
        warm.advance(warm.chunk_end_s(GRID_NS * 1e-9), warm.l_start_m)
        for renderer in (self.renderer, self.top_renderer):
            if renderer is not None:
                renderer.render(warm.centreline())
        self.motion = motion
        self.core = TwinCore(self.case, self.clock.now_ns(), lock=self._cond)
        self._thread = threading.Thread(target=self._loop, name="live-twin", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(2.0)

    def subscribe(self, fn: Callable[[Notice], None]) -> None:
        with self._cond:
            past = list(self.notices)
            self._subscribers.append(fn)
        for n in past:
            fn(n)

    def subscribe_shapes(self, fn: Callable[[int, np.ndarray, np.ndarray, float], None]) -> None:
        """`fn(t_ns, centreline, wall contact, injected length)` for the rod each camera
        frame shows, at the frame's exposure time (the recording's /rod/shape)."""
        with self._cond:
            self._shape_subscribers.append(fn)

    def _notify(self, notice: Notice) -> None:
        with self._cond:
            self.notices.append(notice)
            subs = list(self._subscribers)
        for fn in subs:  # a subscriber's failure must not stop the engine
            with contextlib.suppress(Exception):
                fn(notice)

    # -- the engine thread -------------------------------------------------------------
    def _loop(self) -> None:
        assert self.core is not None and self.motion is not None
        core, motion = self.core, self.motion
        next_check = core.t_ns
        wall0 = time.perf_counter()
        sim0 = core.t_ns
        try:
            while not self._stop.is_set():
                horizon = min(self.clock.now_ns(), motion.known_until_ns())
                steps = 0
                while core.next_t_ns() <= horizon and steps < 50:
                    t_w = time.perf_counter()
                    core.step(motion.length_m)  # publishes under self._cond
                    self.engine_wall_s += time.perf_counter() - t_w
                    steps += 1
                    if self.max_rtf is not None:
                        ahead = (core.t_ns - sim0) * 1e-9 / self.max_rtf - (
                            time.perf_counter() - wall0
                        )
                        if ahead > 0:
                            time.sleep(ahead)
                if steps:
                    with self._cond:
                        self._cond.notify_all()
                now = self.clock.now_ns()
                if now >= next_check:
                    self._check_lag(now, core)
                    self._check_self_contact(core)
                    next_check = now + 50 * GRID_NS
                if steps == 0:
                    # nothing to do until the next grid point (or the next report)
                    wait = (core.next_t_ns() - self.clock.now_ns()) * 1e-9
                    time.sleep(min(max(self.clock.real_s(wait), 2e-4), 0.005))
        except Exception as exc:  # a blow-up: tell the rig, release the waiting devices
            self.error = exc
            text = str(exc) if isinstance(exc, SimulationError) else f"{type(exc).__name__}: {exc}"
            self._notify(
                Notice(self.clock.now_ns(), "note", f"live twin stopped: {text}", fatal=True)
            )
            with self._cond:
                self._cond.notify_all()

    def _check_self_contact(self, core: TwinCore) -> None:
        """Say once per rod when it first touches itself (the paper's simulated lock-up;
        the engine's rod-rod contact holds it from there on)."""
        if self._contact_rod == core.rods:
            return
        eng = core.engine  # (the stepping thread: no lock needed)
        length = eng.first_self_contact_m()
        if length is not None:
            self._contact_rod = core.rods
            text = f"live twin: the rod touches itself at l = {length:.3f} m (the paper's "
            text += "simulated lock-up)"
            self._notify(Notice(self.clock.now_ns(), "note", text, length))

    def _check_lag(self, now: int, core: TwinCore) -> None:
        """Report the lag while devices are reading (the engine's distance behind the
        clock, or the lateness of a device's answer, the larger)."""
        with self._cond:
            reading = time.monotonic() - self._last_read_real < 0.5
            backlog = (now - core.t_ns) * 1e-9 - GRID_NS * 1e-9 if reading else 0.0
            lag = max(self._worst_lag_s, backlog)
            self._worst_lag_s = 0.0
        self.max_lag_s = max(self.max_lag_s, lag)
        self.progress.append((time.monotonic(), now, core.t_ns, self.engine_wall_s))
        if lag > LAG_LIMIT_S and lag >= 2 * self._reported_lag_s:
            self._reported_lag_s = lag
            self._notify(
                Notice(
                    now,
                    "twin_lag",
                    f"live twin {lag * 1e3:.0f} ms behind the clock (speed-up "
                    f"{self.clock.speedup:g}): force and frames arrive that late",
                    lag,
                )
            )
        elif lag < 0.5 * LAG_LIMIT_S and self._reported_lag_s > 0:
            self._reported_lag_s = 0.0
            self._notify(Notice(now, "note", "live twin caught up with the clock", lag))

    def _wait_for(self, t_ns: int) -> TwinCore:
        """Block until the engine has reached rig time t; returns the core (locked by caller)."""
        core = self.core
        if core is None:
            raise SimulationError("live twin not started")
        if core.t_ns >= t_ns:
            return core
        deadline = time.monotonic() + self.wait_timeout_s
        while core.t_ns < t_ns:
            if self.error is not None:
                raise SimulationError(f"live twin stopped: {self.error}")
            if self._stop.is_set():
                raise SimulationError("live twin closed")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SimulationError(
                    f"live twin {self.wait_timeout_s:g} s (real) behind: engine at "
                    f"{(core.t_ns - core.t0_ns) * 1e-9:.3f} s"
                )
            self._cond.wait(min(remaining, 0.05))
        self._last_read_real = time.monotonic()
        late = (self.clock.now_ns() - t_ns) * 1e-9
        self._worst_lag_s = max(self._worst_lag_s, late)
        return core

    def wait_caught_up(self, t_ns: int, timeout_s: float) -> bool:
        """Block until the engine has reached rig time t and the load cell has been
        served its samples up to there (True), or `timeout_s` real seconds have passed
        or the engine stopped (False)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.core is not None and (
                self.core.t_ns < t_ns
                or (  # a streaming load cell not yet served up to t
                    self._force_served_ns < t_ns - GRID_NS
                    and time.monotonic() - self._last_read_real < 0.5
                )
            ):
                if self.error is not None or self._stop.is_set():
                    return False
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(remaining, 0.05))
        return True

    # -- ForcePhysics / FramePhysics ---------------------------------------------------------
    def ready_until_ns(self) -> int:
        """Rig time up to which force and frames can be had without waiting."""
        self._last_read_real = time.monotonic()
        core = self.core
        return core.t_ns if core is not None else -(1 << 62)

    def force_n(self, t_ns: int, injected_length_m: float) -> float:
        with self._cond:
            p = self._wait_for(t_ns).force_at(t_ns)
            self._force_served_ns = max(self._force_served_ns, t_ns)
            return p

    def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        """The camera's picture at t (and the rod's shape to the shape subscribers)."""
        return self._frame(t_ns, self.renderer, shapes=True)

    def frame_top(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        """The top camera's picture at t (a two-camera rig)."""
        return self._frame(t_ns, self.top_renderer, shapes=False)

    def top_physics(self) -> TopView:
        """The top camera's `FramePhysics`."""
        return TopView(self)

    def _frame(self, t_ns: int, renderer: Any, *, shapes: bool) -> np.ndarray | None:
        if renderer is None:
            return None
        with self._cond:
            core = self._wait_for(t_ns)
            x = core.centreline_at(t_ns)
            missed = x is None and core.rods > 0
        if missed:  # the camera is more than SNAPSHOT_KEEP_S behind the engine
            if not self._frames_missed:
                self._notify(
                    Notice(
                        self.clock.now_ns(),
                        "note",
                        f"live twin: the camera fell more than {SNAPSHOT_KEEP_S:g} s behind; "
                        "its frames show no rod until it catches up",
                    )
                )
            self._frames_missed += 1
            return None
        if shapes and x is not None and self._shape_subscribers and self.motion is not None:
            length = float(self.motion.length_m(t_ns))
            for fn in list(self._shape_subscribers):
                with contextlib.suppress(Exception):
                    fn(t_ns, x, wall_contact(x, self.case), length)
        return renderer.render(x)


@dataclass(frozen=True)
class TopView:
    """The live twin's top camera as a `FramePhysics` (for the top camera's emulator)."""

    twin: LiveTwin

    def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None:
        return self.twin.frame_top(t_ns, injected_length_m)
