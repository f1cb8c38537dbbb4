from amod.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class RequestEventKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    REQUEST_EVENT_KIND_UNSPECIFIED: _ClassVar[RequestEventKind]
    REQUEST_EVENT_KIND_ISSUED: _ClassVar[RequestEventKind]
    REQUEST_EVENT_KIND_MATCHED: _ClassVar[RequestEventKind]
    REQUEST_EVENT_KIND_PICKED_UP: _ClassVar[RequestEventKind]
    REQUEST_EVENT_KIND_CANCELLED: _ClassVar[RequestEventKind]
REQUEST_EVENT_KIND_UNSPECIFIED: RequestEventKind
REQUEST_EVENT_KIND_ISSUED: RequestEventKind
REQUEST_EVENT_KIND_MATCHED: RequestEventKind
REQUEST_EVENT_KIND_PICKED_UP: RequestEventKind
REQUEST_EVENT_KIND_CANCELLED: RequestEventKind

class VehicleState(_message.Message):
    __slots__ = ("id", "node", "next_node", "eta_s", "status", "newly_empty", "target_node")
    ID_FIELD_NUMBER: _ClassVar[int]
    NODE_FIELD_NUMBER: _ClassVar[int]
    NEXT_NODE_FIELD_NUMBER: _ClassVar[int]
    ETA_S_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    NEWLY_EMPTY_FIELD_NUMBER: _ClassVar[int]
    TARGET_NODE_FIELD_NUMBER: _ClassVar[int]
    id: int
    node: int
    next_node: int
    eta_s: float
    status: _common_pb2.VehicleStatus
    newly_empty: bool
    target_node: int
    def __init__(self, id: _Optional[int] = ..., node: _Optional[int] = ..., next_node: _Optional[int] = ..., eta_s: _Optional[float] = ..., status: _Optional[_Union[_common_pb2.VehicleStatus, str]] = ..., newly_empty: _Optional[bool] = ..., target_node: _Optional[int] = ...) -> None: ...

class RegionVehicles(_message.Message):
    __slots__ = ("tick_seq", "region", "vehicles", "epoch", "fleet_size")
    TICK_SEQ_FIELD_NUMBER: _ClassVar[int]
    REGION_FIELD_NUMBER: _ClassVar[int]
    VEHICLES_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    FLEET_SIZE_FIELD_NUMBER: _ClassVar[int]
    tick_seq: int
    region: int
    vehicles: _containers.RepeatedCompositeFieldContainer[VehicleState]
    epoch: int
    fleet_size: int
    def __init__(self, tick_seq: _Optional[int] = ..., region: _Optional[int] = ..., vehicles: _Optional[_Iterable[_Union[VehicleState, _Mapping]]] = ..., epoch: _Optional[int] = ..., fleet_size: _Optional[int] = ...) -> None: ...

class RequestEvent(_message.Message):
    __slots__ = ("request_id", "kind", "origin", "destination", "issue_time_ms", "vehicle_id")
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    ORIGIN_FIELD_NUMBER: _ClassVar[int]
    DESTINATION_FIELD_NUMBER: _ClassVar[int]
    ISSUE_TIME_MS_FIELD_NUMBER: _ClassVar[int]
    VEHICLE_ID_FIELD_NUMBER: _ClassVar[int]
    request_id: int
    kind: RequestEventKind
    origin: int
    destination: int
    issue_time_ms: int
    vehicle_id: int
    def __init__(self, request_id: _Optional[int] = ..., kind: _Optional[_Union[RequestEventKind, str]] = ..., origin: _Optional[int] = ..., destination: _Optional[int] = ..., issue_time_ms: _Optional[int] = ..., vehicle_id: _Optional[int] = ...) -> None: ...

class RequestEvents(_message.Message):
    __slots__ = ("tick_seq", "events", "epoch")
    TICK_SEQ_FIELD_NUMBER: _ClassVar[int]
    EVENTS_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    tick_seq: int
    events: _containers.RepeatedCompositeFieldContainer[RequestEvent]
    epoch: int
    def __init__(self, tick_seq: _Optional[int] = ..., events: _Optional[_Iterable[_Union[RequestEvent, _Mapping]]] = ..., epoch: _Optional[int] = ...) -> None: ...
