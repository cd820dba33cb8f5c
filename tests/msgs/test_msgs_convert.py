"""Conversions between messages and core / appliance types round-trip exactly, and refuse
what cannot be represented."""

from __future__ import annotations

import copy
import logging
import math
import sys
from typing import Any

import numpy as np
import pytest

from horizon_nav.appliance.hal.base import Frame
from horizon_nav.core.bodies import MOON
from horizon_nav.core.ekf.filter import NavigationEkf
from horizon_nav.core.frames import body_to_geodetic, geodetic_to_body
from horizon_nav.core.imu.samples import ImuSamples
from horizon_nav.msgs import convert
from horizon_nav.msgs.encoding import MalformedMessage, decode, encode
from horizon_nav.msgs.v1 import messages_pb2 as pb

SEED = 20260308
T0 = 1_773_000_000_000_000_000


def hdr(seq: int = 0) -> pb.Header:
    return convert.make_header("hn-0001", seq, T0)


def over_the_wire(msg: Any) -> Any:
    payload, enc = encode(msg)
    return decode(payload, enc, type(msg))


def bits(a: Any) -> Any:
    return np.asarray(a, dtype=np.float64).view(np.int64)


# -- header ------------------------------------------------------------------------------------


def test_make_header_checks_its_fields() -> None:
    h = convert.make_header("sim", 2**64 - 1, 0)
    assert (h.device_id, h.seq, h.t_ns) == ("sim", 2**64 - 1, 0)
    with pytest.raises(MalformedMessage, match="invalid device id"):
        convert.make_header("Sim", 0, T0)
    with pytest.raises(MalformedMessage, match="seq -1"):
        convert.make_header("sim", -1, T0)
    with pytest.raises(MalformedMessage, match="before 1970"):
        convert.make_header("sim", 0, -5)


# -- Fix <-> locate result -------------------------------------------------------------------


def ok_result() -> dict[str, Any]:
    """Shaped like core.locate_bundle's result (plus capture's truth_error_m and load)."""
    rng = np.random.default_rng(SEED)
    A = rng.normal(size=(3, 3))
    cov = A @ A.T + np.eye(3)
    cov = 0.5 * (cov + cov.T)
    lat, lon, h = 25.5 + rng.normal() * 1e-3, 30.5 + rng.normal() * 1e-3, -1843.0 + rng.normal()
    p = geodetic_to_body(math.radians(lat), math.radians(lon), h, MOON)
    return {
        "ok": True, "reason": None, "lat_deg": lat, "lon_deg": lon, "height_m": h,
        "position_body_m": p.tolist(), "covariance_enu_m2": cov.tolist(),
        "stages": {
            "stars": {"ok": True, "centroids": 40, "matched": 23, "used": 21,
                      "residual_rms_arcsec": 4.1, "sigma_arcsec": [5.0, 5.0, 30.0]},
            "imu": {"ok": True, "duration_s": 3.2, "rotation_deg": 80.0, "samples": 3200,
                    "bias_removed_deg_h": [1.0, 2.0, 3.0], "bias_note": None},
            "horizon": {"ok": True, "points": 1456, "median_sigma_px": 0.3},
            "solve": {"ok": True, "method": "tdlt", "iterations": 9, "grid_evaluations": 121,
                      "rms_px": 0.3141592653589793, "track_body_m": [], "prior_body_m": []},
        },
        "elapsed_s": {"stars": 0.41, "imu": 0.003, "horizon": 0.12, "solve": 2.5,
                      "total": 3.033, "load": 1.25},
        "truth_error_m": {"horizontal": 1.75, "vertical": -0.5},
    }  # fmt: skip


def failed_result(stage: str, stage_reason: str, reason: str) -> dict[str, Any]:
    stages: dict[str, Any] = {"stars": {"ok": True, "matched": 19}}
    if stage != "stars":
        stages["imu"] = {"ok": True}
    stages[stage] = {"ok": False, "reason": stage_reason}
    return {"ok": False, "reason": reason, "lat_deg": None, "lon_deg": None, "height_m": None,
            "position_body_m": None, "covariance_enu_m2": None, "stages": stages,
            "elapsed_s": {"stars": 0.5, "total": 0.75}}  # fmt: skip


def test_ok_result_round_trips_exactly() -> None:
    res = ok_result()
    fix = over_the_wire(convert.fix_from_locate_result(
        res, header=hdr(), t_ns=T0 + 8, bundle_id="b-1", request_id="gui-7"))  # fmt: skip
    assert fix.ok and fix.failure == pb.FAILURE_KIND_NONE and fix.t_ns == T0 + 8
    assert (fix.bundle_id, fix.request_id, fix.method) == ("b-1", "gui-7", "tdlt")
    assert (fix.stars_matched, fix.horizon_points, fix.rms_px) == (23, 1456, 0.3141592653589793)
    back = convert.locate_result_from_fix(fix)
    for k in ("ok", "reason", "lat_deg", "lon_deg", "height_m", "position_body_m",
              "covariance_enu_m2", "elapsed_s", "truth_error_m"):  # fmt: skip
        assert back[k] == res[k], k
    assert list(back["elapsed_s"]) == list(res["elapsed_s"])  # order kept
    assert bits(back["covariance_enu_m2"]).tolist() == bits(res["covariance_enu_m2"]).tolist()
    assert back["method"] == "tdlt"


def test_ok_result_without_covariance_or_timer() -> None:
    res = ok_result()
    res["covariance_enu_m2"] = None
    res["elapsed_s"] = {}
    del res["truth_error_m"]
    fix = over_the_wire(convert.fix_from_locate_result(res, header=hdr(), t_ns=T0))
    assert len(fix.covariance_enu_m2) == 0 and len(fix.elapsed) == 0
    assert not fix.HasField("truth_error")
    back = convert.locate_result_from_fix(fix)
    assert back["covariance_enu_m2"] is None and back["elapsed_s"] == {}
    assert "truth_error_m" not in back


@pytest.mark.parametrize(
    ("stage", "stage_reason", "reason", "kind"),
    [
        ("stars", "too few stars (3)", "stars: too few stars (3)", pb.FAILURE_KIND_STARS),
        ("imu", "gap of 0.2 s", "imu: gap of 0.2 s", pb.FAILURE_KIND_SLEW),
        ("horizon", "no horizon", "horizon: no horizon", pb.FAILURE_KIND_HORIZON),
        ("solve", "did not converge", "solve: did not converge", pb.FAILURE_KIND_SOLVE),
        ("solve", "prior outside the DEM", "solve: the prior 25.5, 30.5 is outside the DEM",
         pb.FAILURE_KIND_PRIOR),
    ],
)  # fmt: skip
def test_failed_result_keeps_reason_and_kind(stage: str, stage_reason: str, reason: str,
                                             kind: int) -> None:  # fmt: skip
    res = failed_result(stage, stage_reason, reason)
    fix = over_the_wire(convert.fix_from_locate_result(res, header=hdr(), t_ns=T0))
    assert not fix.ok and fix.reason == reason and fix.failure == kind
    assert not fix.HasField("lat_deg") and len(fix.position_body_m) == 0
    back = convert.locate_result_from_fix(fix)
    for k in ("ok", "reason", "lat_deg", "lon_deg", "height_m", "position_body_m",
              "covariance_enu_m2", "elapsed_s"):  # fmt: skip
        assert back[k] == res[k], k


def test_failure_kind_from_the_reason_when_stages_are_missing() -> None:
    assert convert.failure_kind_from_locate_result({"ok": False, "reason": "imu: x"}) == (
        pb.FAILURE_KIND_SLEW
    )
    assert convert.failure_kind_from_locate_result({"ok": False, "reason": "??"}) == (
        pb.FAILURE_KIND_INTERNAL
    )


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda r: r.__setitem__("covariance_enu_m2", [[1.0, 0.0], [0.0, 1.0]]),
         "covariance_enu_m2 must hold 9 values"),
        (lambda r: r.__setitem__("covariance_enu_m2", np.eye(3) - 2 * np.eye(3)),
         "is negative"),
        (lambda r: r.__setitem__("position_body_m", [1.0, 2.0]),
         "position_body_m must hold 3 values"),
        (lambda r: r.__setitem__("height_m", math.nan), "height_m must be finite"),
        (lambda r: r.__setitem__("lat_deg", None), "ok without lat_deg"),
        (lambda r: r["elapsed_s"].__setitem__("solve", -1.0), "elapsed"),
    ],
)  # fmt: skip
def test_results_that_cannot_be_a_fix_are_refused(edit: Any, match: str) -> None:
    res = copy.deepcopy(ok_result())
    edit(res)
    with pytest.raises(MalformedMessage, match=match):
        convert.fix_from_locate_result(res, header=hdr(), t_ns=T0)


def test_a_received_fix_with_a_short_covariance_is_malformed() -> None:
    fix = convert.fix_from_locate_result(ok_result(), header=hdr(), t_ns=T0)
    del fix.covariance_enu_m2[8]
    with pytest.raises(MalformedMessage, match="covariance_enu_m2 must hold 0 or 9"):
        convert.locate_result_from_fix(fix)


# -- Integrity (the locate result's "integrity" object) ----------------------------------------


def integrity(status: str, n_hypotheses: int = 1, **kw: Any) -> dict[str, Any]:
    """``core.integrity.Integrity.to_json()`` of a fix at ok_result()'s position."""
    from horizon_nav.core.integrity.model import Hypothesis, Integrity

    res = ok_result()
    hyps = tuple(
        Hypothesis(p_body=np.asarray(res["position_body_m"]), lat_deg=res["lat_deg"] + 0.004 * i,
                   lon_deg=res["lon_deg"] - 0.003 * i, cost=0.5 + 0.01 * i,
                   covariance_enu_m2=np.array([[4.0 + i, 0.5], [0.5, 6.25]]))
        for i in range(n_hypotheses)
    )  # fmt: skip
    args: dict[str, Any] = dict(status=status, hpl_m=23.4, integrity_risk=1e-5,
                                test_statistic=1380.5, threshold=1523.25, hypotheses=hyps,
                                dof=1450)  # fmt: skip
    args.update(kw)
    return Integrity(**args).to_json()


@pytest.mark.parametrize(
    ("status", "n", "reason", "want"),
    [("ok", 1, None, pb.INTEGRITY_STATUS_OK),
     ("ambiguous", 2, "two valleys: press again facing 120", pb.INTEGRITY_STATUS_AMBIGUOUS)],
)  # fmt: skip
def test_integrity_of_an_ok_fix_round_trips(status: str, n: int, reason: str | None,
                                            want: int) -> None:  # fmt: skip
    res = ok_result()
    res["integrity"] = integrity(status, n, reason=reason, hidden_fraction=0.25)
    fix = over_the_wire(convert.fix_from_locate_result(res, header=hdr(), t_ns=T0))
    g = fix.integrity
    assert fix.HasField("integrity") and g.status == want and len(g.hypotheses) == n
    assert (g.hpl_m, g.integrity_risk, g.dof, g.hidden_fraction) == (23.4, 1e-5, 1450, 0.25)
    assert list(g.hypotheses[-1].covariance_enu_m2) == [4.0 + n - 1, 0.5, 0.5, 6.25]
    assert convert.locate_result_from_fix(fix)["integrity"] == res["integrity"]


def test_a_fault_is_a_failed_fix_with_its_integrity() -> None:
    res = failed_result("solve", "integrity fault", "solve: the horizon does not fit")
    why = "the camera moved between the images: press again"
    res["integrity"] = integrity("fault", 0, hpl_m=math.inf, threshold=math.nan, reason=why,
                                 fault="attitude")  # fmt: skip
    fix = over_the_wire(convert.fix_from_locate_result(res, header=hdr(), t_ns=T0))
    assert not fix.ok and fix.failure == pb.FAILURE_KIND_SOLVE
    assert fix.integrity.status == pb.INTEGRITY_STATUS_FAULT and fix.integrity.fault == "attitude"
    assert not fix.integrity.HasField("hpl_m") and not fix.integrity.HasField("threshold")
    assert fix.integrity.reason.startswith("the camera moved")
    back = convert.locate_result_from_fix(fix)["integrity"]
    assert back == res["integrity"] and back["hpl_m"] is None


def test_a_result_without_integrity_leaves_the_field_unset() -> None:
    for res in (ok_result(), {**ok_result(), "integrity": None}):
        fix = over_the_wire(convert.fix_from_locate_result(res, header=hdr(), t_ns=T0))
        assert not fix.HasField("integrity")
        assert convert.locate_result_from_fix(fix)["integrity"] is None


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda g: g.update(status="fault", reason="x"), "ok with integrity status FAULT"),
        (lambda g: g.update(status="maybe"), "status 'maybe' is not one of"),
        (lambda g: g.update(hpl_m=-1.0), r"integrity.hpl_m = -1.0 is outside"),
        (lambda g: g["hypotheses"][0].update(covariance_enu_m2=[1.0, 2.0, 3.0]),
         r"hypotheses\[0\].covariance_enu_m2 must hold 4 values"),
        (lambda g: g["hypotheses"][0].update(covariance_enu_m2=[[1.0, 2.0], [0.0, 1.0]]),
         "not symmetric"),
        (lambda g: g["hypotheses"][0].update(lat_deg=91.0), "lat_deg = 91.0 is outside"),
    ],
)  # fmt: skip
def test_integrity_that_cannot_be_sent_is_refused(edit: Any, match: str) -> None:
    res = ok_result()
    res["integrity"] = integrity("ok")
    edit(res["integrity"])
    with pytest.raises(MalformedMessage, match=match):
        convert.fix_from_locate_result(res, header=hdr(), t_ns=T0)


def test_a_fault_without_a_reason_is_malformed() -> None:
    fix = convert.fix_from_locate_result(failed_result("solve", "x", "solve: x"), header=hdr(),
                                         t_ns=T0)  # fmt: skip
    fix.integrity.status = pb.INTEGRITY_STATUS_FAULT
    fix.integrity.integrity_risk = 1e-5
    with pytest.raises(MalformedMessage, match="FAULT without a reason"):
        over_the_wire(fix)
    fix.integrity.status = 7  # a newer status: passes
    assert over_the_wire(fix).integrity.status == 7
    assert convert.integrity_json_from_message(fix.integrity)["status"] == "unknown"


# -- ImuBatch <-> ImuSamples ------------------------------------------------------------------


def random_samples(n: int) -> ImuSamples:
    rng = np.random.default_rng(SEED)
    t = T0 + np.cumsum(rng.integers(900_000, 1_100_000, size=n))
    g = rng.normal(scale=0.5, size=(n, 3))
    a = rng.normal(scale=2.0, size=(n, 3)) + np.array([0.0, 0.0, 1.62])
    g[0, 0], a[0, 1] = -0.0, 5e-324  # sign of zero and subnormals kept
    return ImuSamples.from_arrays(t, g, a)


def test_imu_samples_round_trip_bit_for_bit() -> None:
    s = random_samples(1000)
    batch = over_the_wire(convert.imu_batch_from_samples(s, header=hdr(), sensor="icm42688"))
    assert batch.sensor == "icm42688" and len(batch.t_ns) == 1000
    back = convert.imu_samples_from_batch(batch)
    assert back.t_ns.dtype == np.int64 and back.gyro_rad_s.dtype == np.float64
    np.testing.assert_array_equal(back.t_ns, s.t_ns)
    assert np.array_equal(bits(back.gyro_rad_s), bits(s.gyro_rad_s))
    assert np.array_equal(bits(back.accel_m_s2), bits(s.accel_m_s2))
    # row-major interleaving: sample 1's x, y, z follow sample 0's
    assert list(batch.gyro_rad_s[3:6]) == s.gyro_rad_s[1].tolist()


@pytest.mark.parametrize("samples", [None, "empty", "one"])
def test_empty_and_single_sample_batches(samples: Any) -> None:
    if samples == "empty":
        samples = ImuSamples(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    elif samples == "one":
        samples = ImuSamples(np.array([T0]), np.array([[0.1, 0.2, 0.3]]), np.ones((1, 3)))
    batch = over_the_wire(convert.imu_batch_from_samples(samples, header=hdr(), sensor="sim"))
    back = convert.imu_samples_from_batch(batch)
    n = 0 if samples is None else len(samples)
    assert len(back) == n and back.gyro_rad_s.shape == (n, 3) and back.accel_m_s2.shape == (n, 3)
    if n:
        np.testing.assert_array_equal(back.gyro_rad_s, samples.gyro_rad_s)


def test_bad_imu_batches_are_malformed() -> None:
    batch = convert.imu_batch_from_samples(random_samples(5), header=hdr(), sensor="x")
    batch.t_ns[3] = batch.t_ns[1]
    with pytest.raises(MalformedMessage, match="not strictly increasing at index 3"):
        convert.imu_samples_from_batch(batch)
    batch = convert.imu_batch_from_samples(random_samples(5), header=hdr(), sensor="x")
    del batch.accel_m_s2[-1]
    with pytest.raises(MalformedMessage, match="accel_m_s2 must hold 15 values, got 14"):
        convert.imu_samples_from_batch(batch)
    bad = ImuSamples(np.array([T0, T0 + 1]), np.array([[0, 0, np.inf], [0, 0, 0]], float),
                     np.zeros((2, 3)))  # fmt: skip
    with pytest.raises(MalformedMessage, match=r"gyro_rad_s\[2\] = inf"):
        convert.imu_batch_from_samples(bad, header=hdr(), sensor="x")


# -- Image <-> uint16 array -------------------------------------------------------------------


def test_uint16_image_round_trips_exactly_through_png16() -> None:
    rng = np.random.default_rng(SEED)
    img = rng.integers(0, 65536, size=(37, 53), dtype=np.uint16)
    img[0, 0], img[-1, -1] = 0, 65535
    msg = over_the_wire(convert.image_from_array(
        img, header=hdr(), kind=pb.IMAGE_KIND_STAR, t_ns=T0 + 5, exposure_s=0.8, gain=4.0,
        saturated_dn=4095 * 16, bundle_id="b-1"))  # fmt: skip
    assert (msg.width_px, msg.height_px, msg.bit_depth) == (53, 37, 16)
    assert msg.encoding == pb.IMAGE_ENCODING_PNG16 and msg.data[:4] == b"\x89PNG"
    assert (msg.t_ns, msg.exposure_s, msg.gain, msg.saturated_dn) == (T0 + 5, 0.8, 4.0, 65520)
    back = convert.array_from_image(msg)
    assert back.dtype == np.uint16 and back.shape == img.shape
    np.testing.assert_array_equal(back, img)
    assert not msg.HasField("thumbnail")


def test_image_from_frame_with_a_thumbnail() -> None:
    img = np.full((300, 400), 1000, np.uint16)
    img[100:, :] = 30000  # a horizon: bright ground below a dark sky
    frame = Frame(image=img[::-1][::-1], t_ns=T0, exposure_s=0.002, gain=1.5, saturated_dn=60000)
    msg = over_the_wire(convert.image_from_frame(frame, header=hdr(), kind=pb.IMAGE_KIND_HORIZON,
                                                 thumbnail_max_px=64))  # fmt: skip
    np.testing.assert_array_equal(convert.array_from_image(msg), img)
    assert (msg.exposure_s, msg.gain, msg.saturated_dn) == (0.002, 1.5, 60000)
    t = msg.thumbnail
    assert t.encoding == pb.IMAGE_ENCODING_JPEG and (t.width_px, t.height_px) == (64, 48)
    thumb = convert.array_from_thumbnail(t)
    assert thumb.shape == (48, 64) and thumb.dtype == np.uint8
    assert thumb[:10].mean() < 40 and thumb[-10:].mean() > 215  # sky dark, ground bright


def test_star_thumbnail_keeps_a_single_bright_pixel_visible() -> None:
    img = np.full((512, 512), 200, np.uint16)
    img[301, 157] = 50000
    t = convert.thumbnail_from_array(img, max_px=64, kind=pb.IMAGE_KIND_STAR)
    thumb = convert.array_from_thumbnail(t)
    r, c = 301 // 8, 157 // 8  # where the star lands at 1/8 scale
    assert thumb[r - 1 : r + 2, c - 1 : c + 2].max() > 200
    assert np.median(thumb) < 20


def test_images_that_do_not_match_their_message_are_malformed() -> None:
    img = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    msg = convert.image_from_array(img, header=hdr(), kind=pb.IMAGE_KIND_HORIZON, t_ns=T0,
                                   exposure_s=0.01, gain=1.0)  # fmt: skip
    wrong = pb.Image()
    wrong.CopyFrom(msg)
    wrong.width_px = 5
    with pytest.raises(MalformedMessage, match=r"the PNG is 4 x 3 px, 16-bit.*says 5 x 3 px"):
        convert.array_from_image(wrong)
    wrong.CopyFrom(msg)
    wrong.data = msg.data[: len(msg.data) // 2]
    with pytest.raises(MalformedMessage, match="does not decode"):
        convert.array_from_image(wrong)
    wrong.data = b"not a png at all, just text" * 3
    with pytest.raises(MalformedMessage, match="data is not a PNG"):
        convert.array_from_image(wrong)
    wrong.CopyFrom(msg)
    wrong.width_px, wrong.height_px = 100_000, 100_000
    with pytest.raises(MalformedMessage, match="over the 100000000-pixel limit"):
        convert.array_from_image(wrong)
    wrong.CopyFrom(msg)
    wrong.encoding = 17
    with pytest.raises(MalformedMessage, match="cannot decode encoding 17"):
        convert.array_from_image(wrong)
    for bad in (img.astype(np.uint8), img[None], np.zeros((0, 4), np.uint16)):
        with pytest.raises(MalformedMessage, match="non-empty 2-D uint16"):
            convert.image_from_array(bad, header=hdr(), kind=pb.IMAGE_KIND_STAR, t_ns=T0,
                                     exposure_s=0.1, gain=1.0)  # fmt: skip


def test_a_jpeg_image_decodes_to_uint8() -> None:
    import cv2

    img = np.tile(np.arange(0, 256, 8, dtype=np.uint8), (16, 1))
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    msg = pb.Image(header=hdr(), kind=pb.IMAGE_KIND_HORIZON, encoding=pb.IMAGE_ENCODING_JPEG,
                   data=buf.tobytes(), width_px=32, height_px=16, bit_depth=8, t_ns=T0,
                   exposure_s=0.01, gain=1.0)  # fmt: skip
    out = convert.array_from_image(over_the_wire(msg))
    assert out.dtype == np.uint8 and out.shape == (16, 32)
    assert np.abs(out.astype(int) - img).max() < 12
    msg.height_px = 17
    with pytest.raises(MalformedMessage, match="the JPEG is 32 x 16 px; the message says 32 x 17"):
        convert.array_from_image(msg)
    msg.height_px = 16
    msg.data = b"\xff\xd8\xff\xd9"
    with pytest.raises(MalformedMessage, match="not a JPEG"):
        convert.array_from_image(msg)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    msg.data = buf.tobytes()
    assert convert.array_from_image(msg).shape == (16, 32)


# -- HorizonPoints ----------------------------------------------------------------------------


def test_horizon_points_round_trip() -> None:
    rng = np.random.default_rng(SEED)
    uv = np.column_stack([np.arange(50.0), 600 + rng.normal(size=50)])
    pred = uv + rng.normal(scale=0.1, size=uv.shape)
    pred[7] = np.nan
    res = rng.normal(size=50)
    res[7] = np.nan
    msg = over_the_wire(convert.horizon_points_from_arrays(
        uv, header=hdr(), t_ns=T0, bundle_id="b", sigma_px=np.full(50, 0.25),
        uv_predicted_px=pred, residual_px=res))  # fmt: skip
    back = convert.arrays_from_horizon_points(msg)
    np.testing.assert_array_equal(back.uv_observed_px, uv)
    np.testing.assert_array_equal(back.uv_predicted_px, pred)  # NaN where NaN
    np.testing.assert_array_equal(back.residual_px, res)
    np.testing.assert_array_equal(back.sigma_px, np.full(50, 0.25))
    only = convert.arrays_from_horizon_points(
        convert.horizon_points_from_arrays(uv[:3], header=hdr(), t_ns=T0)
    )
    assert only.uv_predicted_px is None and only.sigma_px is None and only.residual_px is None
    with pytest.raises(MalformedMessage, match="uv_observed_px must be"):
        convert.horizon_points_from_arrays(uv.T, header=hdr(), t_ns=T0)
    with pytest.raises(MalformedMessage, match="residual_px must hold 0 or 50"):
        convert.horizon_points_from_arrays(uv, header=hdr(), t_ns=T0, residual_px=res[:-1])


# -- Track <-> FilterState --------------------------------------------------------------------


def test_filter_state_round_trips_exactly() -> None:
    rng = np.random.default_rng(SEED)
    ekf = NavigationEkf()
    p0 = geodetic_to_body(math.radians(25.5), math.radians(30.5), -1840.0, MOON)
    ekf.initialize(T0, p0, np.eye(3) * 100.0)
    accepted = rejected = 0
    last = None
    for k in range(1, 6):
        z = p0 + rng.normal(scale=3.0, size=3) + (5000.0 if k == 4 else 0.0)
        last = ekf.update_position(T0 + k * 10**9, z, np.eye(3) * 9.0)
        accepted += last.accepted
        rejected += not last.accepted
    assert rejected == 1
    state = ekf.state
    msg = over_the_wire(convert.track_from_filter_state(
        state, header=hdr(), fixes_accepted=accepted, fixes_rejected=rejected, last=last,
        body=MOON))  # fmt: skip
    back = convert.filter_state_from_track(msg)
    assert back.t_ns == state.t_ns
    assert np.array_equal(bits(back.x), bits(state.x))
    assert np.array_equal(bits(back.P), bits(state.P))
    assert list(msg.covariance_si[6:12]) == state.P[1].tolist()  # row-major
    assert (msg.fixes_accepted, msg.fixes_rejected) == (4, 1)
    assert msg.last_nis == last.nis and msg.last_gate == last.gate and msg.last_accepted
    lat, lon, h = body_to_geodetic(state.x[:3], MOON)
    assert (msg.lat_deg, msg.lon_deg, msg.height_m) == (
        math.degrees(float(lat)),
        math.degrees(float(lon)),
        float(h),
    )


def test_track_before_any_fix_and_without_a_body() -> None:
    ekf = NavigationEkf(gate_probability=None)
    ekf.initialize(T0, [1737400.0, 0.0, 0.0], np.eye(3))
    msg = over_the_wire(convert.track_from_filter_state(ekf.state, header=hdr()))
    assert not msg.HasField("last_nis") and not msg.HasField("lat_deg")
    out = ekf.update_position(T0 + 10**9, [1737401.0, 0.0, 0.0], np.eye(3))
    msg = over_the_wire(convert.track_from_filter_state(ekf.state, header=hdr(), last=out))
    assert msg.last_gate == math.inf


def test_bad_tracks_are_malformed() -> None:
    ekf = NavigationEkf()
    ekf.initialize(T0, [1737400.0, 0.0, 0.0], np.eye(3))
    msg = convert.track_from_filter_state(ekf.state, header=hdr())
    del msg.covariance_si[35]
    with pytest.raises(MalformedMessage, match="covariance_si must hold 36 values, got 35"):
        convert.filter_state_from_track(msg)
    msg = convert.track_from_filter_state(ekf.state, header=hdr())
    msg.velocity_body_m_s[1] = math.nan
    with pytest.raises(MalformedMessage, match=r"velocity_body_m_s\[1\] = nan"):
        convert.filter_state_from_track(msg)


# -- commands, config, log --------------------------------------------------------------------


def test_set_prior_to_bundle_prior() -> None:
    msg = over_the_wire(pb.SetPrior(header=hdr(), lat_deg=-12.25, lon_deg=359.5, sigma_m=750.0))
    prior = convert.bundle_prior_from_set_prior(msg)
    assert (prior.lat_deg, prior.lon_deg, prior.sigma_m) == (-12.25, 359.5, 750.0)
    msg.sigma_m = -1.0
    with pytest.raises(MalformedMessage, match="sigma_m"):
        convert.bundle_prior_from_set_prior(msg)


def test_config_round_trip_and_tampering() -> None:
    text = '[device]\nid = "hn-0001"\n# ±1 °C\n'
    msg = over_the_wire(convert.config_from_toml(text, header=hdr(), schema_version=3,
                                                 software_version="0.1.0"))  # fmt: skip
    assert convert.toml_from_config(msg) == text
    msg.toml = text.replace("0001", "0002")
    with pytest.raises(MalformedMessage, match="does not match the text"):
        convert.toml_from_config(msg)
    with pytest.raises(MalformedMessage, match="toml does not parse"):
        convert.config_from_toml("[device", header=hdr(), schema_version=1)
    empty = convert.config_from_toml("", header=hdr(), schema_version=1)
    # FIPS 180-2's SHA-256 of the empty string
    assert empty.sha256 == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"


def test_log_from_a_record() -> None:
    rec = logging.LogRecord("horizon_nav.appliance.capture", logging.WARNING, __file__, 1,
                            "exposure %.1f s clipped %d px", (0.8, 12), None)  # fmt: skip
    rec.created = 1_773_000_000.123456
    msg = over_the_wire(convert.log_from_record(rec, header=hdr()))
    assert msg.level == pb.LOG_LEVEL_WARNING and msg.logger == "horizon_nav.appliance.capture"
    assert msg.message == "exposure 0.8 s clipped 12 px"
    assert msg.t_ns == 1_773_000_000_123_456_000
    try:
        raise OSError("bus error")
    except OSError:
        rec = logging.LogRecord("x", logging.ERROR, __file__, 1, "read failed", None,
                                sys.exc_info())  # fmt: skip
    msg = convert.log_from_record(rec, header=hdr())
    assert msg.level == pb.LOG_LEVEL_ERROR
    assert msg.message.startswith("read failed\nTraceback") and "OSError: bus error" in msg.message


@pytest.mark.parametrize(
    ("levelno", "level"),
    [(logging.DEBUG, pb.LOG_LEVEL_DEBUG), (5, pb.LOG_LEVEL_DEBUG),
     (logging.INFO, pb.LOG_LEVEL_INFO), (25, pb.LOG_LEVEL_INFO),
     (logging.WARNING, pb.LOG_LEVEL_WARNING),
     (logging.ERROR, pb.LOG_LEVEL_ERROR), (logging.CRITICAL, pb.LOG_LEVEL_CRITICAL)],
)  # fmt: skip
def test_log_levels(levelno: int, level: int) -> None:
    assert convert.log_level_from_logging(levelno) == level
    if levelno in (10, 20, 30, 40, 50):
        assert convert.logging_level_from_log_level(level) == levelno
