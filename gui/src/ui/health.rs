//! Health: the GUI's link, the device's camera, IMU, disk, link and battery, and the counts of
//! messages received, dropped as malformed, or from streams this GUI does not know; and the
//! way to the IMU's sky calibration.

use egui::{Color32, RichText, Ui};

use crate::model::{LinkState, Model};
use crate::proto::{DeviceHealth, ImuCalibrationStatus, TimeQuality, TimeSource};
use crate::theme;

pub fn show(ui: &mut Ui, m: &Model, now_ns: i64) -> Option<super::Action> {
    let mut action = None;
    egui::ScrollArea::vertical().auto_shrink([false, false]).show(ui, |ui| {
        let b = egui::Button::new(RichText::new("Calibrate the IMU...").size(theme::BODY))
            .min_size(egui::vec2(260.0, theme::TOUCH));
        if ui.add(b).clicked() {
            action = Some(super::Action::Show(super::Screen::Calibrate));
        }
        egui::Grid::new("health")
            .num_columns(2)
            .min_row_height(34.0)
            .striped(false)
            .spacing([20.0, 6.0])
            .show(ui, |ui| {
                let (link, colour) = match &m.link {
                    LinkState::Idle => ("not started".to_owned(), theme::DIM),
                    LinkState::Connecting { endpoint, attempt, .. } => {
                        (format!("connecting to {endpoint} (attempt {attempt})"), theme::WARN)
                    }
                    LinkState::Connected { endpoint, since_ns } => (
                        format!(
                            "connected to {endpoint} for {}",
                            super::duration((now_ns - since_ns) as f64 * 1e-9)
                        ),
                        theme::OK,
                    ),
                    LinkState::Disconnected { reason, .. } => (reason.clone(), theme::BAD),
                };
                row(ui, "Link", &link, colour);
                let (dev, colour) = match (&m.device, m.silence_s(now_ns)) {
                    (None, _) => ("none seen yet".to_owned(), theme::WARN),
                    (Some(d), None) => (format!("{d}: nothing received yet"), theme::WARN),
                    (Some(d), Some(s)) => {
                        let c = if s < crate::model::SILENT_AFTER_S { theme::OK } else { theme::WARN };
                        (format!("{d}: last message {} ago", super::duration(s)), c)
                    }
                };
                row(ui, "Device", &dev, colour);
                match m.health.as_ref().map(|h| &h.msg) {
                    None => row(ui, "Device health", "no Health message yet", theme::DIM),
                    Some(h) => {
                        part(ui, "Camera", h.camera.as_ref());
                        part(ui, "IMU", h.imu.as_ref());
                        if let Some(k) = &h.imu_calibration {
                            let (text, colour) = imu_calibration(k);
                            row(ui, "IMU calibration", &text, colour);
                        }
                        if h.gnss.is_some() {
                            part(ui, "GNSS", h.gnss.as_ref());
                        }
                        if h.disk_total_bytes > 0 {
                            let free = h.disk_free_bytes as f64 / h.disk_total_bytes as f64;
                            let c = if free < 0.05 {
                                theme::BAD
                            } else if free < 0.15 {
                                theme::WARN
                            } else {
                                theme::FG
                            };
                            let t = format!(
                                "{} free of {} ({:.0} %)",
                                super::gigabytes(h.disk_free_bytes),
                                super::gigabytes(h.disk_total_bytes),
                                free * 100.0
                            );
                            row(ui, "Disk", &t, c);
                        } else {
                            row(ui, "Disk", "unknown", theme::DIM);
                        }
                        if let Some(l) = &h.link {
                            let (w, c) = super::status_word(l.status);
                            let extra =
                                if l.detail.is_empty() { String::new() } else { format!(", {}", l.detail) };
                            row(ui, "Device link", &format!("{w}, peers: {}{extra}", l.peers), c);
                        }
                        let battery = match &h.battery {
                            None => ("no battery monitor".to_owned(), theme::DIM),
                            Some(b) => {
                                let mut parts = Vec::new();
                                if let Some(c) = b.charge_fraction {
                                    parts.push(format!("{:.0} %", c * 100.0));
                                }
                                if let Some(v) = b.voltage_v {
                                    parts.push(format!("{v:.2} V"));
                                }
                                match b.charging {
                                    Some(true) => parts.push("charging".into()),
                                    Some(false) => parts.push("on battery".into()),
                                    None => {}
                                }
                                let low = b.charge_fraction.is_some_and(|c| c < 0.15);
                                (
                                    if parts.is_empty() { "no readings".into() } else { parts.join(", ") },
                                    if low { theme::BAD } else { theme::FG },
                                )
                            }
                        };
                        row(ui, "Battery", &battery.0, battery.1);
                        if let Some(why) =
                            h.battery.as_ref().map(|b| &b.shutdown_reason).filter(|r| !r.is_empty())
                        {
                            row(ui, "Shutdown", why, theme::BAD);
                        }
                        if let Some(t) = &h.time {
                            let (text, colour) = time_quality(t);
                            row(ui, "Time (UTC)", &text, colour);
                        }
                        if let Some(t) = h.cpu_temperature_c {
                            let c = if t > 80.0 {
                                theme::BAD
                            } else if t > 70.0 {
                                theme::WARN
                            } else {
                                theme::FG
                            };
                            row(ui, "CPU", &format!("{t:.1} \u{b0}C"), c);
                        }
                        row(ui, "Uptime", &super::duration(h.uptime_s), theme::FG);
                        if let Some(c) = &h.counters {
                            row(
                                ui,
                                "Captures",
                                &format!(
                                    "{} started, {} fixes, {} failed",
                                    c.captures, c.fixes_ok, c.fixes_failed
                                ),
                                theme::FG,
                            );
                            let colour = if c.malformed_received > 0 { theme::WARN } else { theme::FG };
                            row(
                                ui,
                                "Device received",
                                &format!(
                                    "{} malformed, {} commands",
                                    c.malformed_received, c.commands_received
                                ),
                                colour,
                            );
                        }
                    }
                }
                let c = &m.counters;
                let colour =
                    if c.malformed + c.unknown_stream + c.link_dropped > 0 { theme::WARN } else { theme::FG };
                row(
                    ui,
                    "GUI received",
                    &format!(
                        "{} messages, {} malformed, {} unknown, {} dropped",
                        c.received,
                        c.malformed,
                        c.unknown_stream + c.foreign_key,
                        c.link_dropped
                    ),
                    colour,
                );
                if c.other_device > 0 {
                    row(ui, "Other devices", &format!("{} messages ignored", c.other_device), theme::DIM);
                }
                if let Some(why) = &m.last_drop {
                    row(ui, "Last dropped", why, theme::DIM);
                }
                if let Some(cfg) = &m.config {
                    row(ui, "Software", &format!("horizon-nav {}", cfg.msg.software_version), theme::DIM);
                }
            });
        if !m.log.is_empty() {
            ui.add_space(8.0);
            ui.label(RichText::new("Device log").color(theme::ACCENT));
            for line in &m.log {
                ui.label(RichText::new(line).size(theme::SMALL).color(theme::DIM));
            }
        }
    });
    action
}

/// The sky calibration the presses use, or amber "none" with what to do.
pub fn imu_calibration(k: &ImuCalibrationStatus) -> (String, Color32) {
    if !k.calibrated {
        return ("none: presses use the datasheet figures; calibrate it (button above)".into(), theme::WARN);
    }
    let date = k.created_utc.split('T').next().unwrap_or("");
    let mut text = format!(
        "{date}, {} images: gyro {:.0} ppm, mount {:.0} arcsec (1 sigma)",
        k.images, k.gyro_matrix_sigma_ppm_max, k.mount_sigma_arcsec_max
    );
    if !k.source.is_empty() {
        text += &format!(", {}", k.source);
    }
    (text, theme::FG)
}

/// The device clock's UTC: where it comes from, how far off it may be, what is wrong. The star
/// attitude turns with it (Earth 15"/s, Moon 0.55"/s): unbounded is red, over 10 s amber.
pub fn time_quality(t: &TimeQuality) -> (String, Color32) {
    let source = match TimeSource::try_from(t.source) {
        Ok(TimeSource::Unspecified) | Ok(TimeSource::Unknown) => "unknown source",
        Ok(TimeSource::None) => "never set",
        Ok(TimeSource::Rtc) => "RTC",
        Ok(TimeSource::Gnss) => "GNSS",
        Ok(TimeSource::GnssPps) => "GNSS + PPS",
        Ok(TimeSource::Network) => "network",
        Err(_) => "newer source",
    };
    let mut text = source.to_owned();
    match t.uncertainty_s {
        Some(u) if u < 1e-3 => text += &format!(", within {:.0} \u{b5}s", u * 1e6),
        Some(u) if u < 1.0 => text += &format!(", within {:.0} ms", u * 1e3),
        Some(u) => text += &format!(", within {}", super::duration(u)),
        None => text += ", unbounded",
    }
    if t.synchronized {
        text += ", disciplined";
    }
    if !t.detail.is_empty() {
        text += &format!(" ({})", t.detail);
    }
    let colour = match t.uncertainty_s {
        None => theme::BAD,
        Some(u) if u > 10.0 => theme::WARN,
        Some(_) => theme::FG,
    };
    (text, colour)
}

fn row(ui: &mut Ui, name: &str, value: &str, colour: Color32) {
    ui.label(RichText::new(name).color(theme::DIM));
    ui.add(egui::Label::new(RichText::new(value).color(colour)).wrap());
    ui.end_row();
}

fn part(ui: &mut Ui, name: &str, d: Option<&DeviceHealth>) {
    match d {
        None => row(ui, name, "not reported", theme::DIM),
        Some(d) => {
            let (w, c) = super::status_word(d.status);
            let mut t = w.to_owned();
            if !d.backend.is_empty() {
                t += &format!(" ({})", d.backend);
            }
            if !d.detail.is_empty() {
                t += &format!(": {}", d.detail);
            }
            if d.errors > 0 {
                t += &format!(", {} errors", d.errors);
            }
            row(ui, name, &t, c);
        }
    }
}
