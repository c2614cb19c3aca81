"""The recording format: every channel, metadata and attachments survive a round trip;
the writer batches, never overwrites, writes to .part until closed."""

import math
import threading

import cv2
import numpy as np
import pytest

from sim.errors import RecordingError
from sim.recording import RecordingReader, RecordingWriter, channels
from sim.recording.files import part_path


def jpeg(seed: int, shape=(48, 96)) -> tuple[bytes, np.ndarray]:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur((rng.random(shape) * 255).astype(np.uint8), (0, 0), 3)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes(), img


def write_all(path, n_force=2500):
    """A recording with every channel; returns what was written."""
    rng = np.random.default_rng(1)
    t = 1_000_000_000 + np.arange(n_force, dtype=np.int64) * 1_000_000
    seq = np.arange(n_force, dtype=np.uint32) + 7
    counts = rng.integers(-(2**31), 2**31 - 1, n_force).astype(np.int32)
    force = rng.normal(size=n_force)
    frames = [jpeg(i) for i in range(3)]
    shapes = [(rng.normal(size=(3, 17)), rng.random(17) > 0.5) for _ in range(3)]
    meta = {"case": {"name": "x", "pipe.inner_diameter_m": "0.012"}, "calibration": {"a": "1"}}
    att = {"case.toml": b'name = "x"\n', "blob.bin": bytes(range(256))}
    with RecordingWriter(path, metadata=meta, attachments=att) as w:
        # mixed batch sizes, including single samples, as a driver might deliver them
        i = 0
        for size in [1] * 30 + [7, 13, 100, 1000]:
            w.force(t[i : i + size], seq[i : i + size], counts[i : i + size], force[i : i + size])
            i += size
        w.force(t[i:], seq[i:], counts[i:], force[i:])
        for k in range(3):
            tk = int(t[0]) + k * 16_683_333
            w.frame(tk, frames[k][0], 100 + k, device_t_ns=None if k == 0 else 5 + k)
            w.rod(tk, shapes[k][0], shapes[k][1], 0.1 * k)
            w.injector(tk, 0.1, 0.01 * k, 0.011 * k, ["Idle", "Run", "Hold:0"][k])
        w.injector(int(t[0]) + 10**8, 0.1, 0.5, 0.6, "Run", injected_length_m=0.55)
        w.event(int(t[10]), "tare_done", "zeroed", 123.0, run=0)
        w.event(int(t[20]), "lockup", value=0.97, run=2)
    return dict(t=t, seq=seq, counts=counts, force=force, frames=frames, shapes=shapes)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "all.mcap"
    return path, write_all(path)


def test_force_round_trip_exact(recording):
    path, w = recording
    with RecordingReader(path) as r:
        f = r.force()
        np.testing.assert_array_equal(f.t_ns, w["t"])
        np.testing.assert_array_equal(f.seq, w["seq"])
        np.testing.assert_array_equal(f.counts, w["counts"])
        np.testing.assert_array_equal(f.force_n, w["force"])
        assert (f.t_ns.dtype, f.seq.dtype, f.counts.dtype, f.force_n.dtype) == (
            np.int64,
            np.uint32,
            np.int32,
            np.float64,
        )
        assert f.dropped_samples() == 0
        # re-batched: no message holds more than the limit, none spans too long
        assert r.message_count("force") >= len(w["t"]) / channels.FORCE_BATCH_MAX_SAMPLES


def test_force_time_range_is_half_open_and_exact(recording):
    path, w = recording
    t = w["t"]
    with RecordingReader(path) as r:
        for a, b in [(0, 1), (37, 38), (30, 1234), (1999, 2500), (0, 2500)]:
            f = r.force(int(t[a]), int(t[b - 1]) + 1)
            np.testing.assert_array_equal(f.seq, w["seq"][a:b])
        assert len(r.force(int(t[-1]) + 1)) == 0
        with pytest.raises(RecordingError, match="t0_ns = 5 > t1_ns = 4"):
            r.force(5, 4)


def test_frames_round_trip(recording):
    path, w = recording
    with RecordingReader(path) as r:
        frames = list(r.frames())
        assert [f.sequence for f in frames] == [100, 101, 102]
        assert [f.device_t_ns for f in frames] == [None, 6, 7]
        for f, (data, img) in zip(frames, w["frames"]):
            assert f.jpeg == data
            assert f.image.shape == img.shape and f.image.dtype == np.uint8
            assert np.abs(f.image.astype(int) - img).mean() < 3  # JPEG, q95
        raw = list(r.frames(decode=False))
        assert all(f.image is None for f in raw)
        one = list(r.frames(frames[1].t_ns, frames[2].t_ns))
        assert [f.sequence for f in one] == [101]


def test_rods_injector_events_round_trip(recording):
    path, w = recording
    with RecordingReader(path) as r:
        rods = list(r.rods())
        assert len(rods) == 3
        for snap, (xyz, touch) in zip(rods, w["shapes"]):
            np.testing.assert_array_equal(snap.centreline_m, xyz)
            np.testing.assert_array_equal(snap.contact, touch)
        assert [s.injected_length_m for s in rods] == [0.0, 0.1, 0.2]
        inj = r.injector()
        assert list(inj.state) == ["Idle", "Run", "Hold:0", "Run"]
        np.testing.assert_allclose(inj.master_position_m, [0, 0.011, 0.022, 0.6])
        np.testing.assert_allclose(inj.slave_position_m, [0, 0.01, 0.02, 0.5])
        np.testing.assert_allclose(inj.commanded_speed_m_s, 0.1)
        # injected length defaults to the master's position
        np.testing.assert_allclose(inj.injected_length_m, [0, 0.011, 0.022, 0.55])
        mid = (inj.t_ns[1] + inj.t_ns[2]) // 2
        assert r.injected_length_at(np.array([mid]))[0] == pytest.approx(0.0165, rel=1e-6)
        ev = r.events()
        assert [(e.kind, e.text, e.run) for e in ev] == [
            ("tare_done", "zeroed", 0),
            ("lockup", "", 2),
        ]
        assert ev[0].value == 123.0 and ev[1].value == 0.97
        assert ev[0].t_ns == int(w["t"][10])


def test_metadata_and_attachments_preserved(recording):
    path, _ = recording
    with RecordingReader(path) as r:
        md = r.metadata
        assert md["case"] == {"name": "x", "pipe.inner_diameter_m": "0.012"}
        assert md["calibration"] == {"a": "1"}
        run = md["run"]
        assert run["format"] == channels.FORMAT
        assert run["software_version"].startswith("lockup-twin")
        assert int(run["wall_time_offset_ns"]) > 0
        assert r.attachments == {"case.toml": b'name = "x"\n', "blob.bin": bytes(range(256))}
        assert r.profile == channels.PROFILE
        # every lockup channel is registered, even if empty
        assert {c.topic for c in r.channels.values()} == set(channels.BY_TOPIC)


def test_refuses_to_overwrite_or_renames(tmp_path):
    path = tmp_path / "run.mcap"
    with RecordingWriter(path) as w:
        w.event(1, "note", "first")
    before = path.read_bytes()
    with pytest.raises(RecordingError, match="exists; refusing to overwrite"):
        RecordingWriter(path)
    with RecordingWriter(path, overwrite="rename") as w2:
        w2.event(2, "note", "second")
    assert w2.path == tmp_path / "run-1.mcap"
    with RecordingWriter(path, overwrite="rename") as w3:
        pass
    assert w3.path == tmp_path / "run-2.mcap"
    assert path.read_bytes() == before
    with RecordingReader(w2.path) as r:
        assert r.events()[0].text == "second"


def test_writes_part_file_until_closed(tmp_path):
    path = tmp_path / "run.mcap"
    w = RecordingWriter(path)
    w.force([1], [0], [0], [0.0])
    w.flush()
    assert part_path(path).exists() and not path.exists()
    # an unfinished recording of the same name is never clobbered either
    with pytest.raises(RecordingError, match="lockup recover"):
        RecordingWriter(path)
    w.close()
    assert path.exists() and not part_path(path).exists()
    w.close()  # idempotent
    with pytest.raises(RecordingError, match="closed"):
        w.force([2], [1], [0], [0.0])


def test_writer_calls_only_enqueue(tmp_path):
    """The acquisition side returns at once even while the writer thread is held up."""
    w = RecordingWriter(tmp_path / "q.mcap")
    gate = threading.Event()
    w._queue.put(("flush", _Blocking(gate), 0))  # the writer thread waits on this
    data, _ = jpeg(0)
    for i in range(200):
        w.frame(i, data, i)
        w.force([i], [i], [0], [0.0])
    assert w.backlog_bytes >= 200 * len(data)
    gate.set()
    w.close()
    with RecordingReader(w.path) as r:
        assert r.message_count("frames") == 200 and len(r.force()) == 200


class _Blocking:
    """A stand-in for the flush-done event whose set() blocks until released."""

    def __init__(self, gate: threading.Event) -> None:
        self.gate = gate

    def set(self) -> None:
        self.gate.wait(10)


def test_drops_frames_beyond_backlog_limit_and_says_so(tmp_path):
    data, _ = jpeg(0)
    w = RecordingWriter(tmp_path / "d.mcap", max_backlog_bytes=len(data) * 5)
    gate = threading.Event()
    w._queue.put(("flush", _Blocking(gate), 0))
    for i in range(20):
        w.frame(i, data, i)
        w.force([i], [i], [0], [0.0])
    gate.set()
    w.close()
    assert w.frames_dropped == 15
    with RecordingReader(w.path) as r:
        assert r.message_count("frames") == 5
        assert len(r.force()) == 20  # force is never dropped
        assert r.metadata["writer"]["frames_dropped"] == "15"


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda w: w.force([1, 2], [1], [1, 2], [0.0, 0.0]), "seq has shape"),
        (lambda w: w.rod(1, np.zeros((2, 4)), np.zeros(4, bool), 0.0), r"expected \(3, k\)"),
        (lambda w: w.rod(1, np.zeros((3, 4)), np.zeros(3, bool), 0.0), "contact has shape"),
        (lambda w: w.event(1, "explosion"), "event kind 'explosion'"),
    ],
)
def test_bad_calls_are_one_line_errors(tmp_path, call, message):
    with RecordingWriter(tmp_path / "e.mcap") as w, pytest.raises(RecordingError, match=message):
        call(w)


def test_bad_writer_options(tmp_path):
    with pytest.raises(RecordingError, match="flush_interval_s = 1.0"):
        RecordingWriter(tmp_path / "a.mcap", flush_interval_s=1.0)
    with pytest.raises(RecordingError, match="overwrite = 'yes'"):
        RecordingWriter(tmp_path / "b.mcap", overwrite="yes")  # type: ignore[arg-type]
    with pytest.raises(RecordingError, match="does not exist"):
        RecordingWriter(tmp_path / "no" / "c.mcap")


def test_nan_event_value_and_empty_channels(tmp_path):
    with RecordingWriter(tmp_path / "n.mcap") as w:
        w.event(5, "note", "operator: rod slipped")
    with RecordingReader(w.path) as r:
        (ev,) = r.events()
        assert math.isnan(ev.value) and ev.text == "operator: rod slipped"
        assert len(r.force()) == 0 and len(r.injector()) == 0
        assert list(r.frames()) == [] and list(r.rods()) == []
