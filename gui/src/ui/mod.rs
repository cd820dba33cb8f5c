//! The screens. Each takes the model and the time and draws; what the user asks for comes back
//! as an [`Action`] for the app to carry out.

pub mod calibrate;
pub mod fix;
pub mod guidance;
pub mod health;
pub mod horizon;
pub mod locate;
pub mod progress;
pub mod status;

use egui::{Button, Color32, RichText, Ui, Vec2};

use crate::proto::{CaptureState, DeviceStatus, FailureKind};
use crate::theme;

/// The screens, in the order of the tab bar.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Screen {
    /// Press to locate, and the capture's progress.
    Capture,
    /// Slew guidance: arrow and artificial horizon.
    Guide,
    /// The last fix.
    Fix,
    /// The horizon image with observed and predicted points.
    Horizon,
    /// Device and link health.
    Health,
    /// The IMU's sky calibration: reached from Health, and shown while one runs (not a tab:
    /// it is done once, not every press).
    Calibrate,
}

impl Screen {
    /// The tab bar's screens.
    pub const ALL: [Screen; 5] =
        [Screen::Capture, Screen::Guide, Screen::Fix, Screen::Horizon, Screen::Health];

    /// The tab's label.
    pub fn label(self) -> &'static str {
        match self {
            Screen::Capture => "Capture",
            Screen::Guide => "Guide",
            Screen::Fix => "Fix",
            Screen::Horizon => "Horizon",
            Screen::Health => "Health",
            Screen::Calibrate => "Calibrate",
        }
    }
}

/// What a screen asks the app to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Locate,
    Cancel,
    /// Start a sky calibration of the IMU (the device's default orientations).
    Calibrate,
    Show(Screen),
}

/// A large filled button of at least the touch size.
pub fn big_button(
    ui: &mut Ui,
    text: &str,
    size: f32,
    fill: Color32,
    text_color: Color32,
    min: Vec2,
    enabled: bool,
) -> bool {
    let min = min.max(Vec2::splat(theme::TOUCH));
    let b = Button::new(RichText::new(text).size(size).color(if enabled { text_color } else { theme::DIM }))
        .fill(if enabled { fill } else { theme::PANEL })
        .min_size(min);
    ui.add_enabled(enabled, b).clicked()
}

/// A readable name for a capture state.
pub fn state_title(s: CaptureState) -> &'static str {
    match s {
        CaptureState::Unspecified => "Unknown state",
        CaptureState::Warming => "Starting up",
        CaptureState::Idle => "Ready",
        CaptureState::StarExposure => "Exposing the stars",
        CaptureState::StarSolve => "Identifying the stars",
        CaptureState::Slew => "Turn to the horizon",
        CaptureState::HorizonExposure => "Exposing the horizon",
        CaptureState::Solve => "Computing the position",
        CaptureState::Fix => "Position found",
        CaptureState::Failed => "Capture failed",
        CaptureState::Calibrating => "Calibrating the IMU",
    }
}

pub fn failure_text(f: i32) -> String {
    match FailureKind::try_from(f) {
        Ok(FailureKind::None) => "none".into(),
        Ok(FailureKind::Stars) => "stars (too few, or no catalogue match)".into(),
        Ok(FailureKind::Slew) => "slew (gyro record unusable)".into(),
        Ok(FailureKind::Horizon) => "horizon (none found in the image)".into(),
        Ok(FailureKind::Solve) => "position solve".into(),
        Ok(FailureKind::Prior) => "prior position outside the map".into(),
        Ok(FailureKind::Camera) => "camera".into(),
        Ok(FailureKind::Imu) => "IMU".into(),
        Ok(FailureKind::Storage) => "storage (disk full or read-only)".into(),
        Ok(FailureKind::Cancelled) => "cancelled".into(),
        Ok(FailureKind::Timeout) => "timeout".into(),
        Ok(FailureKind::Internal) => "software error (see the log)".into(),
        Err(_) => format!("kind {f} (newer than this GUI)"),
    }
}

/// A device status as a word and its colour.
pub fn status_word(s: i32) -> (&'static str, Color32) {
    match DeviceStatus::try_from(s) {
        Ok(DeviceStatus::Ok) => ("OK", theme::OK),
        Ok(DeviceStatus::Degraded) => ("DEGRADED", theme::WARN),
        Ok(DeviceStatus::Failed) => ("FAILED", theme::BAD),
        Ok(DeviceStatus::Absent) => ("ABSENT", theme::DIM),
        Ok(DeviceStatus::Unspecified) => ("UNKNOWN", theme::DIM),
        Err(_) => ("NEWER", theme::DIM),
    }
}

/// "4 s", "3 min 20 s", "2 h 5 min".
pub fn duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "?".into();
    }
    let t = s.round() as u64;
    match t {
        0..=59 => format!("{t} s"),
        60..=3599 => format!("{} min {} s", t / 60, t % 60),
        3600..=86_399 => format!("{} h {} min", t / 3600, (t % 3600) / 60),
        _ => format!("{} d {} h", t / 86_400, (t % 86_400) / 3600),
    }
}

/// Latitude as "25.51235° N".
pub fn lat(v: f64) -> String {
    format!("{:.5}\u{b0} {}", v.abs(), if v < 0.0 { 'S' } else { 'N' })
}

/// Longitude (east-positive, possibly in [180, 360)) as "30.48765° E".
pub fn lon(v: f64) -> String {
    let w = if v > 180.0 { v - 360.0 } else { v };
    format!("{:.5}\u{b0} {}", w.abs(), if w < 0.0 { 'W' } else { 'E' })
}

/// Metres, with a sensible precision.
pub fn metres(m: f64) -> String {
    if !m.is_finite() {
        "?".into()
    } else if m.abs() >= 10_000.0 {
        format!("{:.1} km", m / 1000.0)
    } else if m.abs() >= 100.0 {
        format!("{m:.0} m")
    } else {
        format!("{m:.1} m")
    }
}

/// Bytes as GB.
pub fn gigabytes(b: u64) -> String {
    format!("{:.1} GB", b as f64 / 1e9)
}

/// A message shown in the middle of an empty screen.
pub fn empty_note(ui: &mut Ui, title: &str, detail: &str) {
    ui.add_space(40.0);
    ui.vertical_centered(|ui| {
        ui.label(RichText::new(title).size(theme::HEADING).color(theme::ACCENT));
        ui.add_space(12.0);
        ui.label(RichText::new(detail).size(theme::BODY).color(theme::DIM));
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats() {
        assert_eq!(duration(4.2), "4 s");
        assert_eq!(duration(200.0), "3 min 20 s");
        assert_eq!(duration(7500.0), "2 h 5 min");
        assert_eq!(lat(-1.5), "1.50000\u{b0} S");
        assert_eq!(lon(350.0), "10.00000\u{b0} W");
        assert_eq!(metres(1234.4), "1234 m");
        assert_eq!(metres(-1843.25), "-1843 m");
        assert_eq!(metres(2.04), "2.0 m");
    }
}
