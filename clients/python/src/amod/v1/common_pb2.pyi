from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from typing import ClassVar as _ClassVar

DESCRIPTOR: _descriptor.FileDescriptor

class VehicleStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    VEHICLE_STATUS_UNSPECIFIED: _ClassVar[VehicleStatus]
    VEHICLE_STATUS_IDLE: _ClassVar[VehicleStatus]
    VEHICLE_STATUS_RELOCATING: _ClassVar[VehicleStatus]
    VEHICLE_STATUS_TO_PICKUP: _ClassVar[VehicleStatus]
    VEHICLE_STATUS_OCCUPIED: _ClassVar[VehicleStatus]

class TargetReason(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TARGET_REASON_UNSPECIFIED: _ClassVar[TargetReason]
    TARGET_REASON_RELOCATE: _ClassVar[TargetReason]
    TARGET_REASON_COVERAGE: _ClassVar[TargetReason]
    TARGET_REASON_LP: _ClassVar[TargetReason]
    TARGET_REASON_STAY: _ClassVar[TargetReason]
VEHICLE_STATUS_UNSPECIFIED: VehicleStatus
VEHICLE_STATUS_IDLE: VehicleStatus
VEHICLE_STATUS_RELOCATING: VehicleStatus
VEHICLE_STATUS_TO_PICKUP: VehicleStatus
VEHICLE_STATUS_OCCUPIED: VehicleStatus
TARGET_REASON_UNSPECIFIED: TargetReason
TARGET_REASON_RELOCATE: TargetReason
TARGET_REASON_COVERAGE: TargetReason
TARGET_REASON_LP: TargetReason
TARGET_REASON_STAY: TargetReason
