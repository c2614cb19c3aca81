"""The load-cell DAQ firmware in simavr: emulated seconds of 1 kHz streaming per real
second (the reference: real time, which the board runs at), read by the real driver's
decoder, and the firmware's emulated CPU load. Skipped with a message without avr-gcc
or libsimavr-dev."""

from __future__ import annotations

import re
import tempfile
import time

import serial

from rig.daq import FrameDecoder
from rig.emulators.simavr_daq import F_CPU_HZ, SimavrDaq, build_firmware, toolchain_missing

SPAN_S = 10.0


def main() -> None:
    reason = toolchain_missing()
    if reason:
        print(f"skipped: {reason}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        build = build_firmware(tmp)
        with SimavrDaq(build, [(0.0, 0.1), (SPAN_S, 4.0)], speed=0, duration_s=SPAN_S) as daq:
            port = serial.Serial(daq.device_path, 230400, timeout=0.02)
            port.write(b"X\nV\n")  # sent during boot they may be lost: ask until it answers
            while b"LCDAQ" not in port.readline():
                port.write(b"V\n")
            dec, n = FrameDecoder(), 0
            t0 = time.perf_counter()
            port.write(b"S\n")
            while n < SPAN_S * 1000 - 2:
                n += len(dec.feed(port.read(max(1, port.in_waiting)))[0])
            wall = time.perf_counter() - t0
            done = daq.wait_done(60)
            port.close()
    awake = int(re.search(r"awake_cycles=(\d+)", done).group(1))  # type: ignore[union-attr]
    print(
        f"{SPAN_S:g} s of streaming ({n} frames) in {wall:.2f} s: "
        f"{SPAN_S / wall:.2f} x real time; firmware awake {awake / (SPAN_S * F_CPU_HZ):.1%} "
        "of the emulated CPU (simavr 1.6 spends 100 us on each SPI byte)"
    )


if __name__ == "__main__":
    main()
