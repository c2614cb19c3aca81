"""`lockup rig ...`: run a test on the rig, or check its devices.

    lockup rig run --config rig.toml          the test protocol (paper section 3.3)
    lockup rig check --config rig.toml        list devices, firmware, calibration; self-test

`--emulated` runs either against the emulated devices (GRBL and DAQ emulators
on ptys, the closed-form force of Eqs. 6-9) instead of hardware; `--virtual`
against the same emulators driven by the simulator (rig/virtual.py). Each
device can also choose on its own, in rig.toml (`device = "real"` in
[injector], [loadcell], [camera]) or on the command line:

    lockup rig run --devices injector=real,loadcell=emulated,camera=emulated

(the real GRBL board with an emulated load cell and camera). Uniform choices
are built by a factory chosen by name (`DEVICE_FACTORIES`), mixed ones by
`rig.emulators.rig.open_chosen_devices`.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from rig.clock import Clock
from rig.config import RigConfig
from rig.devices import DeviceFactory, RigDevices
from rig.errors import DeviceError


def _emulated(config: RigConfig, clock: Clock) -> RigDevices:
    from rig.emulators.rig import open_emulated_devices

    emu = open_emulated_devices(config, clock, camera_size_px=(320, 64))
    emu.devices.closers += [emu.grbl.close, emu.daq.close]
    return emu.devices


def _real(config: RigConfig, clock: Clock) -> RigDevices:
    from rig.devices import open_devices

    return open_devices(config, clock)


def _virtual(config: RigConfig, clock: Clock) -> RigDevices:
    from rig.virtual import open_virtual_devices

    return open_virtual_devices(config, clock)


def _mixed(config: RigConfig, clock: Clock) -> RigDevices:
    from rig.emulators.rig import open_chosen_devices

    return open_chosen_devices(config, clock, camera_size_px=(320, 64))


DEVICE_FACTORIES: dict[str, DeviceFactory] = {
    "rig": _real,
    "emulated": _emulated,
    "virtual": _virtual,
    "mixed": _mixed,
}
DEVICES = ("injector", "loadcell", "camera")


def parse_devices(text: str) -> dict[str, str]:
    """`--devices`: one kind for all (rig/real, emulated, virtual) or
    `injector=real,loadcell=emulated,camera=virtual` (devices not named keep rig.toml's)."""
    from rig.config import DEVICE_KINDS
    from sim.errors import ConfigError

    kinds = {"rig": "real", **{k: k for k in DEVICE_KINDS}}
    if text in kinds:
        return dict.fromkeys(DEVICES, kinds[text])
    out: dict[str, str] = {}
    for part in text.split(","):
        name, eq, kind = part.strip().partition("=")
        if not eq or name not in DEVICES or kind not in DEVICE_KINDS:
            raise ConfigError(
                f"--devices {text!r}: give rig, emulated or virtual, or DEVICE=KIND pairs "
                f"separated by commas (DEVICE: {', '.join(DEVICES)}; KIND: "
                f"{', '.join(DEVICE_KINDS)})"
            )
        out[name] = kind
    return out


def _factory(config: RigConfig) -> DeviceFactory:
    kinds = config.devices
    if not config.camera.enabled:
        kinds.pop("camera")
    values = set(kinds.values())
    if values == {"real"}:
        return DEVICE_FACTORIES["rig"]
    if values == {"emulated"}:
        return DEVICE_FACTORIES["emulated"]
    simulated = kinds["loadcell"] == "virtual" and kinds.get("camera", "virtual") == "virtual"
    if kinds["injector"] != "real" and simulated:
        return DEVICE_FACTORIES["virtual"]
    return DEVICE_FACTORIES["mixed"]


def register(subparsers: Any) -> None:
    """Add `lockup rig {run,check}` (`lockup demo` is the composition's, `twin.cli`)."""
    p = subparsers.add_parser(
        "rig",
        help="run a test on the rig, or check its devices",
        description="Drive the injectors, acquire force (1 kHz) and video (59.94 fps), "
        "and run the paper's test protocol safely.",
    )
    sub = p.add_subparsers(dest="rig_command", metavar="ACTION", required=True)
    for name, help_ in (
        ("run", "run a test: operator steps, then N runs of tare, inject, withdraw"),
        ("check", "list the devices, their firmware and calibration; a short self-test"),
    ):
        q = sub.add_parser(name, help=help_, description=help_)
        q.add_argument("--config", metavar="FILE", help="rig.toml (default: built-in defaults)")
        q.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="SECTION.FIELD=VALUE",
            help="override a field, e.g. --set protocol.runs=3 or --set case.pipe.length_m=2",
        )
        q.add_argument(
            "--devices",
            default=None,
            metavar="KIND|DEVICE=KIND,..",
            help="rig (all real), emulated or virtual; or per device, e.g. "
            "injector=real,loadcell=emulated,camera=emulated (default: rig.toml's choice, "
            "all real unless it says otherwise)",
        )
        q.add_argument(
            "--emulated", action="store_const", const="emulated", dest="devices",
            help="same as --devices emulated (force from the closed form)",
        )  # fmt: skip
        q.add_argument(
            "--virtual", action="store_const", const="virtual", dest="devices",
            help="same as --devices virtual: the emulated devices driven by the simulator",
        )  # fmt: skip
        q.add_argument(
            "--speedup",
            type=float,
            default=1.0,
            help="run the clock this much faster than real time (emulated devices only)",
        )
        if name == "run":
            q.add_argument(
                "--output", metavar="PATH", help="the recording (default: in output_dir)"
            )
            q.add_argument("--runs", type=int, help="injections in this test (protocol.runs)")
            q.add_argument("--yes", action="store_true", help="assume the manual steps are done")
            q.set_defaults(handler=run)
        else:
            q.add_argument("--self-test-s", type=float, default=1.0, help="length of the self-test")
            q.set_defaults(handler=check)


def _config(args: argparse.Namespace) -> RigConfig:
    from sim.commands import parse_set_options

    config = RigConfig.load(args.config) if args.config else RigConfig()
    overrides = parse_set_options(args.set)
    if getattr(args, "runs", None) is not None:
        overrides["protocol.runs"] = args.runs
    if args.devices is not None:
        overrides |= {f"{d}.device": k for d, k in parse_devices(args.devices).items()}
    return config.with_overrides(overrides) if overrides else config


def _clock(args: argparse.Namespace, config: RigConfig) -> Clock:
    from sim.errors import ConfigError

    real = [d for d, k in config.devices.items() if k == "real"]
    if not config.camera.enabled and "camera" in real:
        real.remove("camera")
    if args.speedup != 1.0 and real:
        raise ConfigError(
            f"--speedup {args.speedup:g}: real hardware runs at 1 ({', '.join(real)} real; "
            f"use --emulated or --virtual)"
        )
    return Clock(speedup=args.speedup)


def run(args: argparse.Namespace) -> int:
    from rig.protocol import ConsoleOperator, run_test

    config = _config(args)
    clock = _clock(args, config)
    devices = _factory(config)(config, clock)
    try:
        result = run_test(config, devices, ConsoleOperator(assume_yes=args.yes), args.output)
    finally:
        devices.close()
    print(f"recording: {result.path}")
    for o in result.runs:
        print(
            f"  run {o.run}: {o.stop_reason} at {o.injected_length_m:.3f} m, "
            f"tare {o.tare_n:.3f} N, max force {o.max_force_n:.3f} N"
        )
    s = result.sync
    print(
        "  sync: force stamps within {} ms (p99 arrival lag {} ms), injector stamps +-{} ms "
        "(p99), {} frames, {} dropped; DAQ: {} dropped, {} CRC errors".format(
            s.get("latency_p50_ms", "?"),
            s.get("latency_p99_ms", "?"),
            s.get("injector_stamp_uncertainty_p99_ms", "?"),
            s.get("camera_frames", "0"),
            s.get("camera_dropped", "0"),
            s.get("daq_dropped", "?"),
            s.get("daq_crc_errors", "?"),
        )
    )
    return 0


def check(args: argparse.Namespace) -> int:
    """Devices found, firmware and calibration, then a self-test of each stream."""
    import numpy as np
    import serial.tools.list_ports

    from rig.camera import FrameDropDetector

    config = _config(args)
    clock = _clock(args, config)
    if "real" in (config.injector.device, config.loadcell.device):
        ports = list(serial.tools.list_ports.comports())
        print("serial ports found:" if ports else "serial ports found: none")
        for p in ports:
            print(f"  {p.device}: {p.description}")
    devices = _factory(config)(config, clock)
    try:
        for name, info in devices.describe().items():
            print(f"{name}:")
            for k, v in info.items():
                print(f"  {k:<28s} {v}")
        print("self-test:")
        st = devices.injector.status()
        print(f"  injector    state {st.state}, MPos {st.mpos_mm}, round trip "
              f"{st.round_trip_ns * 1e-6:.2f} ms")  # fmt: skip
        if st.state.startswith(("Alarm", "Hold", "Door")):
            raise DeviceError(
                f"injector controller in state {st.state}: it will not move "
                f"(home with $H, or unlock with $X once the rig is safe)"
            )
        batches: list[Any] = []
        devices.loadcell.start(batches.append)
        drops = FrameDropDetector(config.camera.fps)
        n_frames = 0
        t_end = time.monotonic() + clock.real_s(args.self_test_s)
        if devices.camera is not None:
            while time.monotonic() < t_end:
                frame = devices.camera.read()
                if frame is None:
                    break
                n_frames += 1
                drops.add(frame.device_t_ns if frame.device_t_ns is not None else frame.t_ns)
        else:
            time.sleep(max(0.0, t_end - time.monotonic()))
        devices.loadcell.stop()
        if devices.loadcell.error is not None:
            raise devices.loadcell.error
        stats = devices.loadcell.stats()
        n = int(stats["frames"])
        force = np.concatenate([b.force_n for b in batches]) if batches else np.zeros(0)
        rate = n / args.self_test_s
        print(
            f"  load cell   {n} samples in {args.self_test_s:g} s ({rate:.0f} Hz), "
            f"{stats['dropped']} dropped, {stats['crc_errors']} CRC errors, "
            f"force {force.mean() if len(force) else float('nan'):.4f} N "
            f"+- {force.std() if len(force) else float('nan'):.4f} N"
        )
        if devices.camera is not None:
            print(
                f"  camera      {n_frames} frames ({n_frames / args.self_test_s:.2f} fps), "
                f"{drops.dropped} dropped"
            )
    finally:
        devices.close()
    return 0
