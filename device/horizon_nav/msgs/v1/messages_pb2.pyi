from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class FailureKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    FAILURE_KIND_NONE: _ClassVar[FailureKind]
    FAILURE_KIND_STARS: _ClassVar[FailureKind]
    FAILURE_KIND_SLEW: _ClassVar[FailureKind]
    FAILURE_KIND_HORIZON: _ClassVar[FailureKind]
    FAILURE_KIND_SOLVE: _ClassVar[FailureKind]
    FAILURE_KIND_PRIOR: _ClassVar[FailureKind]
    FAILURE_KIND_CAMERA: _ClassVar[FailureKind]
    FAILURE_KIND_IMU: _ClassVar[FailureKind]
    FAILURE_KIND_STORAGE: _ClassVar[FailureKind]
    FAILURE_KIND_CANCELLED: _ClassVar[FailureKind]
    FAILURE_KIND_TIMEOUT: _ClassVar[FailureKind]
    FAILURE_KIND_INTERNAL: _ClassVar[FailureKind]

class CaptureState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CAPTURE_STATE_UNSPECIFIED: _ClassVar[CaptureState]
    CAPTURE_STATE_IDLE: _ClassVar[CaptureState]
    CAPTURE_STATE_STAR_EXPOSURE: _ClassVar[CaptureState]
    CAPTURE_STATE_STAR_SOLVE: _ClassVar[CaptureState]
    CAPTURE_STATE_SLEW: _ClassVar[CaptureState]
    CAPTURE_STATE_HORIZON_EXPOSURE: _ClassVar[CaptureState]
    CAPTURE_STATE_SOLVE: _ClassVar[CaptureState]
    CAPTURE_STATE_FIX: _ClassVar[CaptureState]
    CAPTURE_STATE_FAILED: _ClassVar[CaptureState]
    CAPTURE_STATE_WARMING: _ClassVar[CaptureState]
    CAPTURE_STATE_CALIBRATING: _ClassVar[CaptureState]

class ImageKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    IMAGE_KIND_UNSPECIFIED: _ClassVar[ImageKind]
    IMAGE_KIND_STAR: _ClassVar[ImageKind]
    IMAGE_KIND_HORIZON: _ClassVar[ImageKind]

class ImageEncoding(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    IMAGE_ENCODING_UNSPECIFIED: _ClassVar[ImageEncoding]
    IMAGE_ENCODING_PNG16: _ClassVar[ImageEncoding]
    IMAGE_ENCODING_JPEG: _ClassVar[ImageEncoding]
    IMAGE_ENCODING_PNG8: _ClassVar[ImageEncoding]

class IntegrityStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    INTEGRITY_STATUS_UNSPECIFIED: _ClassVar[IntegrityStatus]
    INTEGRITY_STATUS_OK: _ClassVar[IntegrityStatus]
    INTEGRITY_STATUS_AMBIGUOUS: _ClassVar[IntegrityStatus]
    INTEGRITY_STATUS_FAULT: _ClassVar[IntegrityStatus]

class DeviceStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DEVICE_STATUS_UNSPECIFIED: _ClassVar[DeviceStatus]
    DEVICE_STATUS_OK: _ClassVar[DeviceStatus]
    DEVICE_STATUS_DEGRADED: _ClassVar[DeviceStatus]
    DEVICE_STATUS_FAILED: _ClassVar[DeviceStatus]
    DEVICE_STATUS_ABSENT: _ClassVar[DeviceStatus]

class TimeSource(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TIME_SOURCE_UNSPECIFIED: _ClassVar[TimeSource]
    TIME_SOURCE_UNKNOWN: _ClassVar[TimeSource]
    TIME_SOURCE_NONE: _ClassVar[TimeSource]
    TIME_SOURCE_RTC: _ClassVar[TimeSource]
    TIME_SOURCE_GNSS: _ClassVar[TimeSource]
    TIME_SOURCE_GNSS_PPS: _ClassVar[TimeSource]
    TIME_SOURCE_NETWORK: _ClassVar[TimeSource]

class LogLevel(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    LOG_LEVEL_UNSPECIFIED: _ClassVar[LogLevel]
    LOG_LEVEL_DEBUG: _ClassVar[LogLevel]
    LOG_LEVEL_INFO: _ClassVar[LogLevel]
    LOG_LEVEL_WARNING: _ClassVar[LogLevel]
    LOG_LEVEL_ERROR: _ClassVar[LogLevel]
    LOG_LEVEL_CRITICAL: _ClassVar[LogLevel]

class CalibrationPhase(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CALIBRATION_PHASE_UNSPECIFIED: _ClassVar[CalibrationPhase]
    CALIBRATION_PHASE_POINT: _ClassVar[CalibrationPhase]
    CALIBRATION_PHASE_HOLD: _ClassVar[CalibrationPhase]
    CALIBRATION_PHASE_SOLVING: _ClassVar[CalibrationPhase]
    CALIBRATION_PHASE_DONE: _ClassVar[CalibrationPhase]
    CALIBRATION_PHASE_FAILED: _ClassVar[CalibrationPhase]
FAILURE_KIND_NONE: FailureKind
FAILURE_KIND_STARS: FailureKind
FAILURE_KIND_SLEW: FailureKind
FAILURE_KIND_HORIZON: FailureKind
FAILURE_KIND_SOLVE: FailureKind
FAILURE_KIND_PRIOR: FailureKind
FAILURE_KIND_CAMERA: FailureKind
FAILURE_KIND_IMU: FailureKind
FAILURE_KIND_STORAGE: FailureKind
FAILURE_KIND_CANCELLED: FailureKind
FAILURE_KIND_TIMEOUT: FailureKind
FAILURE_KIND_INTERNAL: FailureKind
CAPTURE_STATE_UNSPECIFIED: CaptureState
CAPTURE_STATE_IDLE: CaptureState
CAPTURE_STATE_STAR_EXPOSURE: CaptureState
CAPTURE_STATE_STAR_SOLVE: CaptureState
CAPTURE_STATE_SLEW: CaptureState
CAPTURE_STATE_HORIZON_EXPOSURE: CaptureState
CAPTURE_STATE_SOLVE: CaptureState
CAPTURE_STATE_FIX: CaptureState
CAPTURE_STATE_FAILED: CaptureState
CAPTURE_STATE_WARMING: CaptureState
CAPTURE_STATE_CALIBRATING: CaptureState
IMAGE_KIND_UNSPECIFIED: ImageKind
IMAGE_KIND_STAR: ImageKind
IMAGE_KIND_HORIZON: ImageKind
IMAGE_ENCODING_UNSPECIFIED: ImageEncoding
IMAGE_ENCODING_PNG16: ImageEncoding
IMAGE_ENCODING_JPEG: ImageEncoding
IMAGE_ENCODING_PNG8: ImageEncoding
INTEGRITY_STATUS_UNSPECIFIED: IntegrityStatus
INTEGRITY_STATUS_OK: IntegrityStatus
INTEGRITY_STATUS_AMBIGUOUS: IntegrityStatus
INTEGRITY_STATUS_FAULT: IntegrityStatus
DEVICE_STATUS_UNSPECIFIED: DeviceStatus
DEVICE_STATUS_OK: DeviceStatus
DEVICE_STATUS_DEGRADED: DeviceStatus
DEVICE_STATUS_FAILED: DeviceStatus
DEVICE_STATUS_ABSENT: DeviceStatus
TIME_SOURCE_UNSPECIFIED: TimeSource
TIME_SOURCE_UNKNOWN: TimeSource
TIME_SOURCE_NONE: TimeSource
TIME_SOURCE_RTC: TimeSource
TIME_SOURCE_GNSS: TimeSource
TIME_SOURCE_GNSS_PPS: TimeSource
TIME_SOURCE_NETWORK: TimeSource
LOG_LEVEL_UNSPECIFIED: LogLevel
LOG_LEVEL_DEBUG: LogLevel
LOG_LEVEL_INFO: LogLevel
LOG_LEVEL_WARNING: LogLevel
LOG_LEVEL_ERROR: LogLevel
LOG_LEVEL_CRITICAL: LogLevel
CALIBRATION_PHASE_UNSPECIFIED: CalibrationPhase
CALIBRATION_PHASE_POINT: CalibrationPhase
CALIBRATION_PHASE_HOLD: CalibrationPhase
CALIBRATION_PHASE_SOLVING: CalibrationPhase
CALIBRATION_PHASE_DONE: CalibrationPhase
CALIBRATION_PHASE_FAILED: CalibrationPhase

class Header(_message.Message):
    __slots__ = ("device_id", "seq", "t_ns")
    DEVICE_ID_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    device_id: str
    seq: int
    t_ns: int
    def __init__(self, device_id: _Optional[str] = ..., seq: _Optional[int] = ..., t_ns: _Optional[int] = ...) -> None: ...

class WarmUp(_message.Message):
    __slots__ = ("step", "steps", "what", "press_queued")
    STEP_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    WHAT_FIELD_NUMBER: _ClassVar[int]
    PRESS_QUEUED_FIELD_NUMBER: _ClassVar[int]
    step: int
    steps: int
    what: str
    press_queued: bool
    def __init__(self, step: _Optional[int] = ..., steps: _Optional[int] = ..., what: _Optional[str] = ..., press_queued: _Optional[bool] = ...) -> None: ...

class Exposure(_message.Message):
    __slots__ = ("exposure_s", "gain", "start_t_ns")
    EXPOSURE_S_FIELD_NUMBER: _ClassVar[int]
    GAIN_FIELD_NUMBER: _ClassVar[int]
    START_T_NS_FIELD_NUMBER: _ClassVar[int]
    exposure_s: float
    gain: float
    start_t_ns: int
    def __init__(self, exposure_s: _Optional[float] = ..., gain: _Optional[float] = ..., start_t_ns: _Optional[int] = ...) -> None: ...

class State(_message.Message):
    __slots__ = ("header", "state", "message", "since_t_ns", "exposure", "stars_matched", "remaining_s", "attempt", "bundle_id", "request_id", "failure", "guidance", "warm_up")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    SINCE_T_NS_FIELD_NUMBER: _ClassVar[int]
    EXPOSURE_FIELD_NUMBER: _ClassVar[int]
    STARS_MATCHED_FIELD_NUMBER: _ClassVar[int]
    REMAINING_S_FIELD_NUMBER: _ClassVar[int]
    ATTEMPT_FIELD_NUMBER: _ClassVar[int]
    BUNDLE_ID_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    FAILURE_FIELD_NUMBER: _ClassVar[int]
    GUIDANCE_FIELD_NUMBER: _ClassVar[int]
    WARM_UP_FIELD_NUMBER: _ClassVar[int]
    header: Header
    state: CaptureState
    message: str
    since_t_ns: int
    exposure: Exposure
    stars_matched: int
    remaining_s: float
    attempt: int
    bundle_id: str
    request_id: str
    failure: FailureKind
    guidance: Guidance
    warm_up: WarmUp
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., state: _Optional[_Union[CaptureState, str]] = ..., message: _Optional[str] = ..., since_t_ns: _Optional[int] = ..., exposure: _Optional[_Union[Exposure, _Mapping]] = ..., stars_matched: _Optional[int] = ..., remaining_s: _Optional[float] = ..., attempt: _Optional[int] = ..., bundle_id: _Optional[str] = ..., request_id: _Optional[str] = ..., failure: _Optional[_Union[FailureKind, str]] = ..., guidance: _Optional[_Union[Guidance, _Mapping]] = ..., warm_up: _Optional[_Union[WarmUp, _Mapping]] = ...) -> None: ...

class Guidance(_message.Message):
    __slots__ = ("delta_azimuth_deg", "delta_elevation_deg", "too_fast", "target_azimuth_deg", "azimuth_deg", "elevation_deg", "roll_deg")
    DELTA_AZIMUTH_DEG_FIELD_NUMBER: _ClassVar[int]
    DELTA_ELEVATION_DEG_FIELD_NUMBER: _ClassVar[int]
    TOO_FAST_FIELD_NUMBER: _ClassVar[int]
    TARGET_AZIMUTH_DEG_FIELD_NUMBER: _ClassVar[int]
    AZIMUTH_DEG_FIELD_NUMBER: _ClassVar[int]
    ELEVATION_DEG_FIELD_NUMBER: _ClassVar[int]
    ROLL_DEG_FIELD_NUMBER: _ClassVar[int]
    delta_azimuth_deg: float
    delta_elevation_deg: float
    too_fast: bool
    target_azimuth_deg: float
    azimuth_deg: float
    elevation_deg: float
    roll_deg: float
    def __init__(self, delta_azimuth_deg: _Optional[float] = ..., delta_elevation_deg: _Optional[float] = ..., too_fast: _Optional[bool] = ..., target_azimuth_deg: _Optional[float] = ..., azimuth_deg: _Optional[float] = ..., elevation_deg: _Optional[float] = ..., roll_deg: _Optional[float] = ...) -> None: ...

class ImuBatch(_message.Message):
    __slots__ = ("header", "sensor", "t_ns", "gyro_rad_s", "accel_m_s2")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    SENSOR_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    GYRO_RAD_S_FIELD_NUMBER: _ClassVar[int]
    ACCEL_M_S2_FIELD_NUMBER: _ClassVar[int]
    header: Header
    sensor: str
    t_ns: _containers.RepeatedScalarFieldContainer[int]
    gyro_rad_s: _containers.RepeatedScalarFieldContainer[float]
    accel_m_s2: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., sensor: _Optional[str] = ..., t_ns: _Optional[_Iterable[int]] = ..., gyro_rad_s: _Optional[_Iterable[float]] = ..., accel_m_s2: _Optional[_Iterable[float]] = ...) -> None: ...

class Thumbnail(_message.Message):
    __slots__ = ("encoding", "data", "width_px", "height_px")
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    WIDTH_PX_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_PX_FIELD_NUMBER: _ClassVar[int]
    encoding: ImageEncoding
    data: bytes
    width_px: int
    height_px: int
    def __init__(self, encoding: _Optional[_Union[ImageEncoding, str]] = ..., data: _Optional[bytes] = ..., width_px: _Optional[int] = ..., height_px: _Optional[int] = ...) -> None: ...

class Image(_message.Message):
    __slots__ = ("header", "kind", "encoding", "data", "width_px", "height_px", "bit_depth", "t_ns", "exposure_s", "gain", "saturated_dn", "bundle_id", "thumbnail")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    WIDTH_PX_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_PX_FIELD_NUMBER: _ClassVar[int]
    BIT_DEPTH_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    EXPOSURE_S_FIELD_NUMBER: _ClassVar[int]
    GAIN_FIELD_NUMBER: _ClassVar[int]
    SATURATED_DN_FIELD_NUMBER: _ClassVar[int]
    BUNDLE_ID_FIELD_NUMBER: _ClassVar[int]
    THUMBNAIL_FIELD_NUMBER: _ClassVar[int]
    header: Header
    kind: ImageKind
    encoding: ImageEncoding
    data: bytes
    width_px: int
    height_px: int
    bit_depth: int
    t_ns: int
    exposure_s: float
    gain: float
    saturated_dn: int
    bundle_id: str
    thumbnail: Thumbnail
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., kind: _Optional[_Union[ImageKind, str]] = ..., encoding: _Optional[_Union[ImageEncoding, str]] = ..., data: _Optional[bytes] = ..., width_px: _Optional[int] = ..., height_px: _Optional[int] = ..., bit_depth: _Optional[int] = ..., t_ns: _Optional[int] = ..., exposure_s: _Optional[float] = ..., gain: _Optional[float] = ..., saturated_dn: _Optional[int] = ..., bundle_id: _Optional[str] = ..., thumbnail: _Optional[_Union[Thumbnail, _Mapping]] = ...) -> None: ...

class HorizonPoints(_message.Message):
    __slots__ = ("header", "bundle_id", "t_ns", "observed_uv_px", "sigma_px", "predicted_uv_px", "residual_px")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    BUNDLE_ID_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    OBSERVED_UV_PX_FIELD_NUMBER: _ClassVar[int]
    SIGMA_PX_FIELD_NUMBER: _ClassVar[int]
    PREDICTED_UV_PX_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_PX_FIELD_NUMBER: _ClassVar[int]
    header: Header
    bundle_id: str
    t_ns: int
    observed_uv_px: _containers.RepeatedScalarFieldContainer[float]
    sigma_px: _containers.RepeatedScalarFieldContainer[float]
    predicted_uv_px: _containers.RepeatedScalarFieldContainer[float]
    residual_px: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., bundle_id: _Optional[str] = ..., t_ns: _Optional[int] = ..., observed_uv_px: _Optional[_Iterable[float]] = ..., sigma_px: _Optional[_Iterable[float]] = ..., predicted_uv_px: _Optional[_Iterable[float]] = ..., residual_px: _Optional[_Iterable[float]] = ...) -> None: ...

class StageElapsed(_message.Message):
    __slots__ = ("stage", "elapsed_s")
    STAGE_FIELD_NUMBER: _ClassVar[int]
    ELAPSED_S_FIELD_NUMBER: _ClassVar[int]
    stage: str
    elapsed_s: float
    def __init__(self, stage: _Optional[str] = ..., elapsed_s: _Optional[float] = ...) -> None: ...

class TruthError(_message.Message):
    __slots__ = ("horizontal_m", "vertical_m", "truth_position_body_m")
    HORIZONTAL_M_FIELD_NUMBER: _ClassVar[int]
    VERTICAL_M_FIELD_NUMBER: _ClassVar[int]
    TRUTH_POSITION_BODY_M_FIELD_NUMBER: _ClassVar[int]
    horizontal_m: float
    vertical_m: float
    truth_position_body_m: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, horizontal_m: _Optional[float] = ..., vertical_m: _Optional[float] = ..., truth_position_body_m: _Optional[_Iterable[float]] = ...) -> None: ...

class Fix(_message.Message):
    __slots__ = ("header", "ok", "reason", "failure", "t_ns", "lat_deg", "lon_deg", "height_m", "position_body_m", "covariance_enu_m2", "method", "elapsed", "bundle_id", "request_id", "stars_matched", "horizon_points", "rms_px", "truth_error", "r_cam_from_body", "camera", "integrity")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    OK_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    FAILURE_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    LAT_DEG_FIELD_NUMBER: _ClassVar[int]
    LON_DEG_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    POSITION_BODY_M_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_ENU_M2_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    ELAPSED_FIELD_NUMBER: _ClassVar[int]
    BUNDLE_ID_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    STARS_MATCHED_FIELD_NUMBER: _ClassVar[int]
    HORIZON_POINTS_FIELD_NUMBER: _ClassVar[int]
    RMS_PX_FIELD_NUMBER: _ClassVar[int]
    TRUTH_ERROR_FIELD_NUMBER: _ClassVar[int]
    R_CAM_FROM_BODY_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    INTEGRITY_FIELD_NUMBER: _ClassVar[int]
    header: Header
    ok: bool
    reason: str
    failure: FailureKind
    t_ns: int
    lat_deg: float
    lon_deg: float
    height_m: float
    position_body_m: _containers.RepeatedScalarFieldContainer[float]
    covariance_enu_m2: _containers.RepeatedScalarFieldContainer[float]
    method: str
    elapsed: _containers.RepeatedCompositeFieldContainer[StageElapsed]
    bundle_id: str
    request_id: str
    stars_matched: int
    horizon_points: int
    rms_px: float
    truth_error: TruthError
    r_cam_from_body: _containers.RepeatedScalarFieldContainer[float]
    camera: PinholeIntrinsics
    integrity: Integrity
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., ok: _Optional[bool] = ..., reason: _Optional[str] = ..., failure: _Optional[_Union[FailureKind, str]] = ..., t_ns: _Optional[int] = ..., lat_deg: _Optional[float] = ..., lon_deg: _Optional[float] = ..., height_m: _Optional[float] = ..., position_body_m: _Optional[_Iterable[float]] = ..., covariance_enu_m2: _Optional[_Iterable[float]] = ..., method: _Optional[str] = ..., elapsed: _Optional[_Iterable[_Union[StageElapsed, _Mapping]]] = ..., bundle_id: _Optional[str] = ..., request_id: _Optional[str] = ..., stars_matched: _Optional[int] = ..., horizon_points: _Optional[int] = ..., rms_px: _Optional[float] = ..., truth_error: _Optional[_Union[TruthError, _Mapping]] = ..., r_cam_from_body: _Optional[_Iterable[float]] = ..., camera: _Optional[_Union[PinholeIntrinsics, _Mapping]] = ..., integrity: _Optional[_Union[Integrity, _Mapping]] = ...) -> None: ...

class Hypothesis(_message.Message):
    __slots__ = ("lat_deg", "lon_deg", "cost", "covariance_enu_m2")
    LAT_DEG_FIELD_NUMBER: _ClassVar[int]
    LON_DEG_FIELD_NUMBER: _ClassVar[int]
    COST_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_ENU_M2_FIELD_NUMBER: _ClassVar[int]
    lat_deg: float
    lon_deg: float
    cost: float
    covariance_enu_m2: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, lat_deg: _Optional[float] = ..., lon_deg: _Optional[float] = ..., cost: _Optional[float] = ..., covariance_enu_m2: _Optional[_Iterable[float]] = ...) -> None: ...

class Integrity(_message.Message):
    __slots__ = ("status", "hpl_m", "integrity_risk", "test_statistic", "threshold", "dof", "reason", "hypotheses", "fault", "hidden_fraction")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    HPL_M_FIELD_NUMBER: _ClassVar[int]
    INTEGRITY_RISK_FIELD_NUMBER: _ClassVar[int]
    TEST_STATISTIC_FIELD_NUMBER: _ClassVar[int]
    THRESHOLD_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    HYPOTHESES_FIELD_NUMBER: _ClassVar[int]
    FAULT_FIELD_NUMBER: _ClassVar[int]
    HIDDEN_FRACTION_FIELD_NUMBER: _ClassVar[int]
    status: IntegrityStatus
    hpl_m: float
    integrity_risk: float
    test_statistic: float
    threshold: float
    dof: int
    reason: str
    hypotheses: _containers.RepeatedCompositeFieldContainer[Hypothesis]
    fault: str
    hidden_fraction: float
    def __init__(self, status: _Optional[_Union[IntegrityStatus, str]] = ..., hpl_m: _Optional[float] = ..., integrity_risk: _Optional[float] = ..., test_statistic: _Optional[float] = ..., threshold: _Optional[float] = ..., dof: _Optional[int] = ..., reason: _Optional[str] = ..., hypotheses: _Optional[_Iterable[_Union[Hypothesis, _Mapping]]] = ..., fault: _Optional[str] = ..., hidden_fraction: _Optional[float] = ...) -> None: ...

class PinholeIntrinsics(_message.Message):
    __slots__ = ("fx_px", "fy_px", "cx_px", "cy_px", "width_px", "height_px")
    FX_PX_FIELD_NUMBER: _ClassVar[int]
    FY_PX_FIELD_NUMBER: _ClassVar[int]
    CX_PX_FIELD_NUMBER: _ClassVar[int]
    CY_PX_FIELD_NUMBER: _ClassVar[int]
    WIDTH_PX_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_PX_FIELD_NUMBER: _ClassVar[int]
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    def __init__(self, fx_px: _Optional[float] = ..., fy_px: _Optional[float] = ..., cx_px: _Optional[float] = ..., cy_px: _Optional[float] = ..., width_px: _Optional[int] = ..., height_px: _Optional[int] = ...) -> None: ...

class Track(_message.Message):
    __slots__ = ("header", "t_ns", "position_body_m", "velocity_body_m_s", "covariance_si", "lat_deg", "lon_deg", "height_m", "fixes_accepted", "fixes_rejected", "last_nis", "last_gate", "last_accepted", "last_reset", "last_reason")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    POSITION_BODY_M_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_BODY_M_S_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_SI_FIELD_NUMBER: _ClassVar[int]
    LAT_DEG_FIELD_NUMBER: _ClassVar[int]
    LON_DEG_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    FIXES_ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    FIXES_REJECTED_FIELD_NUMBER: _ClassVar[int]
    LAST_NIS_FIELD_NUMBER: _ClassVar[int]
    LAST_GATE_FIELD_NUMBER: _ClassVar[int]
    LAST_ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    LAST_RESET_FIELD_NUMBER: _ClassVar[int]
    LAST_REASON_FIELD_NUMBER: _ClassVar[int]
    header: Header
    t_ns: int
    position_body_m: _containers.RepeatedScalarFieldContainer[float]
    velocity_body_m_s: _containers.RepeatedScalarFieldContainer[float]
    covariance_si: _containers.RepeatedScalarFieldContainer[float]
    lat_deg: float
    lon_deg: float
    height_m: float
    fixes_accepted: int
    fixes_rejected: int
    last_nis: float
    last_gate: float
    last_accepted: bool
    last_reset: bool
    last_reason: str
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., t_ns: _Optional[int] = ..., position_body_m: _Optional[_Iterable[float]] = ..., velocity_body_m_s: _Optional[_Iterable[float]] = ..., covariance_si: _Optional[_Iterable[float]] = ..., lat_deg: _Optional[float] = ..., lon_deg: _Optional[float] = ..., height_m: _Optional[float] = ..., fixes_accepted: _Optional[int] = ..., fixes_rejected: _Optional[int] = ..., last_nis: _Optional[float] = ..., last_gate: _Optional[float] = ..., last_accepted: _Optional[bool] = ..., last_reset: _Optional[bool] = ..., last_reason: _Optional[str] = ...) -> None: ...

class DeviceHealth(_message.Message):
    __slots__ = ("status", "backend", "detail", "errors")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    ERRORS_FIELD_NUMBER: _ClassVar[int]
    status: DeviceStatus
    backend: str
    detail: str
    errors: int
    def __init__(self, status: _Optional[_Union[DeviceStatus, str]] = ..., backend: _Optional[str] = ..., detail: _Optional[str] = ..., errors: _Optional[int] = ...) -> None: ...

class LinkHealth(_message.Message):
    __slots__ = ("status", "peers", "detail")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    PEERS_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    status: DeviceStatus
    peers: int
    detail: str
    def __init__(self, status: _Optional[_Union[DeviceStatus, str]] = ..., peers: _Optional[int] = ..., detail: _Optional[str] = ...) -> None: ...

class Battery(_message.Message):
    __slots__ = ("charge_fraction", "voltage_v", "charging", "external_power", "shutdown_reason")
    CHARGE_FRACTION_FIELD_NUMBER: _ClassVar[int]
    VOLTAGE_V_FIELD_NUMBER: _ClassVar[int]
    CHARGING_FIELD_NUMBER: _ClassVar[int]
    EXTERNAL_POWER_FIELD_NUMBER: _ClassVar[int]
    SHUTDOWN_REASON_FIELD_NUMBER: _ClassVar[int]
    charge_fraction: float
    voltage_v: float
    charging: bool
    external_power: bool
    shutdown_reason: str
    def __init__(self, charge_fraction: _Optional[float] = ..., voltage_v: _Optional[float] = ..., charging: _Optional[bool] = ..., external_power: _Optional[bool] = ..., shutdown_reason: _Optional[str] = ...) -> None: ...

class TimeQuality(_message.Message):
    __slots__ = ("source", "uncertainty_s", "synchronized", "detail")
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    UNCERTAINTY_S_FIELD_NUMBER: _ClassVar[int]
    SYNCHRONIZED_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    source: TimeSource
    uncertainty_s: float
    synchronized: bool
    detail: str
    def __init__(self, source: _Optional[_Union[TimeSource, str]] = ..., uncertainty_s: _Optional[float] = ..., synchronized: _Optional[bool] = ..., detail: _Optional[str] = ...) -> None: ...

class Counters(_message.Message):
    __slots__ = ("malformed_received", "commands_received", "messages_published", "publish_errors", "imu_samples_dropped", "captures", "fixes_ok", "fixes_failed")
    MALFORMED_RECEIVED_FIELD_NUMBER: _ClassVar[int]
    COMMANDS_RECEIVED_FIELD_NUMBER: _ClassVar[int]
    MESSAGES_PUBLISHED_FIELD_NUMBER: _ClassVar[int]
    PUBLISH_ERRORS_FIELD_NUMBER: _ClassVar[int]
    IMU_SAMPLES_DROPPED_FIELD_NUMBER: _ClassVar[int]
    CAPTURES_FIELD_NUMBER: _ClassVar[int]
    FIXES_OK_FIELD_NUMBER: _ClassVar[int]
    FIXES_FAILED_FIELD_NUMBER: _ClassVar[int]
    malformed_received: int
    commands_received: int
    messages_published: int
    publish_errors: int
    imu_samples_dropped: int
    captures: int
    fixes_ok: int
    fixes_failed: int
    def __init__(self, malformed_received: _Optional[int] = ..., commands_received: _Optional[int] = ..., messages_published: _Optional[int] = ..., publish_errors: _Optional[int] = ..., imu_samples_dropped: _Optional[int] = ..., captures: _Optional[int] = ..., fixes_ok: _Optional[int] = ..., fixes_failed: _Optional[int] = ...) -> None: ...

class Health(_message.Message):
    __slots__ = ("header", "camera", "imu", "disk_free_bytes", "disk_total_bytes", "link", "battery", "cpu_temperature_c", "uptime_s", "counters", "gnss", "battery_monitor", "time", "imu_calibration")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    IMU_FIELD_NUMBER: _ClassVar[int]
    DISK_FREE_BYTES_FIELD_NUMBER: _ClassVar[int]
    DISK_TOTAL_BYTES_FIELD_NUMBER: _ClassVar[int]
    LINK_FIELD_NUMBER: _ClassVar[int]
    BATTERY_FIELD_NUMBER: _ClassVar[int]
    CPU_TEMPERATURE_C_FIELD_NUMBER: _ClassVar[int]
    UPTIME_S_FIELD_NUMBER: _ClassVar[int]
    COUNTERS_FIELD_NUMBER: _ClassVar[int]
    GNSS_FIELD_NUMBER: _ClassVar[int]
    BATTERY_MONITOR_FIELD_NUMBER: _ClassVar[int]
    TIME_FIELD_NUMBER: _ClassVar[int]
    IMU_CALIBRATION_FIELD_NUMBER: _ClassVar[int]
    header: Header
    camera: DeviceHealth
    imu: DeviceHealth
    disk_free_bytes: int
    disk_total_bytes: int
    link: LinkHealth
    battery: Battery
    cpu_temperature_c: float
    uptime_s: float
    counters: Counters
    gnss: DeviceHealth
    battery_monitor: DeviceHealth
    time: TimeQuality
    imu_calibration: ImuCalibrationStatus
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., camera: _Optional[_Union[DeviceHealth, _Mapping]] = ..., imu: _Optional[_Union[DeviceHealth, _Mapping]] = ..., disk_free_bytes: _Optional[int] = ..., disk_total_bytes: _Optional[int] = ..., link: _Optional[_Union[LinkHealth, _Mapping]] = ..., battery: _Optional[_Union[Battery, _Mapping]] = ..., cpu_temperature_c: _Optional[float] = ..., uptime_s: _Optional[float] = ..., counters: _Optional[_Union[Counters, _Mapping]] = ..., gnss: _Optional[_Union[DeviceHealth, _Mapping]] = ..., battery_monitor: _Optional[_Union[DeviceHealth, _Mapping]] = ..., time: _Optional[_Union[TimeQuality, _Mapping]] = ..., imu_calibration: _Optional[_Union[ImuCalibrationStatus, _Mapping]] = ...) -> None: ...

class ImuCalibrationStatus(_message.Message):
    __slots__ = ("calibrated", "created_utc", "images", "gyro_matrix_sigma_ppm_max", "mount_sigma_arcsec_max", "source")
    CALIBRATED_FIELD_NUMBER: _ClassVar[int]
    CREATED_UTC_FIELD_NUMBER: _ClassVar[int]
    IMAGES_FIELD_NUMBER: _ClassVar[int]
    GYRO_MATRIX_SIGMA_PPM_MAX_FIELD_NUMBER: _ClassVar[int]
    MOUNT_SIGMA_ARCSEC_MAX_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    calibrated: bool
    created_utc: str
    images: int
    gyro_matrix_sigma_ppm_max: float
    mount_sigma_arcsec_max: float
    source: str
    def __init__(self, calibrated: _Optional[bool] = ..., created_utc: _Optional[str] = ..., images: _Optional[int] = ..., gyro_matrix_sigma_ppm_max: _Optional[float] = ..., mount_sigma_arcsec_max: _Optional[float] = ..., source: _Optional[str] = ...) -> None: ...

class Config(_message.Message):
    __slots__ = ("header", "toml", "sha256", "schema_version", "software_version")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    TOML_FIELD_NUMBER: _ClassVar[int]
    SHA256_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    SOFTWARE_VERSION_FIELD_NUMBER: _ClassVar[int]
    header: Header
    toml: str
    sha256: str
    schema_version: int
    software_version: str
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., toml: _Optional[str] = ..., sha256: _Optional[str] = ..., schema_version: _Optional[int] = ..., software_version: _Optional[str] = ...) -> None: ...

class Log(_message.Message):
    __slots__ = ("header", "t_ns", "level", "logger", "message")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    LEVEL_FIELD_NUMBER: _ClassVar[int]
    LOGGER_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    header: Header
    t_ns: int
    level: LogLevel
    logger: str
    message: str
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., t_ns: _Optional[int] = ..., level: _Optional[_Union[LogLevel, str]] = ..., logger: _Optional[str] = ..., message: _Optional[str] = ...) -> None: ...

class CalibrationTarget(_message.Message):
    __slots__ = ("azimuth_deg", "elevation_deg", "roll_deg")
    AZIMUTH_DEG_FIELD_NUMBER: _ClassVar[int]
    ELEVATION_DEG_FIELD_NUMBER: _ClassVar[int]
    ROLL_DEG_FIELD_NUMBER: _ClassVar[int]
    azimuth_deg: float
    elevation_deg: float
    roll_deg: float
    def __init__(self, azimuth_deg: _Optional[float] = ..., elevation_deg: _Optional[float] = ..., roll_deg: _Optional[float] = ...) -> None: ...

class CalibrationImage(_message.Message):
    __slots__ = ("image", "ok", "failure")
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    OK_FIELD_NUMBER: _ClassVar[int]
    FAILURE_FIELD_NUMBER: _ClassVar[int]
    image: int
    ok: bool
    failure: str
    def __init__(self, image: _Optional[int] = ..., ok: _Optional[bool] = ..., failure: _Optional[str] = ...) -> None: ...

class CalibrationResult(_message.Message):
    __slots__ = ("gyro_scale_ppm", "gyro_matrix_sigma_ppm_max", "mount_sigma_arcsec", "accel_bias_mg", "images_used", "stills_used", "residual_rms_arcsec", "calibration_file", "session_dir")
    GYRO_SCALE_PPM_FIELD_NUMBER: _ClassVar[int]
    GYRO_MATRIX_SIGMA_PPM_MAX_FIELD_NUMBER: _ClassVar[int]
    MOUNT_SIGMA_ARCSEC_FIELD_NUMBER: _ClassVar[int]
    ACCEL_BIAS_MG_FIELD_NUMBER: _ClassVar[int]
    IMAGES_USED_FIELD_NUMBER: _ClassVar[int]
    STILLS_USED_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_ARCSEC_FIELD_NUMBER: _ClassVar[int]
    CALIBRATION_FILE_FIELD_NUMBER: _ClassVar[int]
    SESSION_DIR_FIELD_NUMBER: _ClassVar[int]
    gyro_scale_ppm: _containers.RepeatedScalarFieldContainer[float]
    gyro_matrix_sigma_ppm_max: float
    mount_sigma_arcsec: _containers.RepeatedScalarFieldContainer[float]
    accel_bias_mg: _containers.RepeatedScalarFieldContainer[float]
    images_used: int
    stills_used: int
    residual_rms_arcsec: float
    calibration_file: str
    session_dir: str
    def __init__(self, gyro_scale_ppm: _Optional[_Iterable[float]] = ..., gyro_matrix_sigma_ppm_max: _Optional[float] = ..., mount_sigma_arcsec: _Optional[_Iterable[float]] = ..., accel_bias_mg: _Optional[_Iterable[float]] = ..., images_used: _Optional[int] = ..., stills_used: _Optional[int] = ..., residual_rms_arcsec: _Optional[float] = ..., calibration_file: _Optional[str] = ..., session_dir: _Optional[str] = ...) -> None: ...

class Calibration(_message.Message):
    __slots__ = ("header", "request_id", "phase", "image", "images", "target", "message", "taken", "result", "since_t_ns")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    IMAGES_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    TAKEN_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    SINCE_T_NS_FIELD_NUMBER: _ClassVar[int]
    header: Header
    request_id: str
    phase: CalibrationPhase
    image: int
    images: int
    target: CalibrationTarget
    message: str
    taken: _containers.RepeatedCompositeFieldContainer[CalibrationImage]
    result: CalibrationResult
    since_t_ns: int
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., request_id: _Optional[str] = ..., phase: _Optional[_Union[CalibrationPhase, str]] = ..., image: _Optional[int] = ..., images: _Optional[int] = ..., target: _Optional[_Union[CalibrationTarget, _Mapping]] = ..., message: _Optional[str] = ..., taken: _Optional[_Iterable[_Union[CalibrationImage, _Mapping]]] = ..., result: _Optional[_Union[CalibrationResult, _Mapping]] = ..., since_t_ns: _Optional[int] = ...) -> None: ...

class Locate(_message.Message):
    __slots__ = ("header", "request_id", "azimuth_hint_deg")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    AZIMUTH_HINT_DEG_FIELD_NUMBER: _ClassVar[int]
    header: Header
    request_id: str
    azimuth_hint_deg: float
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., request_id: _Optional[str] = ..., azimuth_hint_deg: _Optional[float] = ...) -> None: ...

class Cancel(_message.Message):
    __slots__ = ("header", "request_id")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    header: Header
    request_id: str
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., request_id: _Optional[str] = ...) -> None: ...

class SetPrior(_message.Message):
    __slots__ = ("header", "request_id", "lat_deg", "lon_deg", "sigma_m")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    LAT_DEG_FIELD_NUMBER: _ClassVar[int]
    LON_DEG_FIELD_NUMBER: _ClassVar[int]
    SIGMA_M_FIELD_NUMBER: _ClassVar[int]
    header: Header
    request_id: str
    lat_deg: float
    lon_deg: float
    sigma_m: float
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., request_id: _Optional[str] = ..., lat_deg: _Optional[float] = ..., lon_deg: _Optional[float] = ..., sigma_m: _Optional[float] = ...) -> None: ...

class Calibrate(_message.Message):
    __slots__ = ("header", "request_id", "images")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    IMAGES_FIELD_NUMBER: _ClassVar[int]
    header: Header
    request_id: str
    images: int
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., request_id: _Optional[str] = ..., images: _Optional[int] = ...) -> None: ...
