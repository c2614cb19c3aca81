"""The injector against genuine GRBL 1.1h (grbl-sim, real time), with the project's emulator
measured the same way in the same run as the reference; and the rig's stamp errors under load.

- feed-hold latency: `GrblInjector.hold()` to the first report in a Hold state (p50/p99);
- travel after kill -9 of a host streaming an injection at 0.2 m/s (the 20 mm window), and of
  a host that sent the move as one G1 (what the rig did before streaming);
- streaming speed ripple: the firmware's own feed (FS) during the cruise against F;
- stamp errors under load (a busy thread in the host): injector status stamps against the
  emulator's record of when it built each report; frame stamps (device clock mapped) and
  grab stamps against the emulated camera's exposure times.

Usage: python benchmarks/bench_grbl_genuine.py [--repeats N]   (needs gcc, make, patch)
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import serial

from rig.camera import CameraThread
from rig.clock import Clock
from rig.config import InjectorConfig
from rig.emulators.camera import EmulatedCamera
from rig.emulators.genuine import GenuineGrbl, build_grbl_sim
from rig.emulators.grbl import GrblEmulator
from rig.emulators.pty import PtyPort
from rig.grbl import GrblDriver, GrblInjector

SPEED = 0.2
ROOT = Path(__file__).resolve().parents[1]
_Y = re.compile(r"<(\w+(?::\d)?)\|MPos:[-\d.]+,([-\d.]+),[-\d.]+\|FS:(\d+)")


def _injector(device_path: str, clock: Clock) -> GrblInjector:
    drv = GrblDriver(serial.Serial(device_path, 115200, timeout=0.02), clock)
    drv.connect()
    inj = GrblInjector(drv, InjectorConfig())
    inj.configure()
    return inj


def _pct(x: list[float] | np.ndarray) -> str:
    a = np.asarray(x, dtype=float)
    return f"p50 {np.percentile(a, 50):6.2f}  p99 {np.percentile(a, 99):6.2f}  max {a.max():6.2f}"


def feed_hold_latency(device_path: str, repeats: int) -> list[float]:
    """ms from hold() to the first Hold report, polling as fast as the link answers."""
    clock = Clock()
    inj = _injector(device_path, clock)
    out = []
    try:
        for _ in range(repeats):
            stream = inj.stream_move(0.2, SPEED)
            while inj.status().axis_mm("Y") - inj.origin_mm < 30:
                pass
            t0 = time.monotonic()
            inj.hold()
            while not inj.driver.query_status().state.startswith("Hold"):
                pass
            out.append((time.monotonic() - t0) * 1e3)
            inj.stop()
            stream.join(5)
            inj.move(-(inj.status().axis_mm("Y") - inj.origin_mm) * 1e-3, SPEED)
            while inj.status().state != "Idle":
                pass
    finally:
        inj.driver.close()
    return out


HOST = """
import sys, time, serial
from rig.clock import Clock
from rig.config import InjectorConfig
from rig.grbl import GrblDriver, GrblInjector
drv = GrblDriver(serial.Serial(sys.argv[1], 115200, timeout=0.02), Clock())
drv.connect()
inj = GrblInjector(drv, InjectorConfig())
inj.configure()
if sys.argv[2] == "stream":
    inj.stream_move(0.6, 0.2)
    while True:
        drv.query_status(); time.sleep(0.01)
else:
    inj.move(0.6, 0.2)
    while True:
        drv.query_status(); time.sleep(0.01)
"""


def kill_travel(sim: GenuineGrbl, mode: str) -> tuple[float, float]:
    """(mm run on after kill -9 at ~100 mm, FS ripple while streaming in % of F)."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    n0 = len(sim.lines)
    sim.host_writes = True
    host = subprocess.Popen([sys.executable, "-c", HOST, sim.device_path, mode], env=env)
    try:
        y0 = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            reps = [m for _, ln in sim.lines[-20:] if (m := _Y.match(ln))]
            if reps:
                y = float(reps[-1].group(2))
                y0 = y if y0 is None else y0
                if reps[-1].group(1) == "Run" and y - y0 > 100:
                    break
            time.sleep(0.001)
        host.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        host.wait(10)
    finally:
        if host.poll() is None:
            host.kill()
    sim.host_writes = False
    before = [(t, m) for t, ln in sim.lines[n0:] if t <= t_kill and (m := _Y.match(ln))]
    t_last, m_last = before[-1]
    y_kill = float(m_last.group(2)) + SPEED * 1e3 * (t_kill - t_last)
    feeds = [float(m.group(3)) for _, m in before if m.group(1) == "Run"]
    ys = [float(m.group(2)) for _, m in before if m.group(1) == "Run"]
    f_cmd = SPEED * 60e3 * 2**0.5
    cruise = [f for f, y in zip(feeds, ys) if y - ys[0] > 20]
    ripple = max(abs(f - f_cmd) for f in cruise) / f_cmd * 100 if cruise else float("nan")
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        st = sim.query()
        if st is not None and st.startswith("<Idle|"):
            y_end = float(_Y.match(st).group(2))  # type: ignore[union-attr]
            break
    else:
        raise RuntimeError("the firmware did not come to rest")
    # back to the start for the next repeat
    sim.inject(b"\x18")
    time.sleep(0.7)
    sim.inject(b"$X\nG90 G1 X0 Y0 F12000\n")
    while not (st := sim.query() or "").startswith("<Idle|MPos:0.000,0.000"):
        time.sleep(0.05)
    return y_end - y_kill, ripple


def injector_stamps_under_load(seconds: float) -> np.ndarray:
    clock = Clock()
    port = PtyPort()
    emu = GrblEmulator(port, clock)
    inj = _injector(port.device_path, clock)
    stop = threading.Event()
    threading.Thread(target=_busy, args=(stop,), daemon=True).start()
    n0, stamps = len(emu.report_ns), []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        stamps.append(inj.driver.query_status().t_ns)
        time.sleep(0.005)
    stop.set()
    truth = np.array(emu.report_ns[n0:])
    s = np.array(stamps)
    i = np.clip(np.searchsorted(truth, s), 1, len(truth) - 1)
    err = np.minimum(np.abs(s - truth[i - 1]), np.abs(s - truth[i])) * 1e-6
    inj.driver.close()
    emu.close()
    return err


def frame_stamps_under_load(n: int) -> tuple[np.ndarray, np.ndarray]:
    clock = Clock()
    cam = EmulatedCamera(clock, clock_offset_ns=-3 * 10**12, drift_ppm=150)
    cam.open()
    frames: list = []
    done = threading.Event()

    def on_frame(frame, jpeg):  # type: ignore[no-untyped-def]
        frames.append(frame)
        if len(frames) >= n:
            done.set()

    stop = threading.Event()
    threading.Thread(target=_busy, args=(stop,), daemon=True).start()
    th = CameraThread(cam, cam.fps, on_frame, jpeg_quality=50)
    th.start()
    done.wait(n / cam.fps * 3 + 10)
    stop.set()
    cam.close()
    th.stop()
    t = np.array([f.t_ns for f in frames])
    truth = np.array([cam.true_t_ns(f.device_t_ns) for f in frames])
    lag = np.array(th.grab_lag_ns)
    settled = slice(90, None)
    return np.abs(t - truth)[settled] * 1e-6, (lag + t - truth)[settled] * 1e-6


def _busy(stop: threading.Event) -> None:
    x = np.zeros(20_000)
    while not stop.is_set():
        x = np.sin(x) + 1.0
        sum(range(3000))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=20)
    args = p.parse_args()
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "lockup-grbl-sim"
    exe = build_grbl_sim(cache)
    print(f"machine load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        sim = GenuineGrbl(exe, Path(tmp) / "grbl")
        try:
            genuine = feed_hold_latency(sim.device_path, args.repeats)
            pty = PtyPort()
            emu = GrblEmulator(pty, Clock())
            emulated = feed_hold_latency(pty.device_path, args.repeats)
            emu.close()
            print(f"feed-hold latency, ms     genuine GRBL: {_pct(genuine)}")
            print(f"                          emulator:     {_pct(emulated)}  "
                  f"(ratio of p50 {np.median(genuine) / np.median(emulated):.1f}x)")  # fmt: skip
            runs = [kill_travel(sim, "stream") for _ in range(max(3, args.repeats // 4))]
            travel = [r[0] for r in runs]
            print(f"travel after kill -9, mm  streamed:     {_pct(travel)}  (window 20 mm)")
            one = kill_travel(sim, "one-g1")[0]
            print(f"                          one G1:       {one:6.1f} (the whole move ran out)")
            ripples = [r[1] for r in runs]
            print(f"streaming feed ripple, %  of F:         {_pct(ripples)}  (runs: "
                  + " ".join(f"{x:.1f}" for x in ripples) + ")")  # fmt: skip
        finally:
            sim.close()
    err = injector_stamps_under_load(5.0)
    print(f"injector stamp error, ms  emulator, busy host: {_pct(err)}")
    mapped, grab = frame_stamps_under_load(400)
    print(f"frame stamp error, ms     device clock mapped: {_pct(mapped)}")
    print(f"                          grab stamps:         {_pct(grab)}  "
          f"(ratio of p99 {np.percentile(grab, 99) / np.percentile(mapped, 99):.0f}x)")  # fmt: skip


if __name__ == "__main__":
    main()
