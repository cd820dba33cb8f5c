"""Fuzzing the capture-bundle reader: a small valid bundle (64 x 64 images, 40 IMU samples,
truth.json, gnss.json) is damaged the ways a pulled SD card, a crash or a hand edit damage one
(truncated and bit-flipped PNGs, PNG headers that lie, imu.csv with missing columns, NaN, text,
rows out of order, bundle.json with wrong types, missing keys, a newer version, garbage in the
optional JSON files). `read_bundle` either reads it or raises `BundleError` naming the file;
never IndexError, KeyError, TypeError, OverflowError, RecursionError or a bare ValueError.

Deterministic (``derandomize``, no example database): the same examples run in CI every time.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import tempfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from horizon_nav.core.bundle import (
    Bundle,
    BundleError,
    BundleInfo,
    Exposure,
    Prior,
    read_bundle,
    write_bundle,
)
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.imu import ImuSamples

T0 = 1_790_000_000_000_000_000
SIZE = 64
FUZZ = settings(max_examples=80, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])  # fmt: skip

GNSS = {"receiver": "nmea:/dev/ttyAMA0", "fixes": [
    {"t_ns": T0 + i * 1_000_000_000, "lat_deg": 37.4 + 1e-6 * i, "lon_deg": -122.1,
     "height_m": 30.0, "quality": 1, "hdop": 0.9, "satellites": 9, "received_t_ns": T0 + i}
    for i in range(3)]}  # fmt: skip


def _info() -> BundleInfo:
    camera = CameraModel(width_px=SIZE, height_px=SIZE, fx_px=60.0, fy_px=60.0, cx_px=31.5,
                         cy_px=31.5)  # fmt: skip
    return BundleInfo(
        bundle_id="b-fuzz", device_id="hn-fuzz", software_version="0.test", created_t_ns=T0,
        body="earth", camera=camera, R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", T0, 0.2, 4.0),
        horizon=Exposure("horizon.png", T0 + 5_000_000_000, 0.01),
        imu_file="imu.csv", imu_sensor="sim", prior=Prior(37.4, -122.1, None, 300.0),
        config={"imu": {"rate_hz": 200}},
    )  # fmt: skip


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(7)
    img = rng.integers(0, 65535, (SIZE, SIZE), dtype=np.uint16)
    n = 40
    imu = ImuSamples.from_arrays(T0 + np.arange(n) * 5_000_000, rng.normal(0, 1e-3, (n, 3)),
                                 rng.normal(0, 1, (n, 3)))  # fmt: skip
    path = tmp_path_factory.mktemp("fuzz") / "b"
    return write_bundle(path, _info(), star=img, horizon=img[::-1].copy(), imu=imu,
                        truth={"t_ns": T0, "lat_deg": 37.4}, gnss=GNSS)  # fmt: skip


@contextmanager
def _damaged(template: Path, damage: Callable[[Path], None]) -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "b"
        shutil.copytree(template, path)
        damage(path)
        yield path


def _read_or_named_error(path: Path, *names: str) -> Bundle | None:
    """The bundle, or None after checking the `BundleError` names the bundle and one of
    ``names``. Any other exception fails the test."""
    try:
        bundle = read_bundle(path)
    except BundleError as exc:
        msg = str(exc)
        assert str(path) in msg, f"the error does not name the bundle: {msg!r}"
        assert any(n in msg for n in names), f"the error names none of {names}: {msg!r}"
        assert len(msg) < 2000, f"an error of {len(msg)} characters"
        return None
    _check_sane(bundle)
    return bundle


def _check_sane(b: Bundle) -> None:
    """What a bundle that reads guarantees its users."""
    assert b.star.shape == b.horizon.shape == (b.info.camera.height_px, b.info.camera.width_px)
    assert b.star.dtype == b.horizon.dtype == np.uint16
    assert len(b.imu) >= 2 and np.all(np.diff(b.imu.t_ns) > 0)
    assert np.isfinite(b.imu.gyro_rad_s).all() and np.isfinite(b.imu.accel_m_s2).all()
    p = b.info.prior
    assert -90 <= p.lat_deg <= 90 and math.isfinite(p.lon_deg)
    assert 0 < p.sigma_horizontal_m < math.inf
    for e in (b.info.star, b.info.horizon):
        assert 0 < e.exposure_s < math.inf and 0 <= e.gain < math.inf
    assert b.truth is None or isinstance(b.truth, dict)
    assert b.result is None or isinstance(b.result, dict)


def test_the_template_reads(template: Path) -> None:
    b = read_bundle(template)
    assert b.star.shape == (SIZE, SIZE) and len(b.imu) == 40 and b.gnss is not None


# --------------------------------------------------------------------------- PNG


def _chunk(kind: bytes, body: bytes) -> bytes:
    return len(body).to_bytes(4, "big") + kind + body + zlib.crc32(kind + body).to_bytes(4, "big")


def _with_ihdr(png: bytes, *, width: int, height: int, depth: int, colour: int) -> bytes:
    """``png`` with its header rewritten (and its CRC fixed, so only the values lie)."""
    ihdr = (width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([depth, colour])
            + png[26:29])  # fmt: skip
    return png[:8] + _chunk(b"IHDR", ihdr) + png[33:]


png_damage = st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, 4000)),
    st.tuples(
        st.just("flip"),
        st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1, max_size=8),
    ),
    st.tuples(st.just("random"), st.binary(max_size=200)),
    st.tuples(st.just("random-after-header"), st.binary(max_size=200)),
    st.tuples(
        st.just("ihdr"),
        st.tuples(
            st.sampled_from([0, 1, 63, 64, 65, 2**16, 2**31 - 1, 2**32 - 1]),
            st.sampled_from([0, 1, 64, 100_000, 2**32 - 1]),
            st.sampled_from([1, 2, 4, 8, 16, 32]),
            st.sampled_from([0, 2, 3, 4, 6, 7]),
        ),
    ),
)


@FUZZ
@given(which=st.sampled_from(["star.png", "horizon.png"]), damage=png_damage)
def test_damaged_png_is_a_bundle_error_naming_it(template: Path, which: str,
                                                 damage: tuple[str, Any]) -> None:  # fmt: skip
    kind, arg = damage

    def apply(p: Path) -> None:
        f = p / which
        data = bytearray(f.read_bytes())
        if kind == "truncate":
            data = data[: arg % len(data)]
        elif kind == "flip":
            for i, x in arg:
                data[i % len(data)] ^= x
        elif kind == "random":
            data = bytearray(arg)
        elif kind == "random-after-header":
            data = data[:33] + arg
        else:
            w, h, depth, colour = arg
            data = bytearray(_with_ihdr(bytes(data), width=w, height=h, depth=depth,
                                        colour=colour))  # fmt: skip
        f.write_bytes(bytes(data))

    with _damaged(template, apply) as path:
        _read_or_named_error(path, which)


def test_a_png_header_claiming_a_huge_image_is_refused_before_decoding(template: Path) -> None:
    # 2^31 x 2^31 px: refused from the header (no allocation), naming the file and the sizes
    def apply(p: Path) -> None:
        f = p / "star.png"
        f.write_bytes(_with_ihdr(f.read_bytes(), width=2**31 - 1, height=2**31 - 1, depth=16,
                                 colour=0))  # fmt: skip

    with (
        _damaged(template, apply) as path,
        pytest.raises(BundleError, match=r"star.png: the image is 2147483647 x 2147483647"),
    ):
        read_bundle(path)


def test_an_8_bit_png_of_the_right_size_is_refused(template: Path) -> None:
    import cv2

    def apply(p: Path) -> None:
        _ok, enc = cv2.imencode(".png", np.zeros((SIZE, SIZE), np.uint8))
        (p / "horizon.png").write_bytes(enc.tobytes())

    with (
        _damaged(template, apply) as path,
        pytest.raises(BundleError, match=r"horizon.png: expected a 16-bit grey PNG"),
    ):
        read_bundle(path)


# --------------------------------------------------------------------------- imu.csv

cell = st.one_of(
    st.sampled_from(["", "nan", "NaN", "inf", "-inf", "1e999", "-1e999", "9" * 30, "-" + "9" * 30,
                     "0x10", "1_000", " 1", "abc", "\x00", "1e-400", "0", "-1", "1.5"]),
    st.text(max_size=12),
)  # fmt: skip

imu_damage = st.one_of(
    st.tuples(st.just("cell"), st.tuples(st.integers(0, 100), st.integers(0, 6), cell)),
    st.tuples(st.just("drop-column"), st.integers(0, 6)),
    st.tuples(st.just("rename-column"), st.tuples(st.integers(0, 6), st.text(max_size=12))),
    st.tuples(st.just("swap-rows"), st.tuples(st.integers(1, 40), st.integers(1, 40))),
    st.tuples(st.just("short-row"), st.tuples(st.integers(1, 40), st.integers(0, 6))),
    st.tuples(st.just("keep-rows"), st.integers(0, 3)),
    st.tuples(st.just("truncate"), st.integers(0, 5000)),
    st.tuples(st.just("random"), st.binary(max_size=300)),
    st.tuples(st.just("text"), st.text(max_size=300)),
)


def _rows(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def _csv(rows: list[list[str]]) -> str:
    out = io.StringIO()
    csv.writer(out).writerows(rows)
    return out.getvalue()


@FUZZ
@given(damage=imu_damage)
def test_damaged_imu_csv_is_a_bundle_error_naming_it(template: Path,
                                                     damage: tuple[str, Any]) -> None:  # fmt: skip
    kind, arg = damage

    def apply(p: Path) -> None:
        f = p / "imu.csv"
        text = f.read_text()
        rows = _rows(text)
        if kind == "cell":
            r, c, v = arg
            rows[1 + r % (len(rows) - 1)][c] = v
        elif kind == "drop-column":
            rows = [r[:arg] + r[arg + 1 :] for r in rows]
        elif kind == "rename-column":
            rows[0][arg[0]] = arg[1]
        elif kind == "swap-rows":
            rows[arg[0]], rows[arg[1]] = rows[arg[1]], rows[arg[0]]
        elif kind == "short-row":
            rows[arg[0]] = rows[arg[0]][: arg[1]]
        elif kind == "keep-rows":
            rows = rows[:arg]
        if kind == "truncate":
            f.write_text(text[: arg % len(text)])
        elif kind == "random":
            f.write_bytes(arg)
        elif kind == "text":
            f.write_text(arg, encoding="utf-8", errors="surrogatepass")
        else:
            f.write_text(_csv(rows))

    with _damaged(template, apply) as path:
        _read_or_named_error(path, "imu.csv")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        # crashed with OverflowError before the fix
        (lambda rows: rows[5].__setitem__(0, "9" * 30), "time is out of range"),
        # crashed with csv.Error before the fix
        (lambda rows: rows[5].__setitem__(3, "1" * 200_000), "not a readable CSV"),
        (lambda rows: rows[5].__setitem__(2, "nan"), "NaN or inf"),
        (lambda rows: rows.__setitem__(slice(3, 5), [rows[4], rows[3]]), "not strictly"),
        (lambda rows: [r.pop(4) for r in rows], "no accel x column"),
    ],
    ids=["t_ns-beyond-int64", "field-over-128-KiB", "nan", "time-backwards", "missing-column"],
)
def test_imu_csv_regressions(template: Path, edit: Callable[[list[list[str]]], object],
                             message: str) -> None:  # fmt: skip
    def apply(p: Path) -> None:
        rows = _rows((p / "imu.csv").read_text())
        edit(rows)
        (p / "imu.csv").write_text(_csv(rows))

    with (
        _damaged(template, apply) as path,
        pytest.raises(BundleError, match=rf"imu.csv: .*{message}"),
    ):
        read_bundle(path)


def test_imu_csv_that_is_not_utf8_is_a_bundle_error(template: Path) -> None:
    # UnicodeDecodeError is a ValueError, but the message now says what is wrong
    with (
        _damaged(template, lambda p: (p / "imu.csv").write_bytes(b"\xff\xfe\x00" * 50)) as path,
        pytest.raises(BundleError, match=r"imu.csv: .*not UTF-8 text"),
    ):
        read_bundle(path)


# --------------------------------------------------------------------------- JSON files

json_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=10),
    st.sampled_from([10**400, -(10**400), 2**63, -(2**63) - 1, 2**64, 1e308, -0.0, "", "x" * 5000,
                     "../../etc/passwd", "/etc/passwd", "a\x00b", "."]),
)  # fmt: skip
json_value = st.recursive(
    json_scalar,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=8,
)


def _paths(d: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into a JSON document (dict keys and list indices)."""
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += _paths(v, (*prefix, i))
    return out


def _edit(doc: Any, path: tuple[Any, ...], op: str, value: Any) -> None:
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if op == "delete":
        del parent[path[-1]]
    else:
        parent[path[-1]] = value


def _json_damage(doc: Any, choice: int, op: str, value: Any) -> Any:
    paths = _paths(doc)
    if op == "replace-document":
        return value
    _edit(doc, paths[choice % len(paths)], op, value)
    return doc


@FUZZ
@given(choice=st.integers(0, 1000), op=st.sampled_from(["delete", "replace", "replace-document"]),
       value=json_value)  # fmt: skip
def test_bundle_json_with_wrong_types_or_missing_keys_is_a_bundle_error(
    template: Path, choice: int, op: str, value: Any
) -> None:
    doc = json.loads((template / "bundle.json").read_text())
    doc = _json_damage(doc, choice, op, value)

    def apply(p: Path) -> None:
        (p / "bundle.json").write_text(json.dumps(doc))

    with _damaged(template, apply) as path:
        # a renamed image or IMU file is reported as that file, missing
        names = ["bundle.json"] + ([] if op == "replace-document" else
                                   [str(v) for v in _files(doc)])  # fmt: skip
        _read_or_named_error(path, *names)


def _files(doc: Any) -> list[Any]:
    try:
        return [doc[k]["file"] for k in ("star", "horizon", "imu")]
    except (KeyError, TypeError, IndexError):
        return []


@FUZZ
@given(data=st.binary(max_size=400))
def test_bundle_json_of_random_bytes_is_a_bundle_error(template: Path, data: bytes) -> None:
    with _damaged(template, lambda p: (p / "bundle.json").write_bytes(data)) as path:
        _read_or_named_error(path, "bundle.json")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"\xff\xfe{}", "bundle.json: not valid JSON"),  # UnicodeDecodeError before the fix
        (b"[" * 100_000, "bundle.json: not valid JSON"),  # RecursionError before the fix
        (b"1" * 5000, "bundle.json: not valid JSON"),  # ValueError (int digits limit) before
    ],
    ids=["not-utf8", "nested-100000-deep", "5000-digit-integer"],
)
def test_bundle_json_that_is_not_json_regressions(template: Path, text: bytes,
                                                  message: str) -> None:  # fmt: skip
    with (
        _damaged(template, lambda p: (p / "bundle.json").write_bytes(text)) as path,
        pytest.raises(BundleError, match=message),
    ):
        read_bundle(path)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        (("version",), 2, "version 2; this software reads up to 1: update horizon-nav"),
        (("version",), True, "version True"),
        (("version",), "1", "version '1'"),
        # OverflowError before the fix (int() of an infinite float, float() of a huge int)
        (("created_t_ns",), math.inf, "malformed field"),
        (("prior", "lat_deg"), 10**400, "malformed field"),
        (("camera", "fx_px"), 10**400, "malformed field"),
        (("R_imu_from_cam", 0, 0), 10**400, "malformed field"),
        # read without complaint before the fix
        (("prior", "lat_deg"), 1e9, "prior .* is out of range"),
        (("prior", "sigma_horizontal_m"), -1.0, "prior .* is out of range"),
        (("prior", "lon_deg"), math.nan, "prior .* is out of range"),
        (("star", "gain"), math.inf, "star.gain must be >= 0 and finite"),
        (("horizon", "exposure_s"), math.inf, "horizon.exposure_s must be > 0 and finite"),
        (("star", "file"), "/etc/passwd", "star.file must be a file name inside the bundle"),
        (("imu", "file"), "../imu.csv", "imu.file must be a file name inside the bundle"),
        (("star", "file"), ["star.png"], "star.file must be a file name"),
        (("camera", "width_px"), 65, "star.png: the image is 64 x 64 px but the camera model"),
    ],
    ids=lambda v: ".".join(map(str, v)) if isinstance(v, tuple) else str(v)[:12],
)
def test_bundle_json_field_regressions(template: Path, key: tuple[Any, ...], value: Any,
                                       message: str) -> None:  # fmt: skip
    doc = json.loads((template / "bundle.json").read_text())
    _edit(doc, key, "replace", value)
    with (
        _damaged(template, lambda p: (p / "bundle.json").write_text(json.dumps(doc))) as path,
        pytest.raises(BundleError, match=message),
    ):
        read_bundle(path)


@FUZZ
@given(
    which=st.sampled_from(["truth.json", "gnss.json", "result.json"]),
    data=st.one_of(st.binary(max_size=200), json_value.map(lambda v: json.dumps(v).encode())),
)
def test_optional_json_files_of_garbage_are_a_bundle_error(template: Path, which: str,
                                                           data: bytes) -> None:  # fmt: skip
    with _damaged(template, lambda p: (p / which).write_bytes(data)) as path:
        _read_or_named_error(path, which)


@FUZZ
@given(choice=st.integers(0, 1000), op=st.sampled_from(["delete", "replace"]), value=json_value)
def test_gnss_json_with_wrong_fields_is_a_bundle_error(template: Path, choice: int, op: str,
                                                       value: Any) -> None:  # fmt: skip
    doc = _json_damage(json.loads((template / "gnss.json").read_text()), choice, op, value)
    with _damaged(template, lambda p: (p / "gnss.json").write_text(json.dumps(doc))) as path:
        bundle = _read_or_named_error(path, "gnss.json")
        if bundle is not None and bundle.gnss is not None:
            for f in bundle.gnss["fixes"]:
                assert -90 <= f["lat_deg"] <= 90 and math.isfinite(f["height_m"])


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        # OverflowError before the fix
        ("height_m", 10**400, "height_m must be a number within"),
        ("t_ns", 10**400, "t_ns must be an integer within 64 bits"),
        ("hdop", -(10**400), "hdop must be a number within"),
        ("satellites", 1e400, "satellites must be an integer, got inf"),
        ("receiver", "x" * 100_000, None),
    ],
    ids=lambda v: str(v)[:12],
)
def test_gnss_json_regressions(template: Path, field: str, value: Any,
                               message: str | None) -> None:  # fmt: skip
    doc = json.loads((template / "gnss.json").read_text())
    if field == "receiver":
        doc[field] = value
    else:
        doc["fixes"][1][field] = value
    with _damaged(template, lambda p: (p / "gnss.json").write_text(json.dumps(doc))) as path:
        if message is None:
            read_bundle(path)
        else:
            with pytest.raises(BundleError, match=rf"gnss.json: fixes\[1\]: {message}"):
                read_bundle(path)


def test_truth_json_that_is_not_an_object_is_a_bundle_error(template: Path) -> None:
    # a list was handed to the callers (truth_error(bundle.truth, ...)) before the fix
    with (
        _damaged(template, lambda p: (p / "truth.json").write_text("[1, 2]")) as path,
        pytest.raises(BundleError, match=r"truth.json: not a JSON object"),
    ):
        read_bundle(path)
