"""The load-cell DAQ: frame codec bytes, resynchronisation, drops, the clock fit, and
the real driver against the DAQ emulator on a pty with each fault injected."""

import numpy as np
import pytest
from waiting import FakeClock, ScriptedPort, wait_until

from rig.clock import Clock
from rig.config import LoadCellCalibration
from rig.daq import (
    DaqLoadCell,
    ForceBatch,
    FrameDecoder,
    SampleClockFit,
    SequenceTracker,
    crc8,
    encode_sample,
    parse_version_line,
)
from rig.emulators.daq import DaqEmulator
from rig.emulators.physics import FunctionPhysics
from rig.emulators.pty import PtyPort
from rig.errors import DeviceError, LinkLost

CAL = LoadCellCalibration(((0.0, 0.0), (10000.0, 1.0)))


def test_crc8_check_value_and_exact_frame_bytes():
    assert crc8(b"123456789") == 0xF4  # CRC-8/SMBUS check value
    assert encode_sample(1, 1000) == bytes.fromhex("a55a0101000000e803006c")
    neg = encode_sample(0x01020304, -2)
    assert neg[:7] == bytes.fromhex("a55a0104030201") and neg[7:10] == b"\xfe\xff\xff"


def test_decoder_any_chunking_gives_the_same_samples():
    stream = b"".join(
        encode_sample(s, c) for s, c in [(0, 5), (1, -7), (2, 8388607), (3, -8388608)]
    )
    for cut in range(1, len(stream)):
        d = FrameDecoder()
        s1, c1 = d.feed(stream[:cut])
        s2, c2 = d.feed(stream[cut:])
        assert np.concatenate([s1, s2]).tolist() == [0, 1, 2, 3]
        assert np.concatenate([c1, c2]).tolist() == [5, -7, 8388607, -8388608]
        assert d.stats.crc_errors == 0 and d.stats.garbage_bytes == 0


def test_decoder_resynchronises_after_garbage_and_bad_crc():
    good = [encode_sample(s, 100 + s) for s in range(6)]
    bad = bytearray(good[2])
    bad[8] ^= 0x01  # a flipped bit in the counts
    stream = (
        good[0]
        + b"\x00\xa5\x5a\x01zz"
        + good[1]
        + bytes(bad)
        + good[3]
        + b"\xa5"
        + good[4]
        + good[5]
    )
    d = FrameDecoder()
    seq, counts = d.feed(stream)
    assert seq.tolist() == [0, 1, 3, 4, 5]
    assert counts.tolist() == [100, 101, 103, 104, 105]
    assert d.stats.crc_errors >= 2  # the fake sync in the garbage, the flipped frame
    assert d.stats.garbage_bytes > 0


def test_sequence_tracker_counts_drops_and_duplicates():
    t = SequenceTracker()
    keep = t.accept(np.array([0, 1, 2, 2, 5, 6, 4, 7]))
    assert keep.tolist() == [True, True, True, False, True, True, False, True]
    assert t.stats.dropped == 2 and t.stats.duplicates == 2
    assert t.stats.gaps == [(3, 2)]


def test_clock_fit_recovers_true_spacing_from_bursty_arrivals():
    rng = np.random.default_rng(3)
    period = 1e6 / (1 + 150e-6)  # a crystal 150 ppm fast
    fit = SampleClockFit(1000.0)
    t0 = 10**12
    seq, stamps, truth = 0, [], []
    while seq < 20000:
        n = int(rng.choice([1, 2, 16, 30]))  # bursts of up to 30 samples
        seqs = np.arange(seq, seq + n)
        seq += n
        arrival = int(t0 + seqs[-1] * period + rng.exponential(2e5) + 5e4)
        fit.update(int(seqs[-1]), arrival)
        stamps.append(fit.stamp(seqs))
        truth.append(t0 + seqs * period)
    s, tr = np.concatenate(stamps)[-5000:], np.concatenate(truth)[-5000:]
    assert fit.report()["rate_error_ppm"] == pytest.approx(150, abs=10)
    err = s - tr
    assert np.abs(err).max() < 0.3e6  # within 0.3 ms of the true sample time
    assert np.all(np.diff(s) > 0)
    assert np.median(np.diff(s)) == pytest.approx(period, rel=1e-4)


def test_version_line_parsing_and_refusals():
    info = parse_version_line("LCDAQ 1 fw=1.0.2 rate_hz=1000 bits=24 id=LC-0007")
    assert (info.protocol, info.firmware, info.rate_hz, info.device_id) == (
        1,
        "1.0.2",
        1000,
        "LC-0007",
    )
    with pytest.raises(DeviceError, match="protocol 2"):
        parse_version_line("LCDAQ 2 fw=x rate_hz=1000")
    with pytest.raises(DeviceError, match="unexpected handshake"):
        parse_version_line("Grbl 1.1h ['$' for help]")


# -- the driver on scripted bytes (no thread, no pty, the test's clock) -----------------------

VERSION = b"LCDAQ 1 fw=1.0.2 rate_hz=1000 bits=24 id=LC-0007\n"
T0_NS = 5_000_000_000


def _stream(n, counts=5100, *, fault=None):
    """Frames 0..n-1 as the DAQ sends them, with one fault from sample 150 on:
    (bytes of every frame, the sequence numbers sent)."""
    frames, sent = [], []
    for seq in range(n):
        frame = encode_sample(seq, counts)
        if fault == "drop" and 150 <= seq < 155:
            frames.append(b"")
            continue
        if fault == "corrupt" and 150 <= seq < 153:
            frame = frame[:-1] + bytes([frame[-1] ^ 0x5A])
        if fault == "garbage" and seq == 150:
            frame = b"\xa5\x5a\x01" + bytes(range(20)) + frame
        if fault == "duplicate" and 150 <= seq < 154:
            frame = frame + frame
        frames.append(frame)
        sent.append(seq)
    return frames, sent


def _chunks(frames, rng, *, burst=1, latency_ns=50_000.0, period_ns=1e6):
    """Deliver the frames `burst` at a time, each read arriving when its last sample was
    taken plus a random latency, cut at random byte positions within a read."""
    out = []
    for i in range(0, len(frames), burst):
        data = b"".join(frames[i : i + burst])
        arrival = int(
            T0_NS + (i + burst - 1) * period_ns + latency_ns + rng.exponential(latency_ns)
        )
        cut = int(rng.integers(0, len(data) + 1)) if len(data) > 1 else 0
        out += [(arrival, data[:cut]), (arrival + 1000, data[cut:])]
    return [(t, d) for t, d in out if d]


def _scripted(chunks):
    clock = FakeClock(T0_NS - 1_000_000)
    daq = None

    def end():
        assert daq is not None
        daq._running.clear()

    port = ScriptedPort(clock, chunks, replies={b"V\n": VERSION}, start_line=b"S\n", on_end=end)
    daq = DaqLoadCell(port, clock, CAL, stall_timeout_s=0.3)
    return daq, port


def _run(daq):
    """Handshake, start, read the whole script in this thread, stop."""
    batches, errors = [], []
    daq.handshake()
    daq._running.set()
    daq._command("S")
    daq._read_loop(batches.append, errors.append)
    daq.stop()
    return batches, errors


def test_handshake_and_stream_bytes():
    rng = np.random.default_rng(0)
    frames, _ = _stream(300)
    daq, port = _scripted(_chunks(frames, rng))
    batches, errors = _run(daq)
    assert port.written == [b"X\n", b"V\n", b"S\n", b"X\n"]
    assert daq.info is not None and daq.info.device_id == "LC-0007"
    seq, force, _ = _samples(batches)
    assert seq.tolist() == list(range(300))
    assert force == pytest.approx(0.51)  # 5100 counts at 1e-4 N per count
    assert not errors


def test_refuses_wrong_rate():
    daq, _ = _scripted([])
    daq.rate_hz = 500.0
    with pytest.raises(DeviceError, match="1000 Hz; loadcell.rate_hz = 500"):
        daq.handshake()


@pytest.mark.parametrize(
    ("fault", "check"),
    [
        ("garbage", lambda st: st["garbage_bytes"] >= 20 and st["dropped"] == 0),
        ("corrupt", lambda st: st["crc_errors"] >= 3 and st["dropped"] == 3),
        ("drop", lambda st: st["dropped"] == 5 and st["crc_errors"] == 0),
        ("duplicate", lambda st: st["duplicates"] == 4 and st["dropped"] == 0),
    ],
)
def test_stream_faults_are_detected_and_survived(fault, check):
    frames, sent = _stream(400, fault=fault)
    daq, _ = _scripted(_chunks(frames, np.random.default_rng(1)))
    batches, errors = _run(daq)
    assert not errors
    st = daq.stats()
    assert check(st), st
    seq, force, t = _samples(batches)
    assert np.all(np.diff(seq) > 0) and np.all(np.diff(t) > 0)
    assert set(seq.tolist()) <= set(sent) and seq[-1] == 399
    assert np.all(force == pytest.approx(0.51))  # no corrupted value got through


def test_bursts_keep_the_true_sample_spacing():
    """Reads of 25 samples at once (a USB adapter's latency timer) with a random delay:
    the stamps still fall within 1 ms of when each sample was taken."""
    frames, _ = _stream(3500)
    chunks = _chunks(frames, np.random.default_rng(2), burst=25, latency_ns=2e5)
    daq, _ = _scripted(chunks)
    batches, _ = _run(daq)
    seq, _, t = _samples(batches)
    assert len(batches) < len(seq) / 10  # they did arrive in bursts
    late = seq > 2000  # once the fit has two seconds of points
    assert np.median(np.diff(t[late])) == pytest.approx(1e6, rel=1e-3)
    err = t[late] - (T0_NS + seq[late] * 1e6)
    assert np.abs(err).max() < 1e6


# -- the driver against the emulator on a pty ------------------------------------------------


@pytest.fixture
def rig():
    clock = Clock()
    port = PtyPort()
    emu = DaqEmulator(port, clock, FunctionPhysics(lambda t, l: 0.5), noise_n=0.0, zero_counts=100)
    host = port.open_host(230400)
    daq = DaqLoadCell(host, clock, CAL, stall_timeout_s=0.3)
    yield daq, emu
    daq.close()
    emu.close()


def _collect(daq):
    batches, errors = [], []
    daq.start(batches.append, errors.append)
    return batches, errors


def _samples(batches):
    return (
        np.concatenate([b.seq for b in batches]),
        np.concatenate([b.force_n for b in batches]),
        np.concatenate([b.t_ns for b in batches]),
    )


def test_the_driver_streams_from_the_emulator(rig):
    daq, emu = rig
    info = daq.handshake()
    assert info.protocol == 1 and info.rate_hz == 1000
    batches, errors = _collect(daq)
    wait_until(lambda: sum(len(b.seq) for b in batches) >= 50, what="50 samples")
    daq.stop()
    wait_until(lambda: len(emu.commands) >= 4, what="the stop command")
    assert [c for _, c in emu.commands] == ["X", "V", "S", "X"]
    seq, force, t = _samples(batches)
    assert seq[0] == 0 and np.all(np.diff(seq) == 1) and np.all(np.diff(t) > 0)
    assert force == pytest.approx(0.5 + 100 * 1e-4)  # 0.5 N plus the 100-count zero offset
    assert not errors


def test_stalled_stream_is_a_lost_link(rig):
    daq, emu = rig
    batches, errors = _collect(daq)
    wait_until(lambda: batches, what="the first samples")
    emu.stall(2.0)
    wait_until(lambda: errors, what="the stall to be reported")
    assert len(errors) == 1 and isinstance(errors[0], LinkLost)
    assert "stalled" in str(errors[0]) and "stall_timeout_s = 0.3" in str(errors[0])


def test_unplugged_port_is_a_lost_link(rig):
    daq, emu = rig
    batches, errors = _collect(daq)
    wait_until(lambda: batches, what="the first samples")
    emu.unplug()
    wait_until(lambda: errors, what="the lost link to be reported")
    assert len(errors) == 1 and isinstance(errors[0], LinkLost)
    assert "link lost" in str(errors[0])


def test_a_batch_decoded_before_a_new_tare_is_recorded_with_it():
    """The reader thread may decode a batch with the old tare just before `end_tare` sets
    the new one: the acquisition re-tares it, so no sample after the tare keeps the old offset."""
    old = ForceBatch(
        t_ns=np.array([1, 2]), seq=np.array([7, 8]), counts=np.array([10, 20]),
        force_n=np.array([0.30, 0.31]), arrival_ns=3, tare_n=0.0,
    )  # fmt: skip
    new = old.retared(0.25)
    np.testing.assert_allclose(new.force_n, [0.05, 0.06])
    np.testing.assert_allclose(new.raw_n, old.raw_n)
    assert new.tare_n == 0.25 and old.retared(0.0) is old
