//! The status bar across the top: the link and the device, the capture state, the battery
//! (and "Powering off" once a low-battery shutdown is under way).

use egui::{RichText, Ui};

use crate::model::{LinkState, Model};
use crate::theme;

pub fn show(ui: &mut Ui, m: &Model, now_ns: i64) {
    ui.horizontal_centered(|ui| {
        let (text, color) = link_summary(m, now_ns);
        let (rect, _) = ui.allocate_exact_size(egui::vec2(20.0, 20.0), egui::Sense::hover());
        ui.painter().circle_filled(rect.center(), 9.0, color);
        ui.label(RichText::new(text).size(theme::BODY).color(color));
        ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
            let battery = m.health.as_ref().and_then(|h| h.msg.battery.as_ref());
            if battery.is_some_and(|b| !b.shutdown_reason.is_empty()) {
                ui.label(RichText::new("Powering off").color(theme::BAD));
            }
            if let Some(b) = battery {
                if let Some(c) = b.charge_fraction {
                    let color = if c < 0.15 {
                        theme::BAD
                    } else if c < 0.3 {
                        theme::WARN
                    } else {
                        theme::FG
                    };
                    let plug = if b.charging == Some(true) { " charging" } else { "" };
                    ui.label(RichText::new(format!("Battery {:.0} %{plug}", c * 100.0)).color(color));
                }
            }
            if m.device.is_some() {
                let s = m.capture_state();
                ui.label(RichText::new(super::state_title(s)).color(theme::ACCENT));
            }
        });
    });
}

/// One line about the link and the device, and its colour.
pub fn link_summary(m: &Model, now_ns: i64) -> (String, egui::Color32) {
    match (&m.link, &m.device) {
        (LinkState::Connected { .. }, Some(d)) => match m.silence_s(now_ns) {
            Some(s) if s < crate::model::SILENT_AFTER_S => (format!("{d} connected"), theme::OK),
            Some(s) => (format!("{d} silent for {}", super::duration(s)), theme::WARN),
            None => (format!("Waiting for {d}"), theme::WARN),
        },
        (LinkState::Connected { .. }, None) => ("Connected: waiting for a device".into(), theme::WARN),
        (_, Some(d)) => (format!("Waiting for device {d}"), theme::BAD),
        (_, None) => ("Waiting for device".into(), theme::BAD),
    }
}
