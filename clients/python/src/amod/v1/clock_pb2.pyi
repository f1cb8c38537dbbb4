from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from typing import ClassVar as _ClassVar, Optional as _Optional

DESCRIPTOR: _descriptor.FileDescriptor

class Tick(_message.Message):
    __slots__ = ("seq", "sim_time_ms", "lower_due", "upper_due", "upper_step", "run_seed", "lockstep", "warmup", "epoch", "last")
    SEQ_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_MS_FIELD_NUMBER: _ClassVar[int]
    LOWER_DUE_FIELD_NUMBER: _ClassVar[int]
    UPPER_DUE_FIELD_NUMBER: _ClassVar[int]
    UPPER_STEP_FIELD_NUMBER: _ClassVar[int]
    RUN_SEED_FIELD_NUMBER: _ClassVar[int]
    LOCKSTEP_FIELD_NUMBER: _ClassVar[int]
    WARMUP_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    LAST_FIELD_NUMBER: _ClassVar[int]
    seq: int
    sim_time_ms: int
    lower_due: bool
    upper_due: bool
    upper_step: int
    run_seed: int
    lockstep: bool
    warmup: bool
    epoch: int
    last: bool
    def __init__(self, seq: _Optional[int] = ..., sim_time_ms: _Optional[int] = ..., lower_due: _Optional[bool] = ..., upper_due: _Optional[bool] = ..., upper_step: _Optional[int] = ..., run_seed: _Optional[int] = ..., lockstep: _Optional[bool] = ..., warmup: _Optional[bool] = ..., epoch: _Optional[int] = ..., last: _Optional[bool] = ...) -> None: ...
