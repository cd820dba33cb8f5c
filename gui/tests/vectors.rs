//! The shared message vectors (`tests/vectors/<Message>/<case>.binpb` + `.json`, written by
//! `python -m horizon_nav.msgs.vectors`): every file decodes with the prost types, encodes
//! back to the same bytes, has the field values its JSON (proto3 JSON mapping) states, and is
//! accepted by the GUI's model (not counted malformed).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use horizon_gui::keys::Stream;
use horizon_gui::model::{Event, Model, Sample};
use horizon_gui::proto;
use prost::Message;
use serde_json::Value;

fn vectors_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/vectors")
}

/// (message dir, case name) -> (binpb bytes, json).
fn load() -> BTreeMap<(String, String), (Vec<u8>, Value)> {
    let mut out = BTreeMap::new();
    let dir = vectors_dir();
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let entry = entry.unwrap();
        if !entry.file_type().unwrap().is_dir() {
            continue;
        }
        let msg = entry.file_name().to_string_lossy().into_owned();
        for f in std::fs::read_dir(entry.path()).unwrap() {
            let p = f.unwrap().path();
            if p.extension().and_then(|e| e.to_str()) != Some("binpb") {
                continue;
            }
            let case = p.file_stem().unwrap().to_string_lossy().into_owned();
            let bytes = std::fs::read(&p).unwrap();
            let json_path = p.with_extension("json");
            let json: Value = serde_json::from_slice(
                &std::fs::read(&json_path).unwrap_or_else(|e| panic!("{}: {e}", json_path.display())),
            )
            .unwrap_or_else(|e| panic!("{}: {e}", json_path.display()));
            out.insert((msg.clone(), case), (bytes, json));
        }
    }
    out
}

// --- proto3 JSON accessors (absent = the default value) ---------------------------------------

fn get<'a>(v: &'a Value, path: &str) -> Option<&'a Value> {
    path.split('.').try_fold(v, |v, k| v.get(k))
}

fn s(v: &Value, path: &str) -> String {
    get(v, path).and_then(Value::as_str).unwrap_or("").to_owned()
}

fn num(x: &Value) -> f64 {
    match x {
        Value::Number(n) => n.as_f64().unwrap(),
        Value::String(t) => match t.as_str() {
            "NaN" => f64::NAN,
            "Infinity" => f64::INFINITY,
            "-Infinity" => f64::NEG_INFINITY,
            t => t.parse().unwrap(),
        },
        other => panic!("not a number: {other}"),
    }
}

fn f(v: &Value, path: &str) -> f64 {
    get(v, path).map(num).unwrap_or(0.0)
}

fn of(v: &Value, path: &str) -> Option<f64> {
    get(v, path).map(num)
}

fn int<T: std::str::FromStr + Default>(x: Option<&Value>) -> T
where
    T::Err: std::fmt::Debug,
{
    match x {
        None => T::default(),
        Some(Value::String(t)) => t.parse().unwrap(),
        Some(Value::Number(n)) => n.to_string().parse().unwrap(),
        Some(other) => panic!("not an integer: {other}"),
    }
}

fn i(v: &Value, path: &str) -> i64 {
    int(get(v, path))
}

fn u(v: &Value, path: &str) -> u64 {
    int(get(v, path))
}

fn u32_(v: &Value, path: &str) -> u32 {
    int(get(v, path))
}

fn ou32(v: &Value, path: &str) -> Option<u32> {
    get(v, path).map(|x| int(Some(x)))
}

fn b(v: &Value, path: &str) -> bool {
    get(v, path).and_then(Value::as_bool).unwrap_or(false)
}

fn has(v: &Value, path: &str) -> bool {
    get(v, path).is_some()
}

fn floats(v: &Value, path: &str) -> Vec<f64> {
    get(v, path).and_then(Value::as_array).map(|a| a.iter().map(num).collect()).unwrap_or_default()
}

fn ints(v: &Value, path: &str) -> Vec<i64> {
    get(v, path)
        .and_then(Value::as_array)
        .map(|a| a.iter().map(|x| int(Some(x))).collect())
        .unwrap_or_default()
}

/// An enum field by name; absent is the zero value.
fn e(v: &Value, path: &str, zero: &str) -> String {
    get(v, path).and_then(Value::as_str).unwrap_or(zero).to_owned()
}

fn bytes(v: &Value, path: &str) -> Vec<u8> {
    base64(get(v, path).and_then(Value::as_str).unwrap_or(""))
}

fn base64(t: &str) -> Vec<u8> {
    let val = |c: u8| -> u32 {
        match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => panic!("not base64: {c}"),
        }
    };
    let clean: Vec<u8> = t.bytes().filter(|c| *c != b'=' && !c.is_ascii_whitespace()).collect();
    let mut out = Vec::new();
    for chunk in clean.chunks(4) {
        let n = chunk.iter().fold(0u32, |acc, c| (acc << 6) | val(*c)) << (6 * (4 - chunk.len()));
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..chunk.len() - 1]);
    }
    out
}

/// Doubles equal bit for bit (NaN equals NaN).
fn same(a: f64, b: f64, what: &str) {
    assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{what}: {a} != {b}");
}

fn same_all(a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        same(*x, *y, &format!("{what}[{k}]"));
    }
}

fn same_opt(a: Option<f64>, b: Option<f64>, what: &str) {
    match (a, b) {
        (Some(x), Some(y)) => same(x, y, what),
        (None, None) => {}
        _ => panic!("{what}: {a:?} != {b:?}"),
    }
}

fn header(j: &Value, h: &Option<proto::Header>) {
    let h = h.as_ref().expect("every vector has a header");
    assert_eq!(h.device_id, s(j, "header.device_id"));
    assert_eq!(h.seq, u(j, "header.seq"));
    assert_eq!(h.t_ns, i(j, "header.t_ns"));
}

fn decode_exact<M: Message + Default>(bytes: &[u8], name: &str) -> M {
    let m = M::decode(bytes).unwrap_or_else(|e| panic!("{name}: does not decode: {e}"));
    assert_eq!(m.encode_to_vec(), bytes, "{name}: re-encoding differs from the .binpb");
    m
}

fn device_health(j: &Value, p: &str, d: &Option<proto::DeviceHealth>) {
    assert_eq!(d.is_some(), has(j, p), "{p} presence");
    if let Some(d) = d {
        assert_eq!(
            proto::DeviceStatus::try_from(d.status).unwrap().as_str_name(),
            e(j, &format!("{p}.status"), "DEVICE_STATUS_UNSPECIFIED")
        );
        assert_eq!(d.backend, s(j, &format!("{p}.backend")));
        assert_eq!(d.detail, s(j, &format!("{p}.detail")));
        assert_eq!(d.errors, u(j, &format!("{p}.errors")));
    }
}

fn integrity(j: &Value, g: &Option<proto::Integrity>) {
    assert_eq!(g.is_some(), has(j, "integrity"), "integrity presence");
    let Some(g) = g else { return };
    assert_eq!(g.status().as_str_name(), e(j, "integrity.status", "INTEGRITY_STATUS_UNSPECIFIED"));
    same_opt(g.hpl_m, of(j, "integrity.hpl_m"), "hpl_m");
    same(g.integrity_risk, f(j, "integrity.integrity_risk"), "integrity_risk");
    same_opt(g.test_statistic, of(j, "integrity.test_statistic"), "test_statistic");
    same_opt(g.threshold, of(j, "integrity.threshold"), "threshold");
    assert_eq!(g.dof, u32_(j, "integrity.dof"));
    assert_eq!(g.reason, s(j, "integrity.reason"));
    let hs = get(j, "integrity.hypotheses").and_then(Value::as_array).cloned().unwrap_or_default();
    assert_eq!(g.hypotheses.len(), hs.len(), "hypotheses");
    for (h, y) in g.hypotheses.iter().zip(&hs) {
        same(h.lat_deg, f(y, "lat_deg"), "hypothesis lat_deg");
        same(h.lon_deg, f(y, "lon_deg"), "hypothesis lon_deg");
        same_opt(h.cost, of(y, "cost"), "hypothesis cost");
        same_all(&h.covariance_enu_m2, &floats(y, "covariance_enu_m2"), "hypothesis covariance_enu_m2");
    }
}

/// Check one vector; returns the stream it travels on (for the model check).
fn check(msg: &str, name: &str, bytes: &[u8], j: &Value) -> (Stream, String) {
    match msg {
        "State" => {
            let m: proto::State = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.state().as_str_name(), e(j, "state", "CAPTURE_STATE_UNSPECIFIED"));
            assert_eq!(m.message, s(j, "message"));
            assert_eq!(m.since_t_ns, i(j, "since_t_ns"));
            assert_eq!(m.exposure.is_some(), has(j, "exposure"));
            if let Some(x) = &m.exposure {
                same(x.exposure_s, f(j, "exposure.exposure_s"), "exposure_s");
                same(x.gain, f(j, "exposure.gain"), "gain");
                assert_eq!(x.start_t_ns, i(j, "exposure.start_t_ns"));
            }
            assert_eq!(m.stars_matched, ou32(j, "stars_matched"));
            same_opt(m.remaining_s, of(j, "remaining_s"), "remaining_s");
            assert_eq!(m.attempt, u32_(j, "attempt"));
            assert_eq!(m.bundle_id, s(j, "bundle_id"));
            assert_eq!(m.request_id, s(j, "request_id"));
            assert_eq!(m.failure().as_str_name(), e(j, "failure", "FAILURE_KIND_NONE"));
            assert_eq!(m.guidance.is_some(), has(j, "guidance"));
            if let Some(g) = &m.guidance {
                for (v, k) in [
                    (g.delta_azimuth_deg, "delta_azimuth_deg"),
                    (g.delta_elevation_deg, "delta_elevation_deg"),
                    (g.target_azimuth_deg, "target_azimuth_deg"),
                    (g.azimuth_deg, "azimuth_deg"),
                    (g.elevation_deg, "elevation_deg"),
                    (g.roll_deg, "roll_deg"),
                ] {
                    same(v, f(j, &format!("guidance.{k}")), k);
                }
                assert_eq!(g.too_fast, b(j, "guidance.too_fast"));
            }
            (Stream::State, m.header.unwrap().device_id)
        }
        "ImuBatch" => {
            let m: proto::ImuBatch = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.sensor, s(j, "sensor"));
            assert_eq!(m.t_ns, ints(j, "t_ns"));
            same_all(&m.gyro_rad_s, &floats(j, "gyro_rad_s"), "gyro_rad_s");
            same_all(&m.accel_m_s2, &floats(j, "accel_m_s2"), "accel_m_s2");
            (Stream::Imu, m.header.unwrap().device_id)
        }
        "Image" => {
            let m: proto::Image = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.kind().as_str_name(), e(j, "kind", "IMAGE_KIND_UNSPECIFIED"));
            assert_eq!(m.encoding().as_str_name(), e(j, "encoding", "IMAGE_ENCODING_UNSPECIFIED"));
            assert_eq!(m.data, bytes_of(j, "data"));
            assert_eq!(
                (m.width_px, m.height_px, m.bit_depth),
                (u32_(j, "width_px"), u32_(j, "height_px"), u32_(j, "bit_depth"))
            );
            assert_eq!(m.t_ns, i(j, "t_ns"));
            same(m.exposure_s, f(j, "exposure_s"), "exposure_s");
            same(m.gain, f(j, "gain"), "gain");
            assert_eq!(m.saturated_dn, u32_(j, "saturated_dn"));
            assert_eq!(m.bundle_id, s(j, "bundle_id"));
            assert_eq!(m.thumbnail.is_some(), has(j, "thumbnail"));
            if let Some(t) = &m.thumbnail {
                assert_eq!(
                    t.encoding().as_str_name(),
                    e(j, "thumbnail.encoding", "IMAGE_ENCODING_UNSPECIFIED")
                );
                assert_eq!(t.data, bytes_of(j, "thumbnail.data"));
                assert_eq!(
                    (t.width_px, t.height_px),
                    (u32_(j, "thumbnail.width_px"), u32_(j, "thumbnail.height_px"))
                );
                let g =
                    horizon_gui::thumbnail::decode(t).unwrap_or_else(|e| panic!("{name}: thumbnail: {e}"));
                assert_eq!((g.width as u32, g.height as u32), (t.width_px, t.height_px));
            }
            let stream =
                if m.kind() == proto::ImageKind::Star { Stream::ImageStar } else { Stream::ImageHorizon };
            (stream, m.header.unwrap().device_id)
        }
        "HorizonPoints" => {
            let m: proto::HorizonPoints = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.bundle_id, s(j, "bundle_id"));
            assert_eq!(m.t_ns, i(j, "t_ns"));
            same_all(&m.observed_uv_px, &floats(j, "observed_uv_px"), "observed_uv_px");
            same_all(&m.sigma_px, &floats(j, "sigma_px"), "sigma_px");
            same_all(&m.predicted_uv_px, &floats(j, "predicted_uv_px"), "predicted_uv_px");
            same_all(&m.residual_px, &floats(j, "residual_px"), "residual_px");
            (Stream::HorizonPoints, m.header.unwrap().device_id)
        }
        "Fix" => {
            let m: proto::Fix = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.ok, b(j, "ok"));
            assert_eq!(m.reason, s(j, "reason"));
            assert_eq!(m.failure().as_str_name(), e(j, "failure", "FAILURE_KIND_NONE"));
            assert_eq!(m.t_ns, i(j, "t_ns"));
            same_opt(m.lat_deg, of(j, "lat_deg"), "lat_deg");
            same_opt(m.lon_deg, of(j, "lon_deg"), "lon_deg");
            same_opt(m.height_m, of(j, "height_m"), "height_m");
            same_all(&m.position_body_m, &floats(j, "position_body_m"), "position_body_m");
            same_all(&m.covariance_enu_m2, &floats(j, "covariance_enu_m2"), "covariance_enu_m2");
            assert_eq!(m.method, s(j, "method"));
            let el = get(j, "elapsed").and_then(Value::as_array).cloned().unwrap_or_default();
            assert_eq!(m.elapsed.len(), el.len());
            for (x, y) in m.elapsed.iter().zip(&el) {
                assert_eq!(x.stage, s(y, "stage"));
                same(x.elapsed_s, f(y, "elapsed_s"), "elapsed_s");
            }
            assert_eq!(m.bundle_id, s(j, "bundle_id"));
            assert_eq!(m.request_id, s(j, "request_id"));
            assert_eq!(m.stars_matched, ou32(j, "stars_matched"));
            assert_eq!(m.horizon_points, ou32(j, "horizon_points"));
            same_opt(m.rms_px, of(j, "rms_px"), "rms_px");
            assert_eq!(m.truth_error.is_some(), has(j, "truth_error"));
            if let Some(t) = &m.truth_error {
                same(t.horizontal_m, f(j, "truth_error.horizontal_m"), "horizontal_m");
                same(t.vertical_m, f(j, "truth_error.vertical_m"), "vertical_m");
                same_all(
                    &t.truth_position_body_m,
                    &floats(j, "truth_error.truth_position_body_m"),
                    "truth_position_body_m",
                );
            }
            same_all(&m.r_cam_from_body, &floats(j, "r_cam_from_body"), "r_cam_from_body");
            assert_eq!(m.camera.is_some(), has(j, "camera"));
            if let Some(c) = &m.camera {
                for (v, k) in [(c.fx_px, "fx_px"), (c.fy_px, "fy_px"), (c.cx_px, "cx_px"), (c.cy_px, "cy_px")]
                {
                    same(v, f(j, &format!("camera.{k}")), k);
                }
                assert_eq!(
                    (c.width_px, c.height_px),
                    (u32_(j, "camera.width_px"), u32_(j, "camera.height_px"))
                );
            }
            integrity(j, &m.integrity);
            (Stream::Fix, m.header.unwrap().device_id)
        }
        "Track" => {
            let m: proto::Track = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.t_ns, i(j, "t_ns"));
            same_all(&m.position_body_m, &floats(j, "position_body_m"), "position_body_m");
            same_all(&m.velocity_body_m_s, &floats(j, "velocity_body_m_s"), "velocity_body_m_s");
            same_all(&m.covariance_si, &floats(j, "covariance_si"), "covariance_si");
            same_opt(m.lat_deg, of(j, "lat_deg"), "lat_deg");
            same_opt(m.lon_deg, of(j, "lon_deg"), "lon_deg");
            same_opt(m.height_m, of(j, "height_m"), "height_m");
            assert_eq!(
                (m.fixes_accepted, m.fixes_rejected),
                (u32_(j, "fixes_accepted"), u32_(j, "fixes_rejected"))
            );
            same_opt(m.last_nis, of(j, "last_nis"), "last_nis");
            same_opt(m.last_gate, of(j, "last_gate"), "last_gate");
            assert_eq!((m.last_accepted, m.last_reset), (b(j, "last_accepted"), b(j, "last_reset")));
            assert_eq!(m.last_reason, s(j, "last_reason"));
            (Stream::Track, m.header.unwrap().device_id)
        }
        "Health" => {
            let m: proto::Health = decode_exact(bytes, name);
            header(j, &m.header);
            device_health(j, "camera", &m.camera);
            device_health(j, "imu", &m.imu);
            device_health(j, "gnss", &m.gnss);
            assert_eq!(m.imu_calibration.is_some(), has(j, "imu_calibration"));
            if let Some(k) = &m.imu_calibration {
                assert_eq!(k.calibrated, b(j, "imu_calibration.calibrated"));
                assert_eq!(k.created_utc, s(j, "imu_calibration.created_utc"));
                assert_eq!(k.images, u32_(j, "imu_calibration.images"));
                same(k.gyro_matrix_sigma_ppm_max, f(j, "imu_calibration.gyro_matrix_sigma_ppm_max"), "gyro");
                same(k.mount_sigma_arcsec_max, f(j, "imu_calibration.mount_sigma_arcsec_max"), "mount");
                assert_eq!(k.source, s(j, "imu_calibration.source"));
            }
            assert_eq!(
                (m.disk_free_bytes, m.disk_total_bytes),
                (u(j, "disk_free_bytes"), u(j, "disk_total_bytes"))
            );
            assert_eq!(m.link.is_some(), has(j, "link"));
            if let Some(l) = &m.link {
                assert_eq!(
                    proto::DeviceStatus::try_from(l.status).unwrap().as_str_name(),
                    e(j, "link.status", "DEVICE_STATUS_UNSPECIFIED")
                );
                assert_eq!(l.peers, u32_(j, "link.peers"));
                assert_eq!(l.detail, s(j, "link.detail"));
            }
            assert_eq!(m.battery.is_some(), has(j, "battery"));
            if let Some(bat) = &m.battery {
                same_opt(bat.charge_fraction, of(j, "battery.charge_fraction"), "charge_fraction");
                same_opt(bat.voltage_v, of(j, "battery.voltage_v"), "voltage_v");
                assert_eq!(bat.charging, get(j, "battery.charging").and_then(Value::as_bool));
            }
            same_opt(m.cpu_temperature_c, of(j, "cpu_temperature_c"), "cpu_temperature_c");
            same(m.uptime_s, f(j, "uptime_s"), "uptime_s");
            assert_eq!(m.counters.is_some(), has(j, "counters"));
            if let Some(c) = &m.counters {
                let got = [
                    c.malformed_received,
                    c.commands_received,
                    c.messages_published,
                    c.publish_errors,
                    c.imu_samples_dropped,
                    c.captures,
                    c.fixes_ok,
                    c.fixes_failed,
                ];
                let keys = [
                    "malformed_received",
                    "commands_received",
                    "messages_published",
                    "publish_errors",
                    "imu_samples_dropped",
                    "captures",
                    "fixes_ok",
                    "fixes_failed",
                ];
                let want: Vec<u64> = keys.iter().map(|k| u(j, &format!("counters.{k}"))).collect();
                assert_eq!(got.to_vec(), want);
            }
            (Stream::Health, m.header.unwrap().device_id)
        }
        "Config" => {
            let m: proto::Config = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.toml, s(j, "toml"));
            assert_eq!(m.sha256, s(j, "sha256"));
            assert_eq!(m.schema_version, u32_(j, "schema_version"));
            assert_eq!(m.software_version, s(j, "software_version"));
            (Stream::Config, m.header.unwrap().device_id)
        }
        "Log" => {
            let m: proto::Log = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.t_ns, i(j, "t_ns"));
            assert_eq!(m.level().as_str_name(), e(j, "level", "LOG_LEVEL_UNSPECIFIED"));
            assert_eq!(m.logger, s(j, "logger"));
            assert_eq!(m.message, s(j, "message"));
            (Stream::Log, m.header.unwrap().device_id)
        }
        "Locate" => {
            let m: proto::Locate = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.request_id, s(j, "request_id"));
            same_opt(m.azimuth_hint_deg, of(j, "azimuth_hint_deg"), "azimuth_hint_deg");
            (Stream::CmdLocate, m.header.unwrap().device_id)
        }
        "Cancel" => {
            let m: proto::Cancel = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.request_id, s(j, "request_id"));
            (Stream::CmdCancel, m.header.unwrap().device_id)
        }
        "SetPrior" => {
            let m: proto::SetPrior = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.request_id, s(j, "request_id"));
            same(m.lat_deg, f(j, "lat_deg"), "lat_deg");
            same(m.lon_deg, f(j, "lon_deg"), "lon_deg");
            same(m.sigma_m, f(j, "sigma_m"), "sigma_m");
            (Stream::CmdSetPrior, m.header.unwrap().device_id)
        }
        "Calibrate" => {
            let m: proto::Calibrate = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.request_id, s(j, "request_id"));
            assert_eq!(m.images, u32_(j, "images"));
            (Stream::CmdCalibrate, m.header.unwrap().device_id)
        }
        "Calibration" => {
            let m: proto::Calibration = decode_exact(bytes, name);
            header(j, &m.header);
            assert_eq!(m.request_id, s(j, "request_id"));
            assert_eq!(m.phase().as_str_name(), e(j, "phase", "CALIBRATION_PHASE_UNSPECIFIED"));
            assert_eq!((m.image, m.images), (u32_(j, "image"), u32_(j, "images")));
            assert_eq!(m.message, s(j, "message"));
            assert_eq!(m.since_t_ns, i(j, "since_t_ns"));
            assert_eq!(m.target.is_some(), has(j, "target"));
            if let Some(t) = &m.target {
                same(t.azimuth_deg, f(j, "target.azimuth_deg"), "target.azimuth_deg");
                same(t.elevation_deg, f(j, "target.elevation_deg"), "target.elevation_deg");
                same(t.roll_deg, f(j, "target.roll_deg"), "target.roll_deg");
            }
            let taken = get(j, "taken").and_then(|v| v.as_array()).cloned().unwrap_or_default();
            assert_eq!(m.taken.len(), taken.len());
            for (t, tj) in m.taken.iter().zip(&taken) {
                assert_eq!(t.image, u32_(tj, "image"));
                assert_eq!(t.ok, b(tj, "ok"));
                assert_eq!(t.failure, s(tj, "failure"));
            }
            assert_eq!(m.result.is_some(), has(j, "result"));
            if let Some(r) = &m.result {
                same_all(&r.gyro_scale_ppm, &floats(j, "result.gyro_scale_ppm"), "gyro_scale_ppm");
                same_all(&r.mount_sigma_arcsec, &floats(j, "result.mount_sigma_arcsec"), "mount");
                same_all(&r.accel_bias_mg, &floats(j, "result.accel_bias_mg"), "accel_bias_mg");
                same(r.gyro_matrix_sigma_ppm_max, f(j, "result.gyro_matrix_sigma_ppm_max"), "sigma");
                assert_eq!(r.images_used, u32_(j, "result.images_used"));
                assert_eq!(r.calibration_file, s(j, "result.calibration_file"));
            }
            (Stream::Calibration, m.header.unwrap().device_id)
        }
        other => panic!("a vector directory this test does not know: {other} (add it here)"),
    }
}

fn bytes_of(j: &Value, path: &str) -> Vec<u8> {
    bytes(j, path)
}

#[test]
fn every_vector_decodes_reencodes_and_matches_its_json() {
    let all = load();
    let mut per_type: BTreeMap<String, usize> = BTreeMap::new();
    for ((msg, case), (bytes, json)) in &all {
        let name = format!("{msg}/{case}");
        let (stream, device) = check(msg, &name, bytes, json);
        *per_type.entry(msg.clone()).or_default() += 1;

        // The model takes it as well formed.
        let mut model = Model::new(Some(device.clone()));
        let key = horizon_gui::keys::key(&device, stream);
        model.apply(Event::Sample(Sample::new(key, stream.encoding(), bytes.clone())), 0);
        assert_eq!(model.counters.malformed, 0, "{name}: the model dropped it: {:?}", model.last_drop);
    }
    let want = [
        "Calibrate",
        "Calibration",
        "Cancel",
        "Config",
        "Fix",
        "Health",
        "HorizonPoints",
        "Image",
        "ImuBatch",
        "Locate",
        "Log",
        "SetPrior",
        "State",
        "Track",
    ];
    for w in want {
        assert!(per_type.get(w).copied().unwrap_or(0) >= 1, "no vector for {w}: {per_type:?}");
    }
    assert!(all.len() >= want.len() * 2, "only {} vectors", all.len());
}

#[test]
fn key_values_of_some_vectors() {
    let all = load();
    let get = |m: &str, c: &str| {
        all.get(&(m.to_owned(), c.to_owned())).unwrap_or_else(|| panic!("{m}/{c} missing")).0.clone()
    };
    let st = proto::State::decode(get("State", "slew_guidance").as_slice()).unwrap();
    assert_eq!(st.state(), proto::CaptureState::Slew);
    let g = st.guidance.unwrap();
    assert_eq!(
        (g.delta_azimuth_deg, g.delta_elevation_deg, g.too_fast, g.roll_deg),
        (-30.0, -40.0, true, -3.25)
    );
    let fix = proto::Fix::decode(get("Fix", "ok").as_slice()).unwrap();
    assert_eq!(
        (fix.lat_deg, fix.lon_deg, fix.height_m),
        (Some(25.512345678), Some(30.487654321), Some(-1843.25))
    );
    let e = horizon_gui::model::Ellipse::from_covariance(&fix.covariance_enu_m2).unwrap();
    assert!((e.vertical_m - 1.0).abs() < 1e-12 && e.major_m > e.minor_m);
    let g = fix.integrity.unwrap();
    assert_eq!((g.status(), g.hpl_m, g.hypotheses.len()), (proto::IntegrityStatus::Ok, Some(23.4), 1));
    let amb = proto::Fix::decode(get("Fix", "ambiguous").as_slice()).unwrap().integrity.unwrap();
    assert_eq!((amb.status(), amb.hpl_m), (proto::IntegrityStatus::Ambiguous, Some(812.5)));
    assert_eq!(amb.hypotheses[1].covariance_enu_m2, vec![3600.0, 250.0, 250.0, 1225.0]);
    assert_eq!(amb.hypotheses[1].cost, Some(0.5234375));
    let fault = proto::Fix::decode(get("Fix", "failed_integrity").as_slice()).unwrap();
    let fg = fault.integrity.unwrap();
    assert!(!fault.ok && fg.status() == proto::IntegrityStatus::Fault && fg.hpl_m.is_none());
    let old = proto::Fix::decode(get("Fix", "ok_minimal").as_slice()).unwrap();
    assert!(old.integrity.is_none(), "a fix without integrity leaves it unset");
    let hp = proto::HorizonPoints::decode(get("HorizonPoints", "partial_prediction").as_slice()).unwrap();
    assert!(hp.predicted_uv_px[2].is_nan() && hp.residual_px[1].is_nan());
    let imu = proto::ImuBatch::decode(get("ImuBatch", "single_sample_extremes").as_slice()).unwrap();
    assert_eq!(imu.header.unwrap().seq, u64::MAX);
    assert_eq!(imu.t_ns, vec![i64::MAX]);
    let tr = proto::Track::decode(get("Track", "initial_no_gate").as_slice()).unwrap();
    assert_eq!(tr.last_gate, Some(f64::INFINITY));
    let h = proto::Health::decode(get("Health", "no_battery_camera_failed").as_slice()).unwrap();
    assert!(h.battery.is_none());
    assert_eq!(h.camera.unwrap().status(), proto::DeviceStatus::Failed);
}
