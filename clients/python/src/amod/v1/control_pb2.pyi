from amod.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SolverStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SOLVER_STATUS_UNSPECIFIED: _ClassVar[SolverStatus]
    SOLVER_STATUS_SOLVED: _ClassVar[SolverStatus]
    SOLVER_STATUS_ALMOST_SOLVED: _ClassVar[SolverStatus]
    SOLVER_STATUS_INFEASIBLE: _ClassVar[SolverStatus]
    SOLVER_STATUS_TIME_LIMIT: _ClassVar[SolverStatus]
    SOLVER_STATUS_FAILED: _ClassVar[SolverStatus]
SOLVER_STATUS_UNSPECIFIED: SolverStatus
SOLVER_STATUS_SOLVED: SolverStatus
SOLVER_STATUS_ALMOST_SOLVED: SolverStatus
SOLVER_STATUS_INFEASIBLE: SolverStatus
SOLVER_STATUS_TIME_LIMIT: SolverStatus
SOLVER_STATUS_FAILED: SolverStatus

class RegionReport(_message.Message):
    __slots__ = ("step", "region", "empty_vehicles", "requests_from", "requests_to", "answered", "epoch")
    STEP_FIELD_NUMBER: _ClassVar[int]
    REGION_FIELD_NUMBER: _ClassVar[int]
    EMPTY_VEHICLES_FIELD_NUMBER: _ClassVar[int]
    REQUESTS_FROM_FIELD_NUMBER: _ClassVar[int]
    REQUESTS_TO_FIELD_NUMBER: _ClassVar[int]
    ANSWERED_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    step: int
    region: int
    empty_vehicles: int
    requests_from: int
    requests_to: int
    answered: int
    epoch: int
    def __init__(self, step: _Optional[int] = ..., region: _Optional[int] = ..., empty_vehicles: _Optional[int] = ..., requests_from: _Optional[int] = ..., requests_to: _Optional[int] = ..., answered: _Optional[int] = ..., epoch: _Optional[int] = ...) -> None: ...

class DemandForecast(_message.Message):
    __slots__ = ("step", "regions", "horizon", "requests_from", "requests_to", "epoch")
    STEP_FIELD_NUMBER: _ClassVar[int]
    REGIONS_FIELD_NUMBER: _ClassVar[int]
    HORIZON_FIELD_NUMBER: _ClassVar[int]
    REQUESTS_FROM_FIELD_NUMBER: _ClassVar[int]
    REQUESTS_TO_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    step: int
    regions: int
    horizon: int
    requests_from: _containers.RepeatedScalarFieldContainer[float]
    requests_to: _containers.RepeatedScalarFieldContainer[float]
    epoch: int
    def __init__(self, step: _Optional[int] = ..., regions: _Optional[int] = ..., horizon: _Optional[int] = ..., requests_from: _Optional[_Iterable[float]] = ..., requests_to: _Optional[_Iterable[float]] = ..., epoch: _Optional[int] = ...) -> None: ...

class TransferPlan(_message.Message):
    __slots__ = ("step", "regions", "transfers", "ratios", "status", "objective", "optimum", "solve_time_us", "epoch")
    STEP_FIELD_NUMBER: _ClassVar[int]
    REGIONS_FIELD_NUMBER: _ClassVar[int]
    TRANSFERS_FIELD_NUMBER: _ClassVar[int]
    RATIOS_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_FIELD_NUMBER: _ClassVar[int]
    OPTIMUM_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_US_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    step: int
    regions: int
    transfers: _containers.RepeatedScalarFieldContainer[float]
    ratios: _containers.RepeatedScalarFieldContainer[float]
    status: SolverStatus
    objective: float
    optimum: _containers.RepeatedScalarFieldContainer[float]
    solve_time_us: int
    epoch: int
    def __init__(self, step: _Optional[int] = ..., regions: _Optional[int] = ..., transfers: _Optional[_Iterable[float]] = ..., ratios: _Optional[_Iterable[float]] = ..., status: _Optional[_Union[SolverStatus, str]] = ..., objective: _Optional[float] = ..., optimum: _Optional[_Iterable[float]] = ..., solve_time_us: _Optional[int] = ..., epoch: _Optional[int] = ...) -> None: ...

class Target(_message.Message):
    __slots__ = ("vehicle_id", "node", "reason")
    VEHICLE_ID_FIELD_NUMBER: _ClassVar[int]
    NODE_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    vehicle_id: int
    node: int
    reason: _common_pb2.TargetReason
    def __init__(self, vehicle_id: _Optional[int] = ..., node: _Optional[int] = ..., reason: _Optional[_Union[_common_pb2.TargetReason, str]] = ...) -> None: ...

class TargetBatch(_message.Message):
    __slots__ = ("tick_seq", "region", "targets", "epoch")
    TICK_SEQ_FIELD_NUMBER: _ClassVar[int]
    REGION_FIELD_NUMBER: _ClassVar[int]
    TARGETS_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    tick_seq: int
    region: int
    targets: _containers.RepeatedCompositeFieldContainer[Target]
    epoch: int
    def __init__(self, tick_seq: _Optional[int] = ..., region: _Optional[int] = ..., targets: _Optional[_Iterable[_Union[Target, _Mapping]]] = ..., epoch: _Optional[int] = ...) -> None: ...

class RejectionCount(_message.Message):
    __slots__ = ("reason", "count")
    REASON_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    reason: str
    count: int
    def __init__(self, reason: _Optional[str] = ..., count: _Optional[int] = ...) -> None: ...

class RejectionCounts(_message.Message):
    __slots__ = ("epoch", "counts")
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    COUNTS_FIELD_NUMBER: _ClassVar[int]
    epoch: int
    counts: _containers.RepeatedCompositeFieldContainer[RejectionCount]
    def __init__(self, epoch: _Optional[int] = ..., counts: _Optional[_Iterable[_Union[RejectionCount, _Mapping]]] = ...) -> None: ...
