from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable
from typing import ClassVar as _ClassVar, Optional as _Optional

DESCRIPTOR: _descriptor.FileDescriptor

class ForceBatch(_message.Message):
    __slots__ = ("t_ns", "seq", "counts", "force_n")
    T_NS_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    COUNTS_FIELD_NUMBER: _ClassVar[int]
    FORCE_N_FIELD_NUMBER: _ClassVar[int]
    t_ns: _containers.RepeatedScalarFieldContainer[int]
    seq: _containers.RepeatedScalarFieldContainer[int]
    counts: _containers.RepeatedScalarFieldContainer[int]
    force_n: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, t_ns: _Optional[_Iterable[int]] = ..., seq: _Optional[_Iterable[int]] = ..., counts: _Optional[_Iterable[int]] = ..., force_n: _Optional[_Iterable[float]] = ...) -> None: ...

class InjectorState(_message.Message):
    __slots__ = ("t_ns", "commanded_speed_m_s", "slave_position_m", "master_position_m", "state", "injected_length_m")
    T_NS_FIELD_NUMBER: _ClassVar[int]
    COMMANDED_SPEED_M_S_FIELD_NUMBER: _ClassVar[int]
    SLAVE_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MASTER_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    INJECTED_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    t_ns: int
    commanded_speed_m_s: float
    slave_position_m: float
    master_position_m: float
    state: str
    injected_length_m: float
    def __init__(self, t_ns: _Optional[int] = ..., commanded_speed_m_s: _Optional[float] = ..., slave_position_m: _Optional[float] = ..., master_position_m: _Optional[float] = ..., state: _Optional[str] = ..., injected_length_m: _Optional[float] = ...) -> None: ...

class RodShape(_message.Message):
    __slots__ = ("t_ns", "injected_length_m", "x_m", "y_m", "z_m", "contact")
    T_NS_FIELD_NUMBER: _ClassVar[int]
    INJECTED_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    Z_M_FIELD_NUMBER: _ClassVar[int]
    CONTACT_FIELD_NUMBER: _ClassVar[int]
    t_ns: int
    injected_length_m: float
    x_m: _containers.RepeatedScalarFieldContainer[float]
    y_m: _containers.RepeatedScalarFieldContainer[float]
    z_m: _containers.RepeatedScalarFieldContainer[float]
    contact: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, t_ns: _Optional[int] = ..., injected_length_m: _Optional[float] = ..., x_m: _Optional[_Iterable[float]] = ..., y_m: _Optional[_Iterable[float]] = ..., z_m: _Optional[_Iterable[float]] = ..., contact: _Optional[_Iterable[bool]] = ...) -> None: ...

class Event(_message.Message):
    __slots__ = ("t_ns", "kind", "text", "value", "run")
    T_NS_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    TEXT_FIELD_NUMBER: _ClassVar[int]
    VALUE_FIELD_NUMBER: _ClassVar[int]
    RUN_FIELD_NUMBER: _ClassVar[int]
    t_ns: int
    kind: str
    text: str
    value: float
    run: int
    def __init__(self, t_ns: _Optional[int] = ..., kind: _Optional[str] = ..., text: _Optional[str] = ..., value: _Optional[float] = ..., run: _Optional[int] = ...) -> None: ...
