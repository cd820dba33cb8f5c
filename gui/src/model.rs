//! The GUI's state: what the device last said on each stream, the link's state and the
//! receive counters. `Model::apply` takes one event and the current time; it never reads a
//! clock and never panics, whatever the bytes: a payload that is not ours, does not decode or
//! breaks the schema's rules is counted (`RxCounters`) and dropped.

use std::collections::{HashMap, VecDeque};

use prost::Message;

use crate::keys::{self, KeyError, Stream};
use crate::proto::{self, CalibrationPhase, CaptureState};
use crate::thumbnail::{self, Gray};

/// A device is "silent" when nothing came from it for this long (it publishes State about
/// once a second and Health every 5 s).
pub const SILENT_AFTER_S: f64 = 12.0;

/// One sample as it came off Zenoh.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub key: String,
    pub encoding: String,
    pub payload: Vec<u8>,
}

impl Sample {
    pub fn new(key: impl Into<String>, encoding: impl Into<String>, payload: Vec<u8>) -> Self {
        Self { key: key.into(), encoding: encoding.into(), payload }
    }

    /// A message on its stream's key with its stream's encoding.
    pub fn of(device: &str, stream: Stream, msg: &impl Message) -> Self {
        Self::new(keys::key(device, stream), stream.encoding(), msg.encode_to_vec())
    }
}

/// What the link reports.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A sample from a subscription or a catch-up reply.
    Sample(Sample),
    /// Trying to open a session (attempt from 1).
    Connecting { endpoint: String, attempt: u32, last_error: Option<String> },
    /// A session is open and reaches at least one Zenoh node.
    Connected { endpoint: String },
    /// The session lost its peers (or could not open): the link retries.
    Disconnected { reason: String },
    /// A command was put (`ok`) or failed.
    Sent { what: String, ok: bool, detail: String },
    /// Samples the link dropped because the GUI fell behind.
    Dropped { count: u64 },
}

/// The GUI's side of the Zenoh link.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkState {
    /// Not started (tests, or before the link thread's first report).
    Idle,
    Connecting {
        endpoint: String,
        attempt: u32,
        last_error: Option<String>,
    },
    Connected {
        endpoint: String,
        since_ns: i64,
    },
    Disconnected {
        reason: String,
        since_ns: i64,
    },
}

/// Counts since the GUI started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RxCounters {
    /// Samples received (all of them).
    pub received: u64,
    /// Well-formed messages of the followed device used.
    pub accepted: u64,
    /// Wrong encoding, bytes that do not decode, or broken schema rules: dropped.
    pub malformed: u64,
    /// Our key scheme, but a stream this version does not know (a newer device): dropped.
    pub unknown_stream: u64,
    /// Keys outside `horizon_nav/<device_id>/<stream>`: dropped.
    pub foreign_key: u64,
    /// Messages of devices the GUI does not follow: ignored.
    pub other_device: u64,
    /// Commands seen on the bus (ours echoed back, or the ground's).
    pub commands_seen: u64,
    /// Samples the link dropped (the GUI fell behind).
    pub link_dropped: u64,
    /// Commands sent, and those that failed to send.
    pub commands_sent: u64,
    pub send_errors: u64,
}

/// The last horizon (or star) image's display copy.
#[derive(Clone, Debug, PartialEq)]
pub struct Picture {
    pub bundle_id: String,
    /// The full image's size, which HorizonPoints pixels refer to.
    pub width_px: u32,
    pub height_px: u32,
    pub t_ns: i64,
    pub exposure_s: f64,
    pub thumbnail: Option<Gray>,
    /// Why there is no thumbnail to show ("" when there is).
    pub problem: String,
    /// Bumped on every new picture (the screen re-uploads its texture).
    pub version: u64,
}

/// A message and the local time it arrived.
#[derive(Clone, Debug, PartialEq)]
pub struct Received<M> {
    pub msg: M,
    pub rx_ns: i64,
}

/// A command the GUI sent and is waiting to see echoed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pending {
    pub request_id: String,
    pub sent_ns: i64,
}

/// Everything the screens show.
#[derive(Clone, Debug)]
pub struct Model {
    /// The device followed: fixed by `--device`, or the first one seen on `state`.
    pub device: Option<String>,
    /// Whether `device` was given (not discovered).
    pub device_fixed: bool,
    pub link: LinkState,
    /// Local time of the last message from the followed device.
    pub last_rx_ns: Option<i64>,
    /// Device clock minus local clock at the last message (header.t_ns - rx), ns.
    pub clock_offset_ns: Option<i64>,
    pub state: Option<Received<proto::State>>,
    pub fix: Option<Received<proto::Fix>>,
    pub track: Option<Received<proto::Track>>,
    pub health: Option<Received<proto::Health>>,
    pub config: Option<Received<proto::Config>>,
    pub horizon_points: Option<Received<proto::HorizonPoints>>,
    /// The last word of the device's sky calibration of its IMU (stream "calibration").
    pub calibration: Option<Received<proto::Calibration>>,
    pub horizon_image: Option<Picture>,
    pub star_image: Option<Picture>,
    /// The last warning-or-worse log lines of the device (newest last).
    pub log: VecDeque<String>,
    pub counters: RxCounters,
    /// The last reason a sample was dropped (for the health screen).
    pub last_drop: Option<String>,
    pub pending: Option<Pending>,
    /// The last send failure.
    pub send_error: Option<String>,
    /// Messages of not-yet-followed devices, replayed when one is discovered.
    unfollowed: HashMap<String, Vec<Sample>>,
    picture_version: u64,
}

const LOG_LINES: usize = 8;
const UNFOLLOWED_DEVICES: usize = 8;
const UNFOLLOWED_SAMPLES: usize = 16;

impl Default for Model {
    fn default() -> Self {
        Self::new(None)
    }
}

impl Model {
    /// A model that follows `device`, or discovers one when `None`.
    pub fn new(device: Option<String>) -> Self {
        Self {
            device_fixed: device.is_some(),
            device,
            link: LinkState::Idle,
            last_rx_ns: None,
            clock_offset_ns: None,
            state: None,
            fix: None,
            track: None,
            health: None,
            config: None,
            horizon_points: None,
            calibration: None,
            horizon_image: None,
            star_image: None,
            log: VecDeque::new(),
            counters: RxCounters::default(),
            last_drop: None,
            pending: None,
            send_error: None,
            unfollowed: HashMap::new(),
            picture_version: 0,
        }
    }

    /// Take one event at local time `now_ns`.
    pub fn apply(&mut self, event: Event, now_ns: i64) {
        match event {
            Event::Sample(s) => self.sample(s, now_ns),
            Event::Connecting { endpoint, attempt, last_error } => {
                self.link = LinkState::Connecting { endpoint, attempt, last_error }
            }
            Event::Connected { endpoint } => self.link = LinkState::Connected { endpoint, since_ns: now_ns },
            Event::Disconnected { reason } => {
                self.link = LinkState::Disconnected { reason, since_ns: now_ns }
            }
            Event::Sent { ok, detail, what } => {
                if ok {
                    self.counters.commands_sent += 1;
                } else {
                    self.counters.send_errors += 1;
                    self.send_error = Some(format!("{what}: {detail}"));
                    self.pending = None;
                }
            }
            Event::Dropped { count } => self.counters.link_dropped += count,
        }
    }

    /// Note a command sent (its echo in State/Fix clears it).
    pub fn command_sent(&mut self, request_id: &str, now_ns: i64) {
        self.send_error = None;
        self.pending = Some(Pending { request_id: request_id.to_owned(), sent_ns: now_ns });
    }

    /// The link reaches a Zenoh node.
    pub fn connected(&self) -> bool {
        matches!(self.link, LinkState::Connected { .. })
    }

    /// Seconds since the followed device last said anything (None: never).
    pub fn silence_s(&self, now_ns: i64) -> Option<f64> {
        self.last_rx_ns.map(|t| secs(now_ns - t))
    }

    /// The device is there: connected, heard from recently.
    pub fn device_online(&self, now_ns: i64) -> bool {
        self.connected() && self.silence_s(now_ns).is_some_and(|s| s < SILENT_AFTER_S)
    }

    /// The capture state (UNSPECIFIED when none yet).
    pub fn capture_state(&self) -> CaptureState {
        self.state
            .as_ref()
            .and_then(|s| CaptureState::try_from(s.msg.state).ok())
            .unwrap_or(CaptureState::Unspecified)
    }

    /// A capture is running (between a press and its FIX / FAILED).
    pub fn capturing(&self) -> bool {
        matches!(
            self.capture_state(),
            CaptureState::StarExposure
                | CaptureState::StarSolve
                | CaptureState::Slew
                | CaptureState::HorizonExposure
                | CaptureState::Solve
        )
    }

    /// A sky calibration of the IMU runs on the device (the state says so; a device heard
    /// only on "calibration" so far: its last step is not the end).
    pub fn calibrating(&self) -> bool {
        match self.capture_state() {
            CaptureState::Calibrating => true,
            CaptureState::Unspecified => self.calibration_running(),
            _ => false,
        }
    }

    /// The last Calibration is a step, not the end (DONE or FAILED).
    pub fn calibration_running(&self) -> bool {
        self.calibration.as_ref().is_some_and(|c| {
            matches!(
                CalibrationPhase::try_from(c.msg.phase),
                Ok(CalibrationPhase::Point | CalibrationPhase::Hold | CalibrationPhase::Solving)
            )
        })
    }

    /// Seconds left until the fix, counted down from the last State's estimate.
    pub fn remaining_s(&self, now_ns: i64) -> Option<f64> {
        let s = self.state.as_ref()?;
        let r = s.msg.remaining_s?;
        Some((r - secs(now_ns - s.rx_ns)).max(0.0))
    }

    /// A device timestamp on the local clock (using the offset seen at the last message).
    pub fn device_to_local_ns(&self, device_t_ns: i64) -> i64 {
        device_t_ns.saturating_sub(self.clock_offset_ns.unwrap_or(0))
    }

    /// Seconds since the last fix's position time (device clock mapped to ours).
    pub fn fix_age_s(&self, now_ns: i64) -> Option<f64> {
        let f = self.fix.as_ref()?;
        let t = if f.msg.t_ns > 0 { self.device_to_local_ns(f.msg.t_ns) } else { f.rx_ns };
        Some(secs(now_ns - t).max(0.0))
    }

    fn drop_sample(&mut self, why: String) {
        self.last_drop = Some(why);
    }

    fn sample(&mut self, s: Sample, now_ns: i64) {
        self.counters.received += 1;
        let (device, stream) = match keys::parse_key(&s.key) {
            Ok(ds) => ds,
            Err(e @ KeyError::UnknownStream { .. }) => {
                self.counters.unknown_stream += 1;
                return self.drop_sample(e.to_string());
            }
            Err(e @ KeyError::NotOurs(_)) => {
                self.counters.foreign_key += 1;
                return self.drop_sample(e.to_string());
            }
        };
        if stream.is_command() {
            self.counters.commands_seen += 1;
            return;
        }
        if self.device.is_none() {
            if stream == Stream::State {
                if let Err(e) = check_encoding(&s.encoding, stream)
                    .and_then(|()| {
                        proto::State::decode(s.payload.as_slice()).map_err(|e| format!("State: {e}"))
                    })
                    .and_then(|m| check_state(&m).map(|()| m))
                {
                    self.counters.malformed += 1;
                    return self.drop_sample(format!("{}: {e}", s.key));
                }
                self.follow(device.clone(), now_ns);
            } else {
                self.counters.other_device += 1;
                self.remember_unfollowed(device, stream, s);
                return;
            }
        }
        if self.device.as_deref() != Some(device.as_str()) {
            self.counters.other_device += 1;
            return;
        }
        match self.decode_into(&device, stream, &s, now_ns) {
            Ok(()) => {
                self.counters.accepted += 1;
                self.last_rx_ns = Some(now_ns);
            }
            Err(e) => {
                self.counters.malformed += 1;
                self.drop_sample(format!("{}: {e}", s.key));
            }
        }
    }

    fn remember_unfollowed(&mut self, device: String, stream: Stream, s: Sample) {
        if matches!(stream, Stream::ImageStar | Stream::ImageHorizon | Stream::Imu) {
            return; // large or useless later
        }
        if !self.unfollowed.contains_key(&device) && self.unfollowed.len() >= UNFOLLOWED_DEVICES {
            return;
        }
        let v = self.unfollowed.entry(device).or_default();
        if v.len() >= UNFOLLOWED_SAMPLES {
            v.remove(0);
        }
        v.push(s);
    }

    fn follow(&mut self, device: String, now_ns: i64) {
        let earlier = self.unfollowed.remove(&device).unwrap_or_default();
        self.unfollowed.clear();
        self.device = Some(device);
        for s in earlier {
            // Counted once already, as "other device".
            self.counters.other_device = self.counters.other_device.saturating_sub(1);
            self.counters.received = self.counters.received.saturating_sub(1);
            self.sample(s, now_ns);
        }
    }

    fn decode_into(&mut self, device: &str, stream: Stream, s: &Sample, now_ns: i64) -> Result<(), String> {
        check_encoding(&s.encoding, stream)?;
        let bytes = s.payload.as_slice();
        let name = stream.message();
        let bad =
            |e: prost::DecodeError| format!("{name}: {}-byte payload does not decode ({e})", bytes.len());
        match stream {
            Stream::State => {
                let m = proto::State::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                check_state(&m)?;
                self.saw_header(m.header.as_ref(), now_ns);
                if let Some(p) = &self.pending {
                    if !m.request_id.is_empty() && m.request_id == p.request_id {
                        self.pending = None;
                    }
                }
                self.state = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::Fix => {
                let m = proto::Fix::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                check_fix(&m)?;
                self.saw_header(m.header.as_ref(), now_ns);
                if self.pending.as_ref().is_some_and(|p| p.request_id == m.request_id) {
                    self.pending = None;
                }
                self.fix = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::Track => {
                let m = proto::Track::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                self.saw_header(m.header.as_ref(), now_ns);
                self.track = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::Health => {
                let m = proto::Health::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                self.saw_header(m.header.as_ref(), now_ns);
                self.health = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::Config => {
                let m = proto::Config::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                self.config = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::HorizonPoints => {
                let m = proto::HorizonPoints::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                if m.observed_uv_px.len() % 2 != 0 || m.predicted_uv_px.len() % 2 != 0 {
                    return Err("HorizonPoints: odd number of u, v values".to_owned());
                }
                self.horizon_points = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::ImageStar | Stream::ImageHorizon => {
                let m = proto::Image::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                let want = if stream == Stream::ImageStar {
                    proto::ImageKind::Star
                } else {
                    proto::ImageKind::Horizon
                };
                if m.kind != want as i32 {
                    return Err(format!("Image: kind {} on stream {stream}", m.kind));
                }
                if m.width_px == 0 || m.height_px == 0 {
                    return Err("Image: empty size".to_owned());
                }
                self.picture_version += 1;
                let (thumbnail, problem) = match &m.thumbnail {
                    Some(t) => match thumbnail::decode(t) {
                        Ok(g) => (Some(g), String::new()),
                        Err(e) => (None, e),
                    },
                    None => (None, "no thumbnail sent".to_owned()),
                };
                let pic = Picture {
                    bundle_id: m.bundle_id,
                    width_px: m.width_px,
                    height_px: m.height_px,
                    t_ns: m.t_ns,
                    exposure_s: m.exposure_s,
                    thumbnail,
                    problem,
                    version: self.picture_version,
                };
                if stream == Stream::ImageStar {
                    self.star_image = Some(pic);
                } else {
                    self.horizon_image = Some(pic);
                }
            }
            Stream::Log => {
                let m = proto::Log::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                if m.level >= proto::LogLevel::Warning as i32 {
                    let first = m.message.lines().next().unwrap_or("");
                    let level = proto::LogLevel::try_from(m.level).map(|l| l.as_str_name()).unwrap_or("LOG");
                    let level = level.trim_start_matches("LOG_LEVEL_");
                    if self.log.len() >= LOG_LINES {
                        self.log.pop_front();
                    }
                    self.log.push_back(format!("{level}: {}", truncate(first, 160)));
                }
            }
            Stream::Imu => {
                let m = proto::ImuBatch::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
            }
            Stream::Calibration => {
                let m = proto::Calibration::decode(bytes).map_err(bad)?;
                check_header(device, m.header.as_ref())?;
                check_calibration(&m)?;
                self.saw_header(m.header.as_ref(), now_ns);
                if self.pending.as_ref().is_some_and(|p| p.request_id == m.request_id) {
                    self.pending = None;
                }
                self.calibration = Some(Received { msg: m, rx_ns: now_ns });
            }
            Stream::CmdLocate | Stream::CmdCancel | Stream::CmdSetPrior | Stream::CmdCalibrate => {}
        }
        Ok(())
    }

    fn saw_header(&mut self, h: Option<&proto::Header>, now_ns: i64) {
        if let Some(h) = h {
            if h.t_ns > 0 {
                self.clock_offset_ns = Some(h.t_ns.saturating_sub(now_ns));
            }
        }
    }
}

fn secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n { s.to_owned() } else { s.chars().take(n).chain(['.', '.', '.']).collect() }
}

fn check_encoding(encoding: &str, stream: Stream) -> Result<(), String> {
    match keys::encoding_message(encoding) {
        Some(m) if m == stream.message() => Ok(()),
        Some(m) => Err(format!("payload is {m}, stream {stream} carries {}", stream.message())),
        None => Err(format!("encoding {encoding:?} is not {}", stream.encoding())),
    }
}

fn check_header(device: &str, h: Option<&proto::Header>) -> Result<(), String> {
    let h = h.ok_or("no header")?;
    if h.device_id != device {
        return Err(format!("header names device {:?}, the key {device:?}", h.device_id));
    }
    Ok(())
}

fn finite_opt(name: &str, v: Option<f64>) -> Result<(), String> {
    match v {
        Some(x) if !x.is_finite() => Err(format!("{name} is not finite")),
        _ => Ok(()),
    }
}

fn check_state(m: &proto::State) -> Result<(), String> {
    if m.state == CaptureState::Unspecified as i32 {
        return Err("State: state is not set (UNSPECIFIED)".to_owned());
    }
    finite_opt("State.remaining_s", m.remaining_s)?;
    if let Some(g) = &m.guidance {
        let all = [
            g.delta_azimuth_deg,
            g.delta_elevation_deg,
            g.target_azimuth_deg,
            g.azimuth_deg,
            g.elevation_deg,
            g.roll_deg,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err("State.guidance: a value is not finite".to_owned());
        }
    }
    Ok(())
}

fn check_calibration(m: &proto::Calibration) -> Result<(), String> {
    if m.phase == CalibrationPhase::Unspecified as i32 {
        return Err("Calibration: phase is not set (UNSPECIFIED)".to_owned());
    }
    if m.image > m.images {
        return Err(format!("Calibration: image {} above images {}", m.image, m.images));
    }
    if let Some(t) = &m.target {
        if ![t.azimuth_deg, t.elevation_deg, t.roll_deg].iter().all(|v| v.is_finite()) {
            return Err("Calibration.target: a value is not finite".to_owned());
        }
    }
    if let Some(r) = &m.result {
        let threes = [&r.gyro_scale_ppm, &r.mount_sigma_arcsec, &r.accel_bias_mg];
        if threes.iter().any(|v| v.len() != 3 || v.iter().any(|x| !x.is_finite())) {
            return Err("Calibration.result: a per-axis figure is not 3 finite values".to_owned());
        }
    }
    Ok(())
}

fn check_fix(m: &proto::Fix) -> Result<(), String> {
    if m.ok {
        let (Some(lat), Some(lon), Some(h)) = (m.lat_deg, m.lon_deg, m.height_m) else {
            return Err("Fix: ok without lat_deg, lon_deg and height_m".to_owned());
        };
        if !(lat.is_finite() && lon.is_finite() && h.is_finite() && (-90.0..=90.0).contains(&lat)) {
            return Err("Fix: position out of range or not finite".to_owned());
        }
        if !matches!(m.covariance_enu_m2.len(), 0 | 9) {
            return Err(format!(
                "Fix: covariance_enu_m2 holds {} values (0 or 9)",
                m.covariance_enu_m2.len()
            ));
        }
    }
    if let Some(g) = &m.integrity {
        if m.ok && g.status == proto::IntegrityStatus::Fault as i32 {
            return Err("Fix: ok with integrity status FAULT".to_owned());
        }
        finite_opt("Fix.integrity.hpl_m", g.hpl_m)?;
        if g.hypotheses.iter().any(|h| !matches!(h.covariance_enu_m2.len(), 0 | 4)) {
            return Err("Fix.integrity: a hypothesis covariance holds neither 0 nor 4 values".to_owned());
        }
    }
    Ok(())
}

/// The horizontal 1-sigma error ellipse of an ENU covariance (row-major 3x3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipse {
    /// Semi-major and semi-minor axes, metres (1 sigma).
    pub major_m: f64,
    pub minor_m: f64,
    /// Azimuth of the major axis, degrees clockwise from north in [0, 180).
    pub azimuth_deg: f64,
    /// Vertical 1 sigma, metres.
    pub vertical_m: f64,
}

impl Ellipse {
    /// From `Fix.covariance_enu_m2`; `None` when it is empty or unusable.
    pub fn from_covariance(c: &[f64]) -> Option<Ellipse> {
        if c.len() != 9 || c.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let (ee, en, nn, uu) = (c[0], 0.5 * (c[1] + c[3]), c[4], c[8]);
        let mean = 0.5 * (ee + nn);
        let d = (0.25 * (ee - nn) * (ee - nn) + en * en).sqrt();
        let (l1, l2) = (mean + d, (mean - d).max(0.0));
        if l1 < 0.0 {
            return None;
        }
        // Angle of the major axis from east toward north, then as an azimuth from north.
        let from_east = 0.5 * (2.0 * en).atan2(ee - nn);
        let azimuth_deg = (90.0 - from_east.to_degrees()).rem_euclid(180.0);
        Some(Ellipse { major_m: l1.sqrt(), minor_m: l2.sqrt(), azimuth_deg, vertical_m: uu.max(0.0).sqrt() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(dev: &str) -> Option<proto::Header> {
        Some(proto::Header { device_id: dev.into(), seq: 1, t_ns: 1_000 })
    }

    fn state(dev: &str, st: CaptureState) -> proto::State {
        proto::State { header: header(dev), state: st as i32, ..Default::default() }
    }

    #[test]
    fn discovers_the_first_device_on_state() {
        let mut m = Model::new(None);
        let h = proto::Health { header: header("b"), ..Default::default() };
        m.apply(Event::Sample(Sample::of("b", Stream::Health, &h)), 0);
        assert_eq!(m.device, None);
        m.apply(Event::Sample(Sample::of("b", Stream::State, &state("b", CaptureState::Idle))), 1);
        assert_eq!(m.device.as_deref(), Some("b"));
        assert!(m.health.is_some(), "the health seen before the state is replayed");
        m.apply(Event::Sample(Sample::of("a", Stream::State, &state("a", CaptureState::Slew))), 2);
        assert_eq!(m.capture_state(), CaptureState::Idle);
        assert_eq!(m.counters.other_device, 1);
    }

    #[test]
    fn garbage_is_counted_not_fatal() {
        let mut m = Model::new(Some("d".into()));
        let enc = Stream::State.encoding();
        let cases = vec![
            Sample::new("horizon_nav/d/state", enc.clone(), vec![0xff, 0xff, 0xff]),
            Sample::new("horizon_nav/d/state", "text/plain", vec![]),
            Sample::new("horizon_nav/d/fix", enc.clone(), vec![]),
            Sample::new(
                "horizon_nav/d/state",
                enc.clone(),
                state("d", CaptureState::Unspecified).encode_to_vec(),
            ),
            Sample::new("horizon_nav/d/state", enc.clone(), state("e", CaptureState::Idle).encode_to_vec()),
        ];
        for s in cases {
            m.apply(Event::Sample(s), 0);
        }
        assert_eq!(m.counters.malformed, 5);
        m.apply(Event::Sample(Sample::new("horizon_nav/d/future/stream", enc.clone(), vec![1])), 0);
        m.apply(Event::Sample(Sample::new("elsewhere", enc, vec![1])), 0);
        assert_eq!(m.counters.unknown_stream, 1);
        assert_eq!(m.counters.foreign_key, 1);
        assert!(m.state.is_none());
        assert!(m.last_drop.is_some());
    }

    #[test]
    fn unknown_enum_values_are_newer_not_malformed() {
        let mut m = Model::new(Some("d".into()));
        let mut s = state("d", CaptureState::Idle);
        s.state = 99;
        m.apply(Event::Sample(Sample::of("d", Stream::State, &s)), 0);
        assert_eq!(m.counters.malformed, 0);
        assert_eq!(m.capture_state(), CaptureState::Unspecified);
    }

    #[test]
    fn remaining_counts_down_with_the_time_given() {
        let mut m = Model::new(Some("d".into()));
        let mut s = state("d", CaptureState::StarExposure);
        s.remaining_s = Some(10.0);
        m.apply(Event::Sample(Sample::of("d", Stream::State, &s)), 1_000_000_000);
        assert_eq!(m.remaining_s(4_000_000_000), Some(7.0));
        assert_eq!(m.remaining_s(40_000_000_000), Some(0.0));
        assert!(m.capturing());
    }

    #[test]
    fn ellipse_axes() {
        let e = Ellipse::from_covariance(&[4.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 9.0]).unwrap();
        assert!((e.major_m - 2.0).abs() < 1e-12 && (e.minor_m - 1.0).abs() < 1e-12);
        assert!((e.azimuth_deg - 90.0).abs() < 1e-9, "major axis east-west");
        assert!((e.vertical_m - 3.0).abs() < 1e-12);
        let n = Ellipse::from_covariance(&[1.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 1.0]).unwrap();
        assert!(n.azimuth_deg.abs() < 1e-9, "major axis north-south");
        assert!(Ellipse::from_covariance(&[1.0; 4]).is_none());
    }

    #[test]
    fn a_calibration_step_means_calibrating_until_its_end() {
        let mut m = Model::new(Some("d".into()));
        let step = proto::Calibration {
            header: header("d"),
            request_id: "gui-1".into(),
            phase: CalibrationPhase::Hold as i32,
            image: 2,
            images: 10,
            ..Default::default()
        };
        m.command_sent("gui-1", 0);
        m.apply(Event::Sample(Sample::of("d", Stream::Calibration, &step)), 1);
        assert!(m.calibrating() && m.pending.is_none(), "the step echoes the Calibrate");
        let done = proto::Calibration { phase: CalibrationPhase::Failed as i32, ..step.clone() };
        m.apply(Event::Sample(Sample::of("d", Stream::Calibration, &done)), 2);
        assert!(!m.calibrating());
        let bad = proto::Calibration { image: 11, ..step };
        m.apply(Event::Sample(Sample::of("d", Stream::Calibration, &bad)), 3);
        assert_eq!(m.counters.malformed, 1);
        assert!(!m.calibrating(), "a malformed step changes nothing");
    }

    #[test]
    fn pending_request_cleared_by_its_echo() {
        let mut m = Model::new(Some("d".into()));
        m.command_sent("gui-1", 0);
        let mut s = state("d", CaptureState::StarExposure);
        s.request_id = "gui-1".into();
        m.apply(Event::Sample(Sample::of("d", Stream::State, &s)), 1);
        assert_eq!(m.pending, None);
    }

    #[test]
    fn random_bytes_on_every_stream_never_panic() {
        let mut m = Model::new(None);
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        // A valid State first, so the device is followed and every stream is decoded.
        m.apply(Event::Sample(Sample::of("d", Stream::State, &state("d", CaptureState::Idle))), 0);
        for i in 0..4000 {
            let stream = Stream::ALL[(next() % Stream::ALL.len() as u64) as usize];
            let len = (next() % 64) as usize;
            let mut payload: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            if i % 3 == 0 {
                // Start like a real message: field 1 (header), length-delimited.
                payload.splice(0..0, [0x0a, 0x03, 0x0a, 0x01, b'd']);
            }
            m.apply(Event::Sample(Sample::new(keys::key("d", stream), stream.encoding(), payload)), i);
        }
        assert!(m.counters.malformed > 0);
        assert_eq!(m.counters.received, 4001);
    }
}
