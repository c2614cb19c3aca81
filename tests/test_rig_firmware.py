"""The load-cell DAQ firmware (rig/firmware/loadcell), the image that goes on the Uno, run
in simavr with an ADS1220 model on its SPI bus and its UART on a pty read by the real driver.

Sample times are checked in emulated CPU cycles (the bench logs each conversion's START),
so they do not depend on how fast this machine runs simavr.
"""

import contextlib
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from waiting import wait_until

from rig.clock import Clock
from rig.config import LoadCellCalibration
from rig.daq import DaqLoadCell, FrameDecoder, SequenceTracker, parse_version_line
from rig.emulators.daq import DaqEmulator
from rig.emulators.grbl import GrblEmulator
from rig.emulators.physics import FunctionPhysics
from rig.emulators.pty import PtyPort
from rig.emulators.simavr_daq import (
    F_CPU_HZ,
    Ads1220FrontEnd,
    SimavrDaq,
    build_firmware,
    toolchain_missing,
)
from rig.errors import LinkLost
from sim.cli import main
from sim.recording import RecordingReader

MISSING = toolchain_missing()
pytestmark = pytest.mark.skipif(MISSING is not None, reason=f"firmware tests: {MISSING}")

ROOT = Path(__file__).resolve().parents[1]
FE = Ads1220FrontEnd()
CAL = LoadCellCalibration(FE.calibration())
PERIOD_CYCLES = F_CPU_HZ // 1000
VERSION = re.compile(r"LCDAQ 1 fw=1\.0\.0 rate_hz=1000 bits=24 id=LC-0001 build=(\S+) adc=ADS1220")


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    return build_firmware(tmp_path_factory.mktemp("firmware"))


def _read_until(port: serial.Serial, pred, timeout_s: float = 5.0) -> bytes:
    """Read until pred(bytes so far) holds (bounded by timeout_s)."""
    buf = bytearray()
    deadline = time.monotonic() + timeout_s
    while not pred(bytes(buf)):
        if time.monotonic() > deadline:
            raise TimeoutError(f"waited {timeout_s} s; got {bytes(buf[-80:])!r}")
        buf += port.read(max(1, port.in_waiting))
    return bytes(buf)


def _stream(daq: SimavrDaq) -> tuple[list, DaqLoadCell]:
    """The real driver on the bench's pty: handshake, then streaming into a list."""
    port = serial.Serial(daq.device_path, 230400, timeout=0.02)
    drv = DaqLoadCell(port, Clock(), CAL, stall_timeout_s=5.0)
    drv.handshake()
    batches: list = []
    drv.start(batches.append, lambda exc: None)
    return batches, drv


def _collect(batches: list) -> tuple[np.ndarray, np.ndarray]:
    seq = np.concatenate([b.seq for b in batches]) if batches else np.zeros(0, np.int64)
    counts = np.concatenate([b.counts for b in batches]) if batches else np.zeros(0, np.int32)
    return seq, counts


def _run_stream(firmware, wave, duration_s: float, timeout_s: float):
    """Stream `duration_s` of emulated time as fast as simavr goes; frames and the bench log."""
    with SimavrDaq(firmware, wave, speed=0, duration_s=duration_s) as daq:
        batches, drv = _stream(daq)
        daq.wait_done(timeout_s)
        n_conv = len(daq.log().start_cycle)
        # The last two samples' frames were still on their way (conversion + UART: 1.02 ms).
        with contextlib.suppress(AssertionError):  # then the tests judge what came
            wait_until(lambda: sum(len(b.seq) for b in batches) >= n_conv - 2, 10, poll_s=0.01)
        drv.stop()
        drv.port.close()
        stats = drv.stats()
        return (*_collect(batches), stats, daq.log())


def test_make_builds_an_image_that_fits_the_uno(firmware):
    assert firmware.hex.read_text().startswith(":")
    size = firmware.elf.stat().st_size
    assert size > 0
    # avr-size's text + data must leave the 512-byte optiboot section free (32256 bytes).
    text = firmware.hex.read_text().splitlines()
    flash = sum(int(line[1:3], 16) for line in text if line[7:9] == "00")
    assert 0 < flash <= 32256


def test_handshake_and_version(firmware):
    with SimavrDaq(firmware) as daq:
        port = serial.Serial(daq.device_path, 230400, timeout=0.02)
        drv = DaqLoadCell(port, Clock(), CAL)
        info = drv.handshake()
        port.close()
    m = VERSION.fullmatch(info.line)
    assert m, info.line
    assert (info.protocol, info.firmware, info.rate_hz, info.bits, info.device_id) == (
        1,
        "1.0.0",
        1000.0,
        24,
        "LC-0001",
    )
    assert info.build == m.group(1) != "?"


@pytest.mark.parametrize(
    "span_s", [10.0, pytest.param(60.0, marks=pytest.mark.slow)], ids=["10s", "60s"]
)
def test_sample_clock_is_1khz_without_drops(firmware, span_s):
    """Emulated time: every sample at a multiple of 16000 cycles, seq 0..N-1 intact."""
    t0 = time.monotonic()
    seq, counts, stats, log = _run_stream(firmware, [(0.0, 1.0), (span_s, 2.0)], span_s, 600)
    wall = time.monotonic() - t0
    n = len(log.start_cycle)
    span = (log.start_cycle[-1] - log.start_cycle[0]) / F_CPU_HZ
    rate = (n - 1) / span
    assert span >= span_s - 0.001 and abs(rate / 1000.0 - 1) < 5e-4, (n, span)
    assert set(np.diff(log.start_cycle).tolist()) == {PERIOD_CYCLES}  # no jitter at all
    assert len(seq) >= n - 2 and seq.tolist() == list(range(len(seq)))
    assert stats["dropped"] == stats["duplicates"] == stats["crc_errors"] == 0
    assert stats["garbage_bytes"] == 0
    assert np.array_equal(counts, log.code[: len(counts)])  # the ADC's codes, byte for byte
    print(f"{span_s:g} s emulated in {wall:.1f} s real, {n} conversions")


def _force(t: np.ndarray) -> np.ndarray:
    """Ramp 0 -> 4 N over 1 s, hold, step down to -0.5 N half-way between two samples."""
    return np.where(t < 1.3005, np.interp(t, [0.1, 1.1], [0.0, 4.0]), -0.5)


WAVE = [(0.0, 0.0), (0.1, 0.0), (1.1, 4.0), (1.3005, 4.0), (1.3005, -0.5), (2.0, -0.5)]


def test_counts_follow_a_ramp_and_a_step(firmware):
    seq, counts, stats, log = _run_stream(firmware, WAVE, 1.6, 120)
    assert len(seq) >= 1500 and seq.tolist() == list(range(len(seq)))
    t = (log.start_cycle[: len(seq)] - log.start_cycle[0]) / F_CPU_HZ
    expected = np.array([FE.counts(f) for f in _force(t)])
    assert np.abs(counts - expected).max() <= 1  # one count: the front end's resolution
    force = CAL.to_newtons(counts)
    assert np.abs(force - _force(t)).max() <= 1.01 * FE.resolution_n
    k = int(np.searchsorted(t, 1.3005))
    assert counts[k - 1] == FE.counts(4.0) and counts[k] == FE.counts(-0.5)  # a clean step


class _EmulatedBoard:
    """The Python DAQ emulator behind the same interface as the bench, for shared tests."""

    def __init__(self) -> None:
        self.pty = PtyPort()
        self.emu = DaqEmulator(self.pty, Clock(), FunctionPhysics(lambda t, l: 0.0), noise_n=0)
        self.device_path = self.pty.device_path

    def close(self) -> None:
        self.emu.close()


@pytest.fixture(params=["firmware", "emulator"])
def board(request, firmware):
    b = SimavrDaq(firmware) if request.param == "firmware" else _EmulatedBoard()
    yield b
    b.close()


GARBAGE = (
    b"\x00\xff\xa5\x5a binary, no newline"
    + b"Q\n"
    + b"VV\n"
    + b"v\n"
    + b"\n\r\n"
    + b"   \t\r\n"
    + b"X" * 40
    + b"V\n"  # a 41-byte line ending in V: too long, ignored
    + b"\xa5\x5a\x01\x00\x00\x00\x00\x00\x00\x00\x00\n"
)


def _hello(port: serial.Serial) -> None:
    """As the host does: bytes sent while the board boots are lost, so ask until it answers."""
    drv = DaqLoadCell(port, Clock(), CAL)
    drv.handshake()


def test_garbage_and_unknown_commands_are_ignored(board):
    port = serial.Serial(board.device_path, 230400, timeout=0.02)
    _hello(port)
    port.write(GARBAGE + b" V \r\n")
    line = _read_until(port, lambda b: b"\n" in b)
    assert parse_version_line(line.decode()).protocol == 1 and line.startswith(b"LCDAQ")
    # Nothing else came: the next bytes are the reply to the next V.
    port.write(b"V\n")
    assert _read_until(port, lambda b: b"\n" in b) == line
    # While streaming, garbage neither stops nor corrupts the stream.
    port.write(b"S\n")
    dec, trk = FrameDecoder(), SequenceTracker()
    seen: list[int] = []

    def frames(n):
        def done(_):
            return len(seen) >= n

        deadline = time.monotonic() + 10
        while not done(None) and time.monotonic() < deadline:
            s, _ = dec.feed(port.read(max(1, port.in_waiting)))
            seen.extend(s[trk.accept(s)].tolist())
        assert done(None), len(seen)

    frames(50)
    port.write(GARBAGE)
    n = len(seen)
    frames(n + 100)
    port.write(b"X\n")
    port.close()
    assert seen == list(range(len(seen)))
    assert dec.stats.crc_errors == dec.stats.garbage_bytes == 0
    if isinstance(board, SimavrDaq):  # X stops the stream within one sample period
        x_cycle = _wait_log(board, lambda lg: lg.rx_byte[-2:].tobytes() == b"X\n").rx_cycle[-1]
        # The log is complete up to each host byte: poke until one lands a period after X.
        poke = serial.Serial(board.device_path, 230400, timeout=0.02)
        log = _wait_log(board, lambda lg: lg.rx_cycle[-1] > x_cycle + PERIOD_CYCLES, poke)
        poke.close()
        later = log.start_cycle[log.start_cycle > x_cycle]
        assert later.size == 0 or later[0] - x_cycle <= PERIOD_CYCLES
    else:
        assert _wait(lambda: not board.emu.streaming)


def test_version_line_while_streaming_leaves_clock_and_frames_intact(firmware):
    with SimavrDaq(firmware, WAVE, speed=0) as daq:
        port = serial.Serial(daq.device_path, 230400, timeout=0.02)
        _hello(port)
        port.write(b"S\n")
        first = _read_until(port, lambda b: len(b) >= 11 * 100)
        port.write(b"V\n")
        raw = first + _read_until(port, lambda b: b"adc=ADS1220\n" in b and len(b) > 11 * 300)
        port.write(b"X\n")
        port.close()
        log = _wait_log(daq, lambda lg: lg.rx_byte[-2:].tobytes() == b"X\n")
    line = raw[raw.index(b"LCDAQ") : raw.index(b"adc=ADS1220\n") + 12].decode()
    assert VERSION.fullmatch(line.strip()), line
    dec = FrameDecoder()
    seq, _ = dec.feed(raw)
    assert seq.tolist() == list(range(len(seq))) and len(seq) >= 290
    # Only the line's bytes were skipped (a read that holds frames, then the line, counts
    # the row the line misaligns as one CRC error of one byte: the decoder's accounting).
    assert dec.stats.garbage_bytes + dec.stats.crc_errors == len(line)
    # The V moved no sample by more than the START wait loop's step (a few cycles).
    jitter = np.abs(np.diff(log.start_cycle[: len(seq)]) - PERIOD_CYCLES).max()
    assert jitter <= 8, jitter
    print(f"sampling jitter with a V while streaming: {jitter} cycles")


def _wait(pred, timeout_s: float = 5.0) -> bool:
    wait_until(pred, timeout_s, poll_s=0.005)
    return True


def _wait_log(daq: SimavrDaq, pred, poke: serial.Serial | None = None, timeout_s: float = 10.0):
    """The bench's log once pred(log) holds (writing a newline, ignored, to `poke` meanwhile)."""

    def ready():
        log = daq.log()
        if len(log.rx_cycle) and pred(log):
            return log
        if poke is not None:
            poke.write(b"\n")
        return None

    return wait_until(ready, timeout_s, "the bench's log", poll_s=0.005)


def test_emulator_sends_the_firmwares_frames_for_the_same_input(firmware):
    """The Python emulator is checked against the firmware: same input, same bytes."""
    n = 1600
    with SimavrDaq(firmware, WAVE, speed=0, duration_s=(n + 2) / 1000) as daq:
        port = serial.Serial(daq.device_path, 230400, timeout=0.02)
        _hello(port)
        port.write(b"S\n")
        fw = _read_until(port, lambda b: len(b) >= 11 * n, timeout_s=120)[: 11 * n]
        port.write(b"X\n")
        port.close()
        log = daq.log()
    # The firmware samples at exact multiples of 1 ms after its first sample.
    assert set(np.diff(log.start_cycle[:n]).tolist()) == {PERIOD_CYCLES}

    pty = PtyPort()
    holder: list[DaqEmulator] = []

    def force(t_ns: int, _length: float) -> float:
        k = round((t_ns - holder[0].t_start_ns) / 1e6)  # the sample's index: t = k ms
        return float(_force(np.array([k * 1e-3]))[0])

    emu = DaqEmulator(
        pty,
        Clock(speedup=8),
        FunctionPhysics(force),
        counts_per_n=FE.counts_per_n,
        noise_n=0.0,
    )
    holder.append(emu)
    try:
        host = pty.open_host(230400)
        host.write(b"S\n")
        em = _read_until(host, lambda b: len(b) >= 11 * n, timeout_s=60)[: 11 * n]
        host.write(b"X\n")
        host.close()
    finally:
        emu.close()
    mismatch = [k for k in range(n) if fw[11 * k : 11 * k + 11] != em[11 * k : 11 * k + 11]]
    assert not mismatch, f"{len(mismatch)} frames differ, first seq {mismatch[:5]}"


@pytest.mark.realtime
def test_driver_reads_the_board_in_real_time(firmware):
    """At real speed: the driver's stream, clock fit and stall watch as on the board."""
    with SimavrDaq(firmware, [(0.0, 0.15)], speed=1.0) as daq:
        batches, drv = _stream(daq)
        assert _wait(lambda: sum(len(b.seq) for b in batches) >= 1500, 20)
        drv.stop()
        stats = drv.stats()
        drv.port.close()
        daq.close()  # the board goes away: a later read would be a lost link
    seq, counts = _collect(batches)
    assert seq.tolist() == list(range(len(seq)))
    assert stats["dropped"] == stats["crc_errors"] == 0
    assert np.all(counts == FE.counts(0.15))
    assert drv.error is None or isinstance(drv.error, LinkLost)
    print({k: round(v, 3) for k, v in stats.items()})


@pytest.fixture
def rig_toml(tmp_path, firmware):
    """rig.toml for `lockup rig`: the simavr board as load cell, GRBL on a pty, no camera.

    The injector is the project's GRBL emulator here; pointing `injector.port` at the
    genuine GRBL build behind socat (../shared/thirdparty/build-grbl-sim.sh) is the same
    file with another port.
    """
    daq = SimavrDaq(firmware, [(0.0, 0.15)], speed=1.0)  # the slack-loop tension, 0.15 N
    gport = PtyPort()
    grbl = GrblEmulator(gport, Clock())
    cal = ", ".join(f"[{c!r}, {f!r}]" for c, f in FE.calibration())
    path = tmp_path / "rig.toml"
    path.write_text(
        f'[injector]\nport = "{gport.device_path}"\n'
        f'[loadcell]\nport = "{daq.device_path}"\ncalibration = [{cal}]\n'
        "[camera]\nenabled = false\n",
        encoding="utf-8",
    )
    yield path
    grbl.close()
    daq.close()


@pytest.mark.realtime
def test_rig_run_locks_up_on_a_force_that_follows_the_injector(firmware, tmp_path, capsys):
    """Live input: the board's force rises with the GRBL emulator's injected length."""
    gport = PtyPort()
    grbl = GrblEmulator(gport, Clock())
    length = grbl.length_source("Y")  # the master axis (injector.master_axis)
    with SimavrDaq(firmware, live=True) as daq:
        daq.follow(lambda t_ns: 0.15 + 20.0 * max(0.0, length(t_ns)), Clock())
        cal = ", ".join(f"[{c!r}, {f!r}]" for c, f in FE.calibration())
        toml = tmp_path / "rig.toml"
        toml.write_text(
            f'[injector]\nport = "{gport.device_path}"\n'
            f'[loadcell]\nport = "{daq.device_path}"\ncalibration = [{cal}]\n'
            "[camera]\nenabled = false\n",
            encoding="utf-8",
        )
        args = ["rig", "run", "--config", str(toml), "--yes", "--runs", "1",
                "--set", "protocol.tare_s=0.5", "--set", "case.injection.target_length_m=0.2",
                "--output", str(tmp_path / "t.mcap")]  # fmt: skip
        try:
            assert main(args) == 0
        finally:
            grbl.close()
    out = capsys.readouterr().out
    m = re.search(r"run 1: lockup at (\d\.\d+) m, tare 0\.15\d N", out)
    assert m and 0.01 < float(m.group(1)) < 0.1, out


@pytest.mark.realtime
def test_rig_check_reports_the_firmware_version_and_build(rig_toml, capsys):
    assert main(["rig", "check", "--config", str(rig_toml), "--self-test-s", "0.5"]) == 0
    out = capsys.readouterr().out
    lc = out[out.index("loadcell:") :]
    assert re.search(r"firmware\s+1\.0\.0\n", lc) and re.search(r"device_id\s+LC-0001\n", lc)
    build = re.search(r"build\s+(\S+)\n", lc)
    assert build and build.group(1) != "?"
    assert re.search(r"load cell   \d+ samples .* 0 dropped, 0 CRC errors, force 0\.1500 N", out)


@pytest.mark.realtime
def test_rig_run_with_the_firmware_as_load_cell(rig_toml, tmp_path, capsys):
    path = tmp_path / "t.mcap"
    args = ["rig", "run", "--config", str(rig_toml), "--yes", "--runs", "1",
            "--set", "protocol.tare_s=0.5", "--set", "case.injection.target_length_m=0.05",
            "--output", str(path)]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "run 1: target_reached at 0.050 m, tare 0.150 N" in out, out
    assert "DAQ: 0 dropped, 0 CRC errors" in out, out
    with RecordingReader(path) as r:
        meta = r.metadata["calibration"]
        assert meta["loadcell.firmware"] == "1.0.0" and meta["loadcell.build"] != "?"
        kinds = [e.kind for e in r.events()]
    assert kinds.count("run_start") == 1 and kinds.count("run_end") == 1


def _thirdparty() -> Path | None:
    for p in (ROOT.parent / "shared" / "thirdparty", ROOT.parents[1] / "shared" / "thirdparty"):
        if (p / "build-grbl-sim.sh").exists():
            return p
    return None


@pytest.fixture(scope="module")
def genuine_grbl(tmp_path_factory):
    """Genuine GRBL 1.1h (grbl-sim build of the unmodified sources) behind socat on a pty."""
    third = _thirdparty()
    if third is None or shutil.which("socat") is None or shutil.which("gcc") is None:
        pytest.skip("genuine GRBL: needs ../shared/thirdparty, socat and gcc")
    work = tmp_path_factory.mktemp("grbl")
    r = subprocess.run(
        ["bash", str(third / "build-grbl-sim.sh"), str(work / "bin")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if r.returncode != 0:
        pytest.skip(f"genuine GRBL build failed: {r.stdout.strip()[-200:]}")
    link = work / "grbl"
    exe = f"{work / 'bin' / 'grbl_sim.exe'} -n -b {work / 'block.out'}"
    proc = subprocess.Popen(
        ["socat", f"PTY,raw,echo=0,link={link}", f"EXEC:'{exe}',pty,raw,echo=0"], cwd=work
    )
    assert _wait(link.exists, 10), "socat made no pty"
    yield str(link)
    proc.terminate()
    proc.wait(10)


@pytest.mark.slow
@pytest.mark.realtime
def test_rig_run_with_the_firmware_and_genuine_grbl(firmware, genuine_grbl, tmp_path, capsys):
    """The issue's end-to-end case: both boards' genuine firmware, the rig's real drivers."""
    with SimavrDaq(firmware, [(0.0, 0.15)], speed=1.0) as daq:
        cal = ", ".join(f"[{c!r}, {f!r}]" for c, f in FE.calibration())
        toml = tmp_path / "rig.toml"
        toml.write_text(
            f'[injector]\nport = "{genuine_grbl}"\n'
            f'[loadcell]\nport = "{daq.device_path}"\ncalibration = [{cal}]\n'
            "[camera]\nenabled = false\n",
            encoding="utf-8",
        )
        args = ["rig", "run", "--config", str(toml), "--yes", "--runs", "1",
                "--set", "protocol.tare_s=0.5", "--set", "case.injection.target_length_m=0.05",
                "--output", str(tmp_path / "t.mcap")]  # fmt: skip
        assert main(args) == 0
    out = capsys.readouterr().out
    assert "run 1: target_reached at 0.050 m, tare 0.150 N" in out, out
    assert "DAQ: 0 dropped, 0 CRC errors" in out, out
    with RecordingReader(tmp_path / "t.mcap") as r:
        meta = r.metadata["calibration"]
    assert meta["injector.firmware"] == "Grbl 1.1h" and meta["loadcell.firmware"] == "1.0.0"
