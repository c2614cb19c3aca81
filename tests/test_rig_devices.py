"""The per-device choice: each of injector, load cell and camera real, emulated or virtual,
in rig.toml and with --devices; a mixed rig runs the protocol."""

import pytest

from rig.cli import DEVICE_FACTORIES, _factory, parse_devices
from rig.clock import Clock
from rig.config import RigConfig
from rig.emulators.rig import open_chosen_devices
from rig.protocol import ProtocolRun, ScriptedOperator
from sim.errors import ConfigError
from sim.recording import RecordingReader


def test_parse_devices():
    assert parse_devices("emulated") == dict.fromkeys(
        ("injector", "loadcell", "camera"), "emulated"
    )
    assert parse_devices("rig") == dict.fromkeys(("injector", "loadcell", "camera"), "real")
    assert parse_devices("injector=real,camera=virtual") == {
        "injector": "real",
        "camera": "virtual",
    }
    for bad in ("injector", "injector=fake", "motor=real", "all"):
        with pytest.raises(ConfigError, match="--devices"):
            parse_devices(bad)


def test_rig_toml_chooses_per_device(tmp_path):
    (tmp_path / "rig.toml").write_text(
        '[injector]\ndevice = "emulated"\n[loadcell]\ndevice = "emulated"\n'
        '[camera]\ndevice = "real"\n'
    )
    cfg = RigConfig.load(tmp_path / "rig.toml")
    assert cfg.devices == {"injector": "emulated", "loadcell": "emulated", "camera": "real"}
    assert _factory(cfg) is DEVICE_FACTORIES["mixed"]
    assert _factory(cfg.with_overrides({"camera.enabled": False})) is DEVICE_FACTORIES["emulated"]
    assert _factory(RigConfig()) is DEVICE_FACTORIES["rig"]
    with pytest.raises(ConfigError, match=r"injector.device = 'fake'"):
        RigConfig().with_overrides({"injector.device": "fake"})


@pytest.mark.realtime
def test_a_mixed_rig_runs_the_protocol(tmp_path):
    """Emulated injector and camera with the closed-form load cell, built by the mixed path."""
    config = RigConfig().with_overrides(
        {
            "injector.device": "emulated",
            "loadcell.device": "emulated",
            "camera.device": "emulated",
            "protocol.runs": 1,
            "protocol.tare_s": 0.3,
            "protocol.settle_s": 0.1,
            "protocol.withdraw_speed_m_s": 0.2,
            "case.injection.speed_m_s": 0.2,
            "case.injection.target_length_m": 0.1,
            "loadcell.stall_distance_m": 0.05,
        }
    )
    devices = open_chosen_devices(config, Clock(speedup=2.0), camera_size_px=(160, 48))
    try:
        assert devices.kinds == {
            "injector": "emulated",
            "loadcell": "emulated",
            "camera": "emulated",
        }
        result = ProtocolRun(config, devices, ScriptedOperator(), tmp_path / "m.mcap").run()
    finally:
        devices.close()
    assert [o.stop_reason for o in result.runs] == ["target_reached"]
    with RecordingReader(result.path) as r:
        assert r.metadata["run"]["source"] == "emulated"
        assert len(list(r.frames(decode=False))) > 10


def test_speedup_is_refused_with_any_real_device(capsys):
    from sim.cli import main

    args = ["rig", "check", "--devices", "injector=emulated,loadcell=real", "--speedup", "3"]
    assert main(args) == 2
    assert "real hardware runs at 1 (loadcell, camera real" in capsys.readouterr().err
