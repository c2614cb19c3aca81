"""The rig's exception tree (every one a `LockupError`: the CLI prints it as one line and
exits 1, the work failed; an invalid rig.toml is a `sim.errors.ConfigError`, exit 2).

RigError                 base of everything the rig raises
+-- DeviceError          a device answered wrongly, or not at all
|   +-- LinkLost         the serial link ended (EOF, unplugged) or stalled
|   +-- GrblAlarm        the controller raised ALARM:N (code and GRBL's meaning)
|   +-- GrblCommandError the controller rejected a line with error:N
+-- SafetyStop           the protocol stopped the motors for a safety reason
"""

from __future__ import annotations

from sim.errors import LockupError

# GRBL 1.1's own alarm and error tables (grbl/doc/csv/{alarm,error}_codes_en_US.csv).
GRBL_ALARMS: dict[int, str] = {
    1: "Hard limit triggered; machine position is likely lost, re-homing is recommended",
    2: "Soft limit alarm: G-code motion target exceeds machine travel",
    3: "Reset while in motion; machine position is likely lost",
    4: "Probe fail: the probe is not in the expected initial state",
    5: "Probe fail: the probe did not contact the workpiece",
    6: "Homing fail: reset during active homing cycle",
    7: "Homing fail: safety door was opened during active homing cycle",
    8: "Homing fail: cycle failed to clear limit switch when pulling off",
    9: "Homing fail: could not find limit switch within search distance",
}

GRBL_ERRORS: dict[int, str] = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "Numeric value format is not valid or missing an expected value",
    3: "Grbl '$' system command was not recognized or supported",
    4: "Negative value received for an expected positive value",
    5: "Homing cycle is not enabled via settings",
    6: "Minimum step pulse time must be greater than 3 usec",
    7: "EEPROM read failed; reset and restored to default values",
    8: "Grbl '$' command cannot be used unless Grbl is IDLE",
    9: "G-code locked out during alarm or jog state",
    10: "Soft limits cannot be enabled without homing also enabled",
    11: "Max characters per line exceeded; line was not processed",
    12: "Grbl '$' setting value exceeds the maximum step rate supported",
    13: "Safety door detected as opened and door state initiated",
    14: "Build info or startup line exceeded EEPROM line length limit",
    15: "Jog target exceeds machine travel; command ignored",
    16: "Jog command with no '=' or contains prohibited g-code",
    17: "Laser mode requires PWM output",
    20: "Unsupported or invalid g-code command found in block",
    21: "More than one g-code command from same modal group found in block",
    22: "Feed rate has not yet been set or is undefined",
    23: "G-code command in block requires an integer value",
    24: "Two G-code commands that both require the use of the XYZ axis words were detected",
    25: "A G-code word was repeated in the block",
    26: "A G-code command implicitly or explicitly requires XYZ axis words, none were found",
    27: "N line number value is not within the valid range of 1 - 9,999,999",
    28: "A G-code command was sent, but is missing some required P or L value words",
    29: "Grbl supports six work coordinate systems G54-G59; G59.1-G59.3 are not supported",
    30: "The G53 G-code command requires either a G0 seek or G1 feed motion mode",
    31: "There are unused axis words in the block and G80 motion mode cancel is active",
    32: "A G2 or G3 arc was commanded but there are no XYZ axis words to trace the arc",
    33: "The motion command has an invalid target",
    34: "A G2 or G3 arc, traced with the radius definition, had a mathematical error",
    35: "A G2 or G3 arc, traced with the offset definition, is missing the IJK offset word",
    36: "There are unused, leftover G-code words that aren't used by any command in the block",
    37: "The G43.1 dynamic tool length offset command cannot apply an offset to an unconfigured axis",
    38: "Tool number greater than max supported value",
}


class RigError(LockupError):
    """Base of the rig's errors; the message is one line."""


class DeviceError(RigError):
    """A device is missing, speaks the wrong protocol, or answered unexpectedly."""


class LinkLost(DeviceError):
    """A serial link ended (EOF, unplugged port) or stopped streaming."""


class GrblAlarm(DeviceError):
    """GRBL entered its Alarm state; `code` is GRBL's alarm number."""

    def __init__(self, code: int) -> None:
        self.code = code
        self.meaning = GRBL_ALARMS.get(code, "unknown alarm")
        super().__init__(f"injector controller ALARM:{code}: {self.meaning}")


class GrblCommandError(DeviceError):
    """GRBL answered a line with error:N; `code` is GRBL's error number."""

    def __init__(self, code: int, line: str) -> None:
        self.code = code
        self.line = line
        self.meaning = GRBL_ERRORS.get(code, "unknown error")
        super().__init__(f"injector controller rejected {line!r}: error:{code}: {self.meaning}")


class SafetyStop(RigError):
    """The motors were stopped for a safety reason (force limit, lost link, alarm, Ctrl-C)."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)
