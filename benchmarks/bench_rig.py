"""Decoding cost of the DAQ stream: the vectorised `FrameDecoder` against a plain
per-frame Python decoder (the reference, measured in the same run)."""

from __future__ import annotations

import time

from rig.daq import FRAME_LEN, SYNC, FrameDecoder, crc8, encode_sample


def reference_decode(data: bytes) -> list[tuple[int, int]]:
    """One frame at a time, in Python: what a straightforward driver would do."""
    out, i = [], 0
    while i + FRAME_LEN <= len(data):
        if data[i : i + 2] != SYNC or crc8(data[i + 2 : i + 10]) != data[i + 10]:
            i += 1
            continue
        seq = int.from_bytes(data[i + 3 : i + 7], "little")
        counts = int.from_bytes(data[i + 7 : i + 10], "little", signed=True)
        out.append((seq, counts))
        i += FRAME_LEN
    return out


def main() -> None:
    stream = b"".join(encode_sample(s, s % 5000 - 2500) for s in range(60_000))
    for chunk in (11 * 1, 11 * 16, 11 * 256):
        t0 = time.perf_counter()
        ref = []
        for k in range(0, len(stream), chunk):
            ref += reference_decode(stream[k : k + chunk])
        t_ref = time.perf_counter() - t0
        t0 = time.perf_counter()
        dec, n = FrameDecoder(), 0
        for k in range(0, len(stream), chunk):
            n += len(dec.feed(stream[k : k + chunk])[0])
        t_vec = time.perf_counter() - t0
        assert n == len(ref) == 60_000
        print(
            f"reads of {chunk // 11:4d} frames: reference {t_ref / 60e3 * 1e6:6.2f} us/sample, "
            f"FrameDecoder {t_vec / 60e3 * 1e6:6.2f} us/sample, ratio {t_ref / t_vec:5.1f}x"
        )


if __name__ == "__main__":
    main()
