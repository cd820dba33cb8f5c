//! The capture in progress: which step, what to do, the exposure, stars matched, time left,
//! and Cancel.

use egui::{RichText, Ui};

use super::{Action, big_button};
use crate::model::Model;
use crate::proto::CaptureState;
use crate::theme;

/// The steps shown across the top, and the states each covers.
const STEPS: [(&str, CaptureState); 5] = [
    ("Stars", CaptureState::StarExposure),
    ("Attitude", CaptureState::StarSolve),
    ("Slew", CaptureState::Slew),
    ("Horizon", CaptureState::HorizonExposure),
    ("Position", CaptureState::Solve),
];

pub fn show(ui: &mut Ui, m: &Model, now_ns: i64) -> Option<Action> {
    let mut action = None;
    let Some(st) = &m.state else { return None };
    let s = &st.msg;
    let current = m.capture_state();
    steps(ui, current);
    ui.add_space(6.0);
    ui.horizontal_top(|ui| {
        let w = ui.available_width() - 230.0;
        ui.allocate_ui(egui::vec2(w.max(200.0), ui.available_height()), |ui| {
            ui.vertical(|ui| {
                ui.label(
                    RichText::new(super::state_title(current)).size(theme::HEADING).color(theme::ACCENT),
                );
                if !s.message.is_empty() {
                    ui.label(RichText::new(&s.message).size(theme::BODY));
                }
                ui.add_space(6.0);
                egui::Grid::new("progress").num_columns(2).min_row_height(34.0).spacing([24.0, 6.0]).show(
                    ui,
                    |ui| {
                        if let Some(e) = &s.exposure {
                            row(ui, "Exposure", format!("{:.2} s at gain {:.1}", e.exposure_s, e.gain));
                        }
                        if let Some(n) = s.stars_matched {
                            row(ui, "Stars matched", n.to_string());
                        }
                        if let Some(r) = m.remaining_s(now_ns) {
                            row(ui, "Time left", format!("about {}", super::duration(r)));
                        }
                        if s.attempt > 1 {
                            row(ui, "Attempt", s.attempt.to_string());
                        }
                    },
                );
            });
        });
        ui.vertical(|ui| {
            ui.add_space(16.0);
            if big_button(ui, "Cancel", theme::BUTTON, theme::BAD, theme::FG, egui::vec2(210.0, 110.0), true)
            {
                action = Some(Action::Cancel);
            }
            if current == CaptureState::Slew {
                ui.add_space(8.0);
                if big_button(
                    ui,
                    "Show guide",
                    theme::BODY,
                    theme::PANEL,
                    theme::FG,
                    egui::vec2(210.0, 64.0),
                    true,
                ) {
                    action = Some(Action::Show(super::Screen::Guide));
                }
            }
        });
    });
    action
}

fn row(ui: &mut Ui, name: &str, value: String) {
    ui.label(RichText::new(name).color(theme::DIM));
    ui.label(RichText::new(value).font(theme::mono(theme::BODY)));
    ui.end_row();
}

fn steps(ui: &mut Ui, current: CaptureState) {
    let idx = STEPS.iter().position(|(_, s)| *s == current);
    ui.horizontal(|ui| {
        for (i, (name, _)) in STEPS.iter().enumerate() {
            let (fill, text) = match idx {
                Some(k) if i < k => (theme::PANEL, theme::OK),
                Some(k) if i == k => (theme::ACCENT, theme::BG),
                _ => (theme::BG, theme::DIM),
            };
            egui::Frame::new()
                .fill(fill)
                .stroke(egui::Stroke::new(2.0, theme::EDGE))
                .corner_radius(6)
                .inner_margin(egui::Margin::symmetric(10, 4))
                .show(ui, |ui| {
                    ui.label(RichText::new(*name).size(theme::SMALL).color(text));
                });
        }
    });
}
