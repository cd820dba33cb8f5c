//! The home screen when no capture runs: the big press-to-locate button, what happened last,
//! or "waiting for device" with what the link is doing.

use egui::{RichText, Ui};

use super::{Action, big_button};
use crate::model::{LinkState, Model};
use crate::proto::CaptureState;
use crate::theme;

/// A Locate sent this long ago without an echo no longer blocks the button.
pub const PENDING_TIMEOUT_S: f64 = 5.0;

/// Whether the Locate button takes a press now.
pub fn can_locate(m: &Model, now_ns: i64) -> bool {
    let pending = m.pending.as_ref().is_some_and(|p| (now_ns - p.sent_ns) as f64 * 1e-9 < PENDING_TIMEOUT_S);
    m.device.is_some() && m.device_online(now_ns) && !m.capturing() && !m.calibrating() && !pending
}

pub fn show(ui: &mut Ui, m: &Model, now_ns: i64) -> Option<Action> {
    let mut action = None;
    let online = m.device.is_some() && m.device_online(now_ns);
    ui.add_space(8.0);
    ui.columns(2, |cols| {
        cols[0].vertical_centered(|ui| {
            ui.add_space(12.0);
            let enabled = can_locate(m, now_ns);
            if big_button(
                ui,
                "LOCATE",
                theme::HUGE,
                theme::ACCENT,
                theme::BG,
                egui::vec2(340.0, 230.0),
                enabled,
            ) {
                action = Some(Action::Locate);
            }
            ui.add_space(8.0);
            let warming = m.capture_state() == CaptureState::Warming;
            let hint = if !online {
                "Takes a press once the device answers"
            } else if warming {
                "Starting up: a press now waits until the device is ready"
            } else if m.pending.is_some() && !enabled {
                "Asking the device..."
            } else {
                "Point at the sky, press, hold still"
            };
            ui.label(RichText::new(hint).size(theme::SMALL).color(theme::DIM));
        });
        let ui = &mut cols[1];
        ui.add_space(12.0);
        if !online {
            waiting(ui, m, now_ns);
        } else if m.capture_state() == CaptureState::Warming {
            warming(ui, m);
        } else {
            last_result(ui, m, now_ns);
        }
    });
    action
}

fn waiting(ui: &mut Ui, m: &Model, now_ns: i64) {
    ui.label(RichText::new("Waiting for device").size(theme::HEADING).color(theme::ACCENT));
    ui.add_space(8.0);
    let line = match &m.link {
        LinkState::Idle => "Starting the link".to_owned(),
        LinkState::Connecting { endpoint, attempt, .. } => {
            format!("Connecting to {endpoint} (attempt {attempt})")
        }
        LinkState::Connected { endpoint, .. } => match (&m.device, m.silence_s(now_ns)) {
            (Some(d), Some(s)) => format!("{d} has been silent for {}", super::duration(s)),
            (Some(d), None) => format!("Connected to {endpoint}; no message from {d} yet"),
            (None, _) => format!("Connected to {endpoint}; no device has published its state yet"),
        },
        LinkState::Disconnected { reason, .. } => reason.clone(),
    };
    ui.label(RichText::new(line).size(theme::BODY));
    if let LinkState::Connecting { last_error: Some(e), .. } = &m.link {
        ui.label(RichText::new(first_line(e)).size(theme::SMALL).color(theme::DIM));
    }
    ui.add_space(8.0);
    ui.label(
        RichText::new("Is the device service running and the cable in?").size(theme::SMALL).color(theme::DIM),
    );
}

/// Start-up: the solver's kernels compile (first start after an update: minutes) or load.
fn warming(ui: &mut Ui, m: &Model) {
    ui.label(RichText::new("Starting up").size(theme::HEADING).color(theme::ACCENT));
    let Some(s) = &m.state else { return };
    if let Some(w) = &s.msg.warm_up {
        let done = if w.steps > 0 { w.step as f32 / w.steps as f32 } else { 0.0 };
        ui.add(egui::ProgressBar::new(done).text(format!("{} of {}", w.step, w.steps)));
        ui.label(RichText::new(&w.what).size(theme::BODY));
        if w.press_queued {
            ui.label(RichText::new("Your press is queued: it starts when ready").color(theme::OK));
        }
    }
    ui.label(
        RichText::new(
            "The first start after an update prepares the solver (minutes); later starts take seconds.",
        )
        .size(theme::SMALL)
        .color(theme::DIM),
    );
}

fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or("").chars().take(90).collect()
}

fn last_result(ui: &mut Ui, m: &Model, now_ns: i64) {
    if let Some(e) = &m.send_error {
        ui.label(RichText::new(format!("Could not send: {e}")).color(theme::BAD));
    }
    let state = m.capture_state();
    if state == CaptureState::Failed {
        let msg = m.state.as_ref().map(|s| s.msg.message.as_str()).unwrap_or("");
        ui.label(RichText::new("Last capture failed").size(theme::HEADING).color(theme::BAD));
        ui.label(RichText::new(msg).size(theme::BODY));
        if let Some(s) = &m.state {
            ui.label(
                RichText::new(format!("Cause: {}", super::failure_text(s.msg.failure))).color(theme::DIM),
            );
        }
        return;
    }
    match &m.fix {
        Some(f) if f.msg.ok => {
            ui.label(RichText::new("Last fix").size(theme::HEADING).color(theme::ACCENT));
            if let (Some(la), Some(lo)) = (f.msg.lat_deg, f.msg.lon_deg) {
                ui.label(RichText::new(super::lat(la)).font(theme::mono(30.0)));
                ui.label(RichText::new(super::lon(lo)).font(theme::mono(30.0)));
            }
            if let Some(age) = m.fix_age_s(now_ns) {
                ui.label(RichText::new(format!("{} ago", super::duration(age))).color(theme::DIM));
            }
        }
        Some(f) => {
            ui.label(RichText::new("Last capture: no fix").size(theme::HEADING).color(theme::BAD));
            ui.label(RichText::new(&f.msg.reason).size(theme::BODY));
        }
        None => {
            ui.label(RichText::new("Ready").size(theme::HEADING).color(theme::OK));
            let msg = m.state.as_ref().map(|s| s.msg.message.as_str()).filter(|s| !s.is_empty());
            ui.label(RichText::new(msg.unwrap_or("No fix yet: press LOCATE")).size(theme::BODY));
        }
    }
}
