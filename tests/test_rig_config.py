"""rig.toml: the example loads, fields are validated with one-line errors, calibration fits."""

from pathlib import Path

import numpy as np
import pytest

from rig.config import LoadCellCalibration, RigConfig, field_docs
from rig.errors import GRBL_ALARMS, GrblAlarm
from sim.errors import ConfigError

EXAMPLE = Path(__file__).parent.parent / "rig" / "examples" / "rig.toml"


def test_example_config_loads_and_documents_every_field():
    cfg = RigConfig.load(EXAMPLE)
    assert cfg.injector.port == "/dev/ttyACM0" and cfg.protocol.runs == 10
    assert cfg.case.pipe.inner_diameter_m == 12.0e-3
    text = EXAMPLE.read_text()
    for key in field_docs():
        assert key.split(".")[1] + " =" in text, key
    assert RigConfig.from_dict(cfg.to_dict()) == cfg


def test_case_from_a_file(tmp_path):
    (tmp_path / "c.toml").write_text("name = 'mine'\n[pipe]\ninner_diameter_m = 0.0185\n")
    (tmp_path / "rig.toml").write_text('case = "c.toml"\n[protocol]\nruns = 3\n')
    cfg = RigConfig.load(tmp_path / "rig.toml")
    assert cfg.case.name == "mine" and cfg.protocol.runs == 3


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"loadcell.force_limit_n": 5.0},
            "loadcell.force_limit_n = 5.0: allowed range (0, loadcell.capacity_n = 4.5]",
        ),
        ({"injector.max_speed_m_s": 0.3}, "injector.max_speed_m_s = 0.3: allowed range (0, 0.2]"),
        ({"protocol.runs": 0}, "protocol.runs = 0: allowed range [1, 1000]"),
        ({"injector.master_axis": "X"}, "must differ from injector.slave_axis"),
        ({"camera.view": "front"}, "camera.view = 'front': allowed values 'top', 'side'"),
        ({"loadcell.calibration": [[5, 0.0], [5, 1.0]]}, "the counts of the points must differ"),
        ({"protocol.colour": "red"}, "protocol.colour: unknown key"),
        (
            {"injector.max_speed_m_s": 0.05},
            "case injection.speed_m_s = 0.1: allowed range (0, injector.max_speed_m_s = 0.05]",
        ),
    ],
)
def test_bad_fields_give_one_line_errors(overrides, message):
    with pytest.raises(ConfigError) as info:
        RigConfig().with_overrides(overrides)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_multi_point_calibration_is_a_least_squares_line():
    cal = LoadCellCalibration(((1000, 0.0), (11000, 1.0), (21000, 2.002)))
    assert cal.gain_n_per_count == pytest.approx(1.0001e-4, rel=1e-3)
    assert cal.max_residual_n == pytest.approx(0.000667, rel=0.01)
    r = cal.to_newtons(np.array([1000, 11000, 21000])) - np.array([0.0, 1.0, 2.002])
    # A line through 3 equally spaced points: residuals a, -2a, a summing to zero.
    assert r.sum() == pytest.approx(0, abs=1e-12)
    assert r[1] == pytest.approx(-2 * r[0]) and r[0] == pytest.approx(r[2])
    assert abs(r[1]) == pytest.approx(cal.max_residual_n)
    assert cal.to_counts(1.0) == pytest.approx(11000, abs=10)


def test_alarm_messages_are_grbls():
    assert GrblAlarm(2).meaning == GRBL_ALARMS[2]
    assert str(GrblAlarm(42)) == "injector controller ALARM:42: unknown alarm"
