"""The shared test vectors (tests/vectors): JSON and binary agree both ways, match their
literals, pass the schema's rules, and cover every streamed message."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import json_format

from horizon_nav.msgs import vectors
from horizon_nav.msgs.convert import array_from_image, array_from_thumbnail
from horizon_nav.msgs.encoding import decode, encoding_for
from horizon_nav.msgs.keys import STREAM_MESSAGE
from horizon_nav.msgs.v1 import messages_pb2 as pb

DIR = Path(__file__).resolve().parents[1] / "vectors"
CASES = sorted(p.relative_to(DIR).with_suffix("").as_posix() for p in DIR.glob("*/*.json"))


def message_type(case: str) -> type:
    return getattr(pb, case.split("/")[0])


def test_vectors_exist_for_every_streamed_message_typical_and_edge() -> None:
    names = {c.split("/")[0] for c in CASES}
    assert names == {cls.DESCRIPTOR.name for cls in STREAM_MESSAGE.values()}
    for name in names:
        assert sum(c.startswith(f"{name}/") for c in CASES) >= 2, name
    assert sorted(p.relative_to(DIR).with_suffix("").as_posix()
                  for p in DIR.glob("*/*.binpb")) == CASES  # fmt: skip


@pytest.mark.parametrize("case", CASES)
def test_json_parses_to_exactly_the_binary(case: str) -> None:
    cls = message_type(case)
    msg = json_format.Parse((DIR / f"{case}.json").read_text(encoding="ascii"), cls())
    assert msg.SerializeToString(deterministic=True) == (DIR / f"{case}.binpb").read_bytes()


@pytest.mark.parametrize("case", CASES)
def test_binary_decodes_to_exactly_the_json(case: str) -> None:
    cls = message_type(case)
    msg = cls()
    msg.ParseFromString((DIR / f"{case}.binpb").read_bytes())
    assert vectors.to_json(msg) == (DIR / f"{case}.json").read_text(encoding="ascii")


@pytest.mark.parametrize("case", CASES)
def test_vector_decodes_through_the_receiver_path(case: str) -> None:
    cls = message_type(case)
    payload = (DIR / f"{case}.binpb").read_bytes()
    msg = decode(payload, encoding_for(cls), cls)  # validates too
    assert msg.SerializeToString(deterministic=True) == payload


def test_stored_vectors_match_the_literals() -> None:
    assert vectors.check(DIR) == [], "run python -m horizon_nav.msgs.vectors --write"


def test_vector_check_notices_edits_and_stale_files(tmp_path: Path) -> None:
    assert vectors.write(tmp_path)  # writes everything into an empty directory
    assert vectors.check(tmp_path) == []
    assert vectors.write(tmp_path) == []  # deterministic: nothing to rewrite
    (tmp_path / "Fix" / "ok.binpb").write_bytes(b"")
    (tmp_path / "Fix" / "extra.json").write_text("{}")
    (tmp_path / "Log" / "info.json").unlink()
    assert vectors.check(tmp_path) == ["missing: Log/info.json", "stale: Fix/extra.json",
                                       "differs: Fix/ok.binpb"]  # fmt: skip
    assert vectors.main(["--check", "--dir", str(tmp_path)]) == 1


def test_image_vectors_hold_the_stated_pixels() -> None:
    msg = pb.Image()
    msg.ParseFromString((DIR / "Image" / "horizon_png16_thumbnail.binpb").read_bytes())
    img = array_from_image(msg)  # OpenCV's PNG decoder as the independent reader
    assert img.dtype == np.uint16
    np.testing.assert_array_equal(img, np.array(vectors.HORIZON_PIXELS))
    thumb = array_from_thumbnail(msg.thumbnail)
    np.testing.assert_array_equal(thumb, np.array(vectors.HORIZON_THUMBNAIL_PIXELS))
    msg.ParseFromString((DIR / "Image" / "star_1px_saturated.binpb").read_bytes())
    assert array_from_image(msg).tolist() == vectors.STAR_PIXELS


def test_edge_values_survive() -> None:
    v = vectors.build_vectors()
    imu = pb.ImuBatch()
    imu.ParseFromString((DIR / "ImuBatch" / "single_sample_extremes.binpb").read_bytes())
    assert imu.header.seq == 2**64 - 1 and imu.t_ns[0] == 2**63 - 1
    assert imu.gyro_rad_s[2] == 5e-324 and imu.accel_m_s2[2] == 1.7976931348623157e308
    typical = pb.ImuBatch()
    typical.ParseFromString((DIR / "ImuBatch" / "typical.binpb").read_bytes())
    assert math.copysign(1.0, typical.gyro_rad_s[10]) == -1.0  # -0.0 kept in a packed array
    hp = pb.HorizonPoints()
    hp.ParseFromString((DIR / "HorizonPoints" / "partial_prediction.binpb").read_bytes())
    assert math.isnan(hp.predicted_uv_px[2]) and math.isnan(hp.residual_px[1])
    track = pb.Track()
    track.ParseFromString((DIR / "Track" / "initial_no_gate.binpb").read_bytes())
    assert track.last_gate == math.inf and not track.HasField("lat_deg")
    locate = pb.Locate()
    locate.ParseFromString((DIR / "Locate" / "with_hint.binpb").read_bytes())
    assert locate.HasField("azimuth_hint_deg") and locate.azimuth_hint_deg == 0.0
    failed = v["Fix"]["failed_horizon"]
    assert not failed.HasField("lat_deg") and len(failed.position_body_m) == 0
    assert v["ImuBatch"]["empty"].ByteSize() > 0 and len(v["ImuBatch"]["empty"].t_ns) == 0
