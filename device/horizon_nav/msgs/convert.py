"""Conversions between messages and the core (and appliance) types.

Outgoing (``<message>_from_<thing>``) builds a message and validates it, so a value that
cannot be sent (a covariance of the wrong shape, a NaN position) fails here with
`MalformedMessage`. Incoming (``<thing>_from_<message>``) validates the message first and
checks what only decoding can show (an image that does not decode to its stated size), also
with `MalformedMessage`.

Numbers cross exactly: floats are doubles and times int64 on the wire, images are lossless
16-bit PNG, so ``imu_samples_from_batch(imu_batch_from_samples(s))`` equals ``s`` bit for bit.

The image functions take the arrays and numbers of an ``appliance.hal.Frame`` (or the frame
itself, by its attributes), not the class: msgs does not import the appliance, which imports
msgs.
"""

from __future__ import annotations

import hashlib
import logging
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.imu.samples import ImuSamples
from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import InvalidKey, validate_device_id
from horizon_nav.msgs.v1 import messages_pb2 as pb
from horizon_nav.msgs.validate import validate

if TYPE_CHECKING:
    from horizon_nav.core.bodies import Body
    from horizon_nav.core.ekf.filter import FilterState, UpdateOutcome
    from horizon_nav.core.locate_bundle import BundlePrior

F64 = NDArray[np.float64]
U16 = NDArray[np.uint16]
U8 = NDArray[np.uint8]

MAX_IMAGE_PIXELS = 100_000_000  # larger stated sizes are refused before decoding

# ---------------------------------------------------------------------------------------------
# Header


def make_header(device_id: str, seq: int, t_ns: int) -> pb.Header:
    """A `Header`; `MalformedMessage` for an invalid device id, a negative ``seq`` or a
    ``t_ns`` before 1970."""
    try:
        validate_device_id(device_id)
    except InvalidKey as e:
        raise MalformedMessage(f"horizon_nav.v1.Header: {e}") from None
    if not 0 <= int(seq) < 2**64:
        raise MalformedMessage(f"horizon_nav.v1.Header: seq {seq} is outside [0, 2^64)")
    if int(t_ns) < 0:
        raise MalformedMessage(f"horizon_nav.v1.Header: t_ns {t_ns} is before 1970")
    return pb.Header(device_id=device_id, seq=int(seq), t_ns=int(t_ns))


def _checked(msg: Any) -> Any:
    validate(msg)
    return msg


def _floats(name: str, values: ArrayLike, n: int | None = None) -> list[float]:
    a = np.asarray(values, dtype=np.float64)
    if n is not None and a.size != n:
        raise MalformedMessage(f"{name} must hold {n} values, got shape {a.shape}")
    return [float(v) for v in a.reshape(-1)]


# ---------------------------------------------------------------------------------------------
# Fix <-> the locate result (core.locate_bundle, commands.capture)

_STAGE_FAILURE = {
    "stars": pb.FAILURE_KIND_STARS,
    "imu": pb.FAILURE_KIND_SLEW,
    "horizon": pb.FAILURE_KIND_HORIZON,
    "solve": pb.FAILURE_KIND_SOLVE,
}


def failure_kind_from_locate_result(result: Mapping[str, Any]) -> int:
    """The `FailureKind` of a locate result: ``FAILURE_KIND_NONE`` when ok, else by the stage
    that failed (the prior outside the DEM is ``FAILURE_KIND_PRIOR``); ``INTERNAL`` when the
    result does not say."""
    if result.get("ok"):
        return pb.FAILURE_KIND_NONE
    stages = result.get("stages") or {}
    for name, stage in stages.items():
        if isinstance(stage, Mapping) and stage.get("ok") is False:
            if name == "solve" and stage.get("reason") == "prior outside the DEM":
                return pb.FAILURE_KIND_PRIOR
            return _STAGE_FAILURE.get(name, pb.FAILURE_KIND_INTERNAL)
    prefix = str(result.get("reason") or "").split(":", 1)[0].strip()
    return _STAGE_FAILURE.get(prefix, pb.FAILURE_KIND_INTERNAL)


def fix_from_locate_result(
    result: Mapping[str, Any],
    *,
    header: pb.Header,
    t_ns: int,
    bundle_id: str = "",
    request_id: str = "",
) -> pb.Fix:
    """The `Fix` of a ``locate_bundle`` result dict (ok, reason, lat_deg, lon_deg, height_m,
    position_body_m, covariance_enu_m2 (3, 3) or None, stages, elapsed_s, and
    ``truth_error_m`` {horizontal, vertical} when the capture was simulated). ``t_ns`` is the
    horizon image's time."""
    ok = bool(result.get("ok"))
    fix = pb.Fix(
        header=header, ok=ok, reason=str(result.get("reason") or ""), t_ns=int(t_ns),
        failure=failure_kind_from_locate_result(result), bundle_id=bundle_id,
        request_id=request_id,
    )  # fmt: skip
    for name in ("lat_deg", "lon_deg", "height_m"):
        if result.get(name) is not None:
            setattr(fix, name, float(result[name]))
    if result.get("position_body_m") is not None:
        fix.position_body_m.extend(_floats("position_body_m", result["position_body_m"], 3))
    if result.get("covariance_enu_m2") is not None:
        fix.covariance_enu_m2.extend(_floats("covariance_enu_m2", result["covariance_enu_m2"], 9))
    for stage, seconds in (result.get("elapsed_s") or {}).items():
        fix.elapsed.add(stage=str(stage), elapsed_s=float(seconds))
    stages = result.get("stages") or {}
    if stages.get("solve", {}).get("method"):
        fix.method = str(stages["solve"]["method"])
    if stages.get("stars", {}).get("matched") is not None:
        fix.stars_matched = int(stages["stars"]["matched"])
    if stages.get("horizon", {}).get("points") is not None:
        fix.horizon_points = int(stages["horizon"]["points"])
    if stages.get("solve", {}).get("rms_px") is not None:
        fix.rms_px = float(stages["solve"]["rms_px"])
    truth = result.get("truth_error_m")
    if truth is not None:
        fix.truth_error.horizontal_m = float(truth["horizontal"])
        fix.truth_error.vertical_m = float(truth["vertical"])
        if truth.get("p_body_m") is not None:
            fix.truth_error.truth_position_body_m.extend(
                _floats("truth_error_m.p_body_m", truth["p_body_m"], 3)
            )
    if ok and result.get("R_cam_from_body") is not None:
        fix.r_cam_from_body.extend(_floats("R_cam_from_body", result["R_cam_from_body"], 9))
    cam = result.get("camera")
    if cam is not None:
        fix.camera.CopyFrom(pb.PinholeIntrinsics(
            fx_px=float(cam["fx_px"]), fy_px=float(cam["fy_px"]), cx_px=float(cam["cx_px"]),
            cy_px=float(cam["cy_px"]), width_px=int(cam["width_px"]),
            height_px=int(cam["height_px"])))  # fmt: skip
    if result.get("integrity") is not None:
        fix.integrity.CopyFrom(integrity_from_json(result["integrity"]))
    return _checked(fix)


def locate_result_from_fix(fix: pb.Fix) -> dict[str, Any]:
    """The locate result's keys a `Fix` carries: ok, reason (None when ok), lat_deg, lon_deg,
    height_m, position_body_m (list of 3), covariance_enu_m2 (3 x 3 nested lists), elapsed_s
    (stage -> s, in order), method, and truth_error_m when present; None where absent. The
    per-stage diagnostics beyond those are not sent."""
    validate(fix)
    out: dict[str, Any] = {
        "ok": fix.ok,
        "reason": fix.reason or None,
        "lat_deg": fix.lat_deg if fix.HasField("lat_deg") else None,
        "lon_deg": fix.lon_deg if fix.HasField("lon_deg") else None,
        "height_m": fix.height_m if fix.HasField("height_m") else None,
        "position_body_m": list(fix.position_body_m) or None,
        "covariance_enu_m2": [list(fix.covariance_enu_m2[3 * i : 3 * i + 3]) for i in range(3)]
        if fix.covariance_enu_m2
        else None,
        "elapsed_s": {e.stage: e.elapsed_s for e in fix.elapsed},
        "method": fix.method or None,
    }
    if fix.HasField("truth_error"):
        out["truth_error_m"] = {
            "horizontal": fix.truth_error.horizontal_m,
            "vertical": fix.truth_error.vertical_m,
        }
    has_integrity = fix.HasField("integrity")
    out["integrity"] = integrity_json_from_message(fix.integrity) if has_integrity else None
    return out


# ---------------------------------------------------------------------------------------------
# Integrity <-> the locate result's "integrity" object (core.integrity.Integrity.to_json)

INTEGRITY_STATUS: dict[str, pb.IntegrityStatus] = {
    "ok": pb.INTEGRITY_STATUS_OK,
    "ambiguous": pb.INTEGRITY_STATUS_AMBIGUOUS,
    "fault": pb.INTEGRITY_STATUS_FAULT,
}
_STATUS_NAME = {v: k for k, v in INTEGRITY_STATUS.items()}


def _finite(value: Any) -> float | None:
    """A JSON number as a float, None for null and non-finite values (absent on the wire)."""
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def integrity_from_json(d: Mapping[str, Any]) -> pb.Integrity:
    """The `Integrity` of an ``integrity`` object (``Integrity.to_json``: status, hpl_m,
    integrity_risk, test_statistic, threshold, dof, fault, reason, hidden_fraction, hypotheses[]
    of lat_deg, lon_deg, cost, covariance_enu_m2 (2, 2)); null numbers are left absent. Not
    validated here: the `Fix` it goes into is."""
    status = INTEGRITY_STATUS.get(str(d.get("status")))
    if status is None:
        raise MalformedMessage(f"horizon_nav.v1.Integrity: status {d.get('status')!r} is not "
                               f"one of {', '.join(INTEGRITY_STATUS)}")  # fmt: skip
    msg = pb.Integrity(status=status, integrity_risk=float(d["integrity_risk"]),
                       dof=int(d.get("dof") or 0), reason=str(d.get("reason") or ""),
                       fault=str(d.get("fault") or ""),
                       hidden_fraction=float(d.get("hidden_fraction") or 0.0))  # fmt: skip
    for name in ("hpl_m", "test_statistic", "threshold"):
        value = _finite(d.get(name))
        if value is not None:
            setattr(msg, name, value)
    for i, h in enumerate(d.get("hypotheses") or []):
        hyp = msg.hypotheses.add(lat_deg=float(h["lat_deg"]), lon_deg=float(h["lon_deg"]))
        cost = _finite(h.get("cost"))
        if cost is not None:
            hyp.cost = cost
        if h.get("covariance_enu_m2") is not None:
            hyp.covariance_enu_m2.extend(
                _floats(f"integrity.hypotheses[{i}].covariance_enu_m2", h["covariance_enu_m2"], 4)
            )
    return msg


def integrity_json_from_message(msg: pb.Integrity) -> dict[str, Any]:
    """The ``integrity`` object of an `Integrity` (`integrity_from_json`'s inverse: absent
    numbers are None, the covariances (2, 2) nested lists or None; an unknown, newer status
    is ``"unknown"``)."""

    return {
        "status": _STATUS_NAME.get(msg.status, "unknown"),
        "hpl_m": _opt(msg, "hpl_m"),
        "integrity_risk": msg.integrity_risk,
        "test_statistic": _opt(msg, "test_statistic"),
        "threshold": _opt(msg, "threshold"),
        "dof": msg.dof,
        "fault": msg.fault or None,
        "reason": msg.reason or None,
        "hidden_fraction": msg.hidden_fraction,
        "hypotheses": [_hypothesis_json(h) for h in msg.hypotheses],
    }


def _opt(msg: Any, name: str) -> float | None:
    return float(getattr(msg, name)) if msg.HasField(name) else None


def _hypothesis_json(h: pb.Hypothesis) -> dict[str, Any]:
    c = list(h.covariance_enu_m2)
    return {
        "lat_deg": h.lat_deg,
        "lon_deg": h.lon_deg,
        "cost": _opt(h, "cost"),
        "covariance_enu_m2": [c[0:2], c[2:4]] if c else None,
    }


# ---------------------------------------------------------------------------------------------
# ImuBatch <-> ImuSamples


def imu_batch_from_samples(
    samples: ImuSamples | None, *, header: pb.Header, sensor: str
) -> pb.ImuBatch:
    """An `ImuBatch` of ``samples`` (None or empty: a batch with no samples)."""
    batch = pb.ImuBatch(header=header, sensor=sensor)
    if samples is not None and len(samples):
        t = np.asarray(samples.t_ns)
        g = np.asarray(samples.gyro_rad_s, dtype=np.float64)
        a = np.asarray(samples.accel_m_s2, dtype=np.float64)
        n = t.shape[0]
        if g.shape != (n, 3) or a.shape != (n, 3):
            raise MalformedMessage(f"horizon_nav.v1.ImuBatch: samples of shapes t {t.shape}, "
                                   f"gyro {g.shape}, accel {a.shape}")  # fmt: skip
        batch.t_ns.extend(t.astype(np.int64).tolist())
        batch.gyro_rad_s.extend(g.reshape(-1).tolist())
        batch.accel_m_s2.extend(a.reshape(-1).tolist())
    return _checked(batch)


def imu_samples_from_batch(batch: pb.ImuBatch) -> ImuSamples:
    """The samples of a batch (possibly none): t_ns (N,) int64, gyro and accel (N, 3)
    float64; checked for lengths, finiteness and strictly increasing times."""
    validate(batch)
    n = len(batch.t_ns)
    t = np.array(batch.t_ns, dtype=np.int64).reshape(n)
    g = np.array(batch.gyro_rad_s, dtype=np.float64).reshape(n, 3)
    a = np.array(batch.accel_m_s2, dtype=np.float64).reshape(n, 3)
    # ImuSamples.from_arrays wants >= 2 samples (an integration's need); a batch may hold
    # fewer and was checked above.
    return ImuSamples(t, g, a)


# ---------------------------------------------------------------------------------------------
# Image <-> uint16 array


class FrameLike(Protocol):
    """What `image_from_frame` reads (``appliance.hal.Frame`` has it)."""

    image: NDArray[np.uint16]
    t_ns: int
    exposure_s: float
    gain: float
    saturated_dn: int


def image_from_array(
    image: ArrayLike,
    *,
    header: pb.Header,
    kind: int,
    t_ns: int,
    exposure_s: float,
    gain: float,
    saturated_dn: int = 65535,
    bundle_id: str = "",
    thumbnail_max_px: int | None = None,
    png_compression: int = 1,
) -> pb.Image:
    """An `Image` of a (H, W) uint16 image, PNG16 (lossless; ``png_compression`` 0-9 is
    zlib's level: 1 is fast, enough for the Pi), with an 8-bit JPEG thumbnail at most
    ``thumbnail_max_px`` across when asked."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint16 or img.ndim != 2 or img.size == 0:
        raise MalformedMessage(
            f"horizon_nav.v1.Image: images are non-empty 2-D uint16, got {img.dtype} {img.shape}"
        )
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img),
                           [cv2.IMWRITE_PNG_COMPRESSION, int(png_compression)])  # fmt: skip
    if not ok:
        raise MalformedMessage(f"horizon_nav.v1.Image: OpenCV could not encode {img.shape} PNG")
    msg = pb.Image(
        header=header, kind=kind, encoding=pb.IMAGE_ENCODING_PNG16, data=buf.tobytes(),
        width_px=img.shape[1], height_px=img.shape[0], bit_depth=16, t_ns=int(t_ns),
        exposure_s=float(exposure_s), gain=float(gain), saturated_dn=int(saturated_dn),
        bundle_id=bundle_id,
    )  # fmt: skip
    if thumbnail_max_px is not None:
        msg.thumbnail.CopyFrom(thumbnail_from_array(img, max_px=thumbnail_max_px, kind=kind))
    return _checked(msg)


def image_from_frame(
    frame: FrameLike,
    *,
    header: pb.Header,
    kind: int,
    bundle_id: str = "",
    thumbnail_max_px: int | None = None,
) -> pb.Image:
    """`image_from_array` with a frame's image, time, exposure, gain and saturation."""
    return image_from_array(
        frame.image, header=header, kind=kind, t_ns=frame.t_ns, exposure_s=frame.exposure_s,
        gain=frame.gain, saturated_dn=frame.saturated_dn, bundle_id=bundle_id,
        thumbnail_max_px=thumbnail_max_px,
    )  # fmt: skip


def thumbnail_from_array(
    image: ArrayLike, *, max_px: int, kind: int = pb.IMAGE_KIND_HORIZON, jpeg_quality: int = 85
) -> pb.Thumbnail:
    """An 8-bit JPEG display copy, at most ``max_px`` across. Star fields are dilated before
    shrinking (stars stay visible) and stretched from the median to the maximum; horizon
    images from the 1st to the 99th percentile."""
    import cv2

    img = np.asarray(image)
    if img.ndim != 2 or img.size == 0 or max_px < 1:
        raise MalformedMessage(f"horizon_nav.v1.Thumbnail: need a 2-D image and max_px >= 1, "
                               f"got {img.shape}, {max_px}")  # fmt: skip
    h, w = img.shape
    scale = min(1.0, max_px / max(h, w))
    tw, th = max(1, round(w * scale)), max(1, round(h * scale))
    f = img.astype(np.float32)
    if kind == pb.IMAGE_KIND_STAR and scale < 1.0:
        k = max(1, math.ceil(1.0 / scale))
        f = cv2.dilate(f, np.ones((k, k), np.uint8))
    small = cv2.resize(f, (tw, th), interpolation=cv2.INTER_AREA) if scale < 1.0 else f
    if kind == pb.IMAGE_KIND_STAR:
        lo, hi = float(np.median(small)), float(small.max())
    else:
        lo, hi = (float(v) for v in np.percentile(small, [1.0, 99.0]))
    out = np.clip((small - lo) * (255.0 / max(hi - lo, 1e-6)), 0.0, 255.0).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise MalformedMessage("horizon_nav.v1.Thumbnail: OpenCV could not encode the JPEG")
    return pb.Thumbnail(encoding=pb.IMAGE_ENCODING_JPEG, data=buf.tobytes(), width_px=tw,
                        height_px=th)  # fmt: skip


def _png_header(data: bytes) -> tuple[int, int, int, int] | None:
    """(width, height, bit depth, colour type) from a PNG's IHDR, or None if not a PNG."""
    if len(data) < 33 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    w, h, depth, colour = struct.unpack(">IIBB", data[16:26])
    return w, h, depth, colour


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's start-of-frame segment, or None if there is none."""
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # SOFn
            if i + 9 > len(data):
                return None
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return w, h
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no frame header before
            return None
        i += 2 + length
    return None


def _decode(name: str, encoding: int, data: bytes, width: int, height: int) -> NDArray[Any]:
    import cv2

    if width * height > MAX_IMAGE_PIXELS:
        raise MalformedMessage(f"{name}: {width} x {height} px is over the "
                               f"{MAX_IMAGE_PIXELS}-pixel limit")  # fmt: skip
    if encoding in (pb.IMAGE_ENCODING_PNG16, pb.IMAGE_ENCODING_PNG8):
        want_depth = 16 if encoding == pb.IMAGE_ENCODING_PNG16 else 8
        ihdr = _png_header(data)
        if ihdr is None:
            raise MalformedMessage(f"{name}: data is not a PNG")
        if ihdr != (width, height, want_depth, 0):
            raise MalformedMessage(
                f"{name}: the PNG is {ihdr[0]} x {ihdr[1]} px, {ihdr[2]}-bit, colour type "
                f"{ihdr[3]}; the message says {width} x {height} px, {want_depth}-bit grey (0)"
            )
        dtype: type[np.generic] = np.uint16 if want_depth == 16 else np.uint8
    elif encoding == pb.IMAGE_ENCODING_JPEG:
        size = _jpeg_size(data)
        if size is None:
            raise MalformedMessage(f"{name}: data is not a JPEG (no frame header)")
        if size != (width, height):
            raise MalformedMessage(f"{name}: the JPEG is {size[0]} x {size[1]} px; the message "
                                   f"says {width} x {height} px")  # fmt: skip
        dtype = np.uint8
    else:
        raise MalformedMessage(f"{name}: cannot decode encoding {encoding}")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MalformedMessage(f"{name}: data does not decode ({len(data)} bytes, corrupt or "
                               "truncated)")  # fmt: skip
    if img.dtype != dtype or img.shape != (height, width):
        raise MalformedMessage(f"{name}: decoded a {img.dtype} {img.shape} image; the message "
                               f"says {np.dtype(dtype)} ({height}, {width})")  # fmt: skip
    return img


def array_from_image(image: pb.Image) -> NDArray[Any]:
    """The decoded image: (H, W) uint16 for PNG16 (the exact values sent), uint8 for JPEG
    and PNG8. `MalformedMessage` when the data does not decode to the stated size and depth."""
    validate(image)
    return _decode("horizon_nav.v1.Image", image.encoding, image.data, image.width_px,
                   image.height_px)  # fmt: skip


def array_from_thumbnail(thumbnail: pb.Thumbnail) -> U8:
    """A thumbnail's (H, W) uint8 pixels."""
    if thumbnail.encoding not in (pb.IMAGE_ENCODING_JPEG, pb.IMAGE_ENCODING_PNG8):
        raise MalformedMessage(f"horizon_nav.v1.Thumbnail: encoding {thumbnail.encoding} is "
                               "not JPEG or PNG8")  # fmt: skip
    out: U8 = _decode("horizon_nav.v1.Thumbnail", thumbnail.encoding, thumbnail.data,
                      thumbnail.width_px, thumbnail.height_px)  # fmt: skip
    return out


# ---------------------------------------------------------------------------------------------
# HorizonPoints <-> arrays


@dataclass(frozen=True)
class HorizonArrays:
    """``uv_observed_px`` (N, 2); ``sigma_px`` (N,) or None; ``uv_predicted_px`` (M, 2) or None;
    ``residual_px`` (N,) or None."""

    uv_observed_px: F64
    sigma_px: F64 | None
    uv_predicted_px: F64 | None
    residual_px: F64 | None


def horizon_points_from_arrays(
    uv_observed_px: ArrayLike,
    *,
    header: pb.Header,
    t_ns: int,
    bundle_id: str = "",
    sigma_px: ArrayLike | None = None,
    uv_predicted_px: ArrayLike | None = None,
    residual_px: ArrayLike | None = None,
) -> pb.HorizonPoints:
    """`HorizonPoints` of (N, 2) observed pixels and the optional per-point sigma (N,),
    predicted pixels (M, 2) and residuals (N,)."""
    obs = np.asarray(uv_observed_px, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[1] != 2:
        raise MalformedMessage(f"horizon_nav.v1.HorizonPoints: uv_observed_px must be (N, 2), "
                               f"got {obs.shape}")  # fmt: skip
    msg = pb.HorizonPoints(header=header, t_ns=int(t_ns), bundle_id=bundle_id)
    msg.observed_uv_px.extend(obs.reshape(-1).tolist())
    if sigma_px is not None:
        msg.sigma_px.extend(np.asarray(sigma_px, dtype=np.float64).reshape(-1).tolist())
    if uv_predicted_px is not None:
        pred = np.asarray(uv_predicted_px, dtype=np.float64)
        if pred.ndim != 2 or pred.shape[1] != 2:
            raise MalformedMessage(f"horizon_nav.v1.HorizonPoints: uv_predicted_px must be "
                                   f"(M, 2), got {pred.shape}")  # fmt: skip
        msg.predicted_uv_px.extend(pred.reshape(-1).tolist())
    if residual_px is not None:
        msg.residual_px.extend(np.asarray(residual_px, dtype=np.float64).reshape(-1).tolist())
    return _checked(msg)


def arrays_from_horizon_points(msg: pb.HorizonPoints) -> HorizonArrays:
    validate(msg)

    def opt(values: Sequence[float], shape: tuple[int, ...]) -> F64 | None:
        return np.array(values, dtype=np.float64).reshape(shape) if len(values) else None

    return HorizonArrays(
        uv_observed_px=np.array(msg.observed_uv_px, dtype=np.float64).reshape(-1, 2),
        sigma_px=opt(msg.sigma_px, (-1,)),
        uv_predicted_px=opt(msg.predicted_uv_px, (-1, 2)),
        residual_px=opt(msg.residual_px, (-1,)),
    )


# ---------------------------------------------------------------------------------------------
# Track <-> FilterState


def track_from_filter_state(
    state: FilterState,
    *,
    header: pb.Header,
    fixes_accepted: int = 0,
    fixes_rejected: int = 0,
    last: UpdateOutcome | None = None,
    body: Body | None = None,
) -> pb.Track:
    """A `Track` of the filter's state; ``last`` is the outcome of the last fix update (None
    before the first); with ``body`` the position is also given as lat/lon/height."""
    x = np.asarray(state.x, dtype=np.float64)
    P = np.asarray(state.P, dtype=np.float64)
    if x.shape != (6,) or P.shape != (6, 6):
        raise MalformedMessage(f"horizon_nav.v1.Track: the state must be x (6,), P (6, 6); got "
                               f"{x.shape}, {P.shape}")  # fmt: skip
    msg = pb.Track(header=header, t_ns=int(state.t_ns), fixes_accepted=int(fixes_accepted),
                   fixes_rejected=int(fixes_rejected))  # fmt: skip
    msg.position_body_m.extend(x[:3].tolist())
    msg.velocity_body_m_s.extend(x[3:].tolist())
    msg.covariance_si.extend(P.reshape(-1).tolist())
    if body is not None and np.isfinite(x[:3]).all():
        from horizon_nav.core.frames import body_to_geodetic

        lat, lon, h = body_to_geodetic(x[:3], body)
        msg.lat_deg, msg.lon_deg, msg.height_m = (math.degrees(float(lat)),
                                                  math.degrees(float(lon)), float(h))  # fmt: skip
    if last is not None:
        msg.last_nis = float(last.nis)
        msg.last_gate = float(last.gate)
        msg.last_accepted = bool(last.accepted)
        msg.last_reset = bool(last.reset)
        msg.last_reason = last.reason or ""
    return _checked(msg)


def filter_state_from_track(msg: pb.Track) -> FilterState:
    """The `FilterState` (t_ns, x (6,), P (6, 6)) a `Track` carries."""
    from horizon_nav.core.ekf.filter import FilterState

    validate(msg)
    x = np.array([*msg.position_body_m, *msg.velocity_body_m_s], dtype=np.float64)
    P = np.array(msg.covariance_si, dtype=np.float64).reshape(6, 6)
    return FilterState(int(msg.t_ns), x, P)


# ---------------------------------------------------------------------------------------------
# Commands


def bundle_prior_from_set_prior(msg: pb.SetPrior) -> BundlePrior:
    """The prior a `SetPrior` command sets (checked: latitude, longitude, sigma > 0)."""
    from horizon_nav.core.locate_bundle import BundlePrior

    validate(msg)
    return BundlePrior(lat_deg=msg.lat_deg, lon_deg=msg.lon_deg, sigma_m=msg.sigma_m)


# ---------------------------------------------------------------------------------------------
# Config


def config_from_toml(
    toml_text: str, *, header: pb.Header, schema_version: int, software_version: str = ""
) -> pb.Config:
    """A `Config` of the resolved configuration's TOML text, with its SHA-256."""
    digest = hashlib.sha256(toml_text.encode("utf-8")).hexdigest()
    return _checked(pb.Config(header=header, toml=toml_text, sha256=digest,
                              schema_version=int(schema_version),
                              software_version=software_version))  # fmt: skip


def toml_from_config(msg: pb.Config) -> str:
    """The TOML text, after checking its hash and that it parses."""
    validate(msg)
    return msg.toml


# ---------------------------------------------------------------------------------------------
# Log

_LEVELS = [
    (logging.CRITICAL, pb.LOG_LEVEL_CRITICAL),
    (logging.ERROR, pb.LOG_LEVEL_ERROR),
    (logging.WARNING, pb.LOG_LEVEL_WARNING),
    (logging.INFO, pb.LOG_LEVEL_INFO),
]


def log_level_from_logging(levelno: int) -> int:
    """A Python logging level -> `LogLevel` (a custom level rounds down to the next named)."""
    for threshold, level in _LEVELS:
        if levelno >= threshold:
            return level
    return pb.LOG_LEVEL_DEBUG


def logging_level_from_log_level(level: int) -> int:
    """`LogLevel` -> the Python logging level (unknown values: WARNING)."""
    return {
        pb.LOG_LEVEL_DEBUG: logging.DEBUG,
        pb.LOG_LEVEL_INFO: logging.INFO,
        pb.LOG_LEVEL_WARNING: logging.WARNING,
        pb.LOG_LEVEL_ERROR: logging.ERROR,
        pb.LOG_LEVEL_CRITICAL: logging.CRITICAL,
    }.get(level, logging.WARNING)


def log_from_record(record: logging.LogRecord, *, header: pb.Header) -> pb.Log:
    """A `Log` of a logging record: its time (``record.created``, to the microsecond), level,
    logger name and message, with the traceback appended when there is one."""
    text = record.getMessage()
    if record.exc_info:
        text = f"{text}\n{logging.Formatter().formatException(record.exc_info)}"
    elif record.exc_text:
        text = f"{text}\n{record.exc_text}"
    t_ns = round(record.created * 1e6) * 1000
    return _checked(pb.Log(header=header, t_ns=t_ns, level=log_level_from_logging(record.levelno),
                           logger=record.name, message=text))  # fmt: skip
