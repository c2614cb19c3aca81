"""Emulated devices that speak the real wire protocols, so tests exercise the real drivers.

`PtyPort` is one serial port (a pty pair) whose device end an emulator serves;
`GrblEmulator` and `DaqEmulator` run on it in threads, paced by the rig's
`Clock`; `EmulatedCamera` sits behind the camera interface. Each takes a
"physics" object so the virtual rig can drive them from the simulator:

    class Physics(Protocol):
        def force_n(self, t_ns: int, injected_length_m: float) -> float: ...
        def frame(self, t_ns: int, injected_length_m: float) -> np.ndarray | None: ...

with the injected length taken from the GRBL emulator's motion model.
"""

from rig.emulators.camera import EmulatedCamera
from rig.emulators.daq import DaqEmulator
from rig.emulators.grbl import GrblEmulator
from rig.emulators.physics import ForcePhysics, FramePhysics, TheoryPhysics
from rig.emulators.pty import PtyPort

__all__ = [
    "DaqEmulator",
    "EmulatedCamera",
    "ForcePhysics",
    "FramePhysics",
    "GrblEmulator",
    "PtyPort",
    "TheoryPhysics",
]
