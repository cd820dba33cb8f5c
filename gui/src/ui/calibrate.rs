//! The IMU's sky calibration: what it is and a START button; while it runs, where to point
//! (a sky dial: the horizon as the outer ring, the zenith in the middle, north up) and the
//! images taken so far; at the end the figures the device stored, or why it failed.

use egui::{Color32, Pos2, RichText, Stroke, Ui, Vec2};

use super::{Action, big_button};
use crate::model::Model;
use crate::proto::{self, CalibrationPhase};
use crate::theme;

/// Whether START takes a press now: the device is there and idle (not capturing, not
/// calibrating already).
pub fn can_calibrate(m: &Model, now_ns: i64) -> bool {
    super::locate::can_locate(m, now_ns)
}

pub fn show(ui: &mut Ui, m: &Model, now_ns: i64) -> Option<Action> {
    let last = m.calibration.as_ref().map(|c| &c.msg);
    let phase = last.and_then(|c| CalibrationPhase::try_from(c.phase).ok());
    if m.calibrating() || m.calibration_running() {
        return running(ui, last);
    }
    ui.columns(2, |cols| {
        let a = intro(&mut cols[0], m, now_ns);
        match (phase, last) {
            (Some(CalibrationPhase::Done), Some(c)) => done(&mut cols[1], c),
            (Some(CalibrationPhase::Failed), Some(c)) => failed(&mut cols[1], c),
            _ => {}
        }
        a
    })
}

fn intro(ui: &mut Ui, m: &Model, now_ns: i64) -> Option<Action> {
    ui.label(RichText::new("Calibrate the IMU").size(theme::HEADING).color(theme::ACCENT));
    ui.add_space(6.0);
    ui.label(
        RichText::new(
            "About two minutes under a clear sky: point where the screen shows, hold still for \
             the star image, press the button, and go on to the next (10 orientations). \
             Every press afterwards uses the result.",
        )
        .size(theme::SMALL),
    );
    ui.add_space(10.0);
    let enabled = can_calibrate(m, now_ns);
    let pressed =
        big_button(ui, "START", theme::BUTTON, theme::ACCENT, theme::BG, egui::vec2(220.0, 80.0), enabled);
    if !enabled {
        let why =
            if m.capturing() { "A press is running: wait for its fix" } else { "Waiting for the device" };
        ui.label(RichText::new(why).size(theme::SMALL).color(theme::DIM));
    }
    pressed.then_some(Action::Calibrate)
}

fn running(ui: &mut Ui, c: Option<&proto::Calibration>) -> Option<Action> {
    let mut action = None;
    let Some(c) = c else {
        ui.label(RichText::new("Calibrating the IMU").size(theme::HEADING).color(theme::ACCENT));
        ui.label(RichText::new("Waiting for the device's first step").size(theme::BODY));
        return None;
    };
    ui.columns(2, |cols| {
        let ui = &mut cols[0];
        let step = if c.image > 0 { format!("Image {} of {}", c.image, c.images) } else { "Solving".into() };
        ui.label(RichText::new(step).size(theme::HEADING).color(theme::ACCENT));
        ui.label(RichText::new(&c.message).size(theme::SMALL));
        if let Some(t) = &c.target {
            ui.label(
                RichText::new(format!(
                    "az {:.0}\u{b0} el {:.0}\u{b0} roll {:+.0}\u{b0}",
                    t.azimuth_deg, t.elevation_deg, t.roll_deg
                ))
                .font(theme::mono(24.0)),
            );
        }
        ui.add_space(4.0);
        taken_chips(ui, c);
        if big_button(
            ui,
            "CANCEL",
            theme::BUTTON,
            theme::BAD,
            theme::BG,
            egui::vec2(180.0, theme::TOUCH),
            true,
        ) {
            action = Some(Action::Cancel);
        }
        sky_dial(&mut cols[1], c.target.as_ref());
    });
    action
}

/// One square per orientation, ten to a row: taken (green), failed (red), now (yellow), to
/// come (grey); and the last failure's reason.
fn taken_chips(ui: &mut Ui, c: &proto::Calibration) {
    const SIDE: f32 = 24.0;
    const GAP: f32 = 5.0;
    let per_row = 10u32;
    let rows = c.images.div_ceil(per_row).max(1);
    let size = Vec2::new(per_row as f32 * (SIDE + GAP), rows as f32 * (SIDE + GAP));
    let (rect, _) = ui.allocate_exact_size(size, egui::Sense::hover());
    let p = ui.painter_at(rect);
    for i in 1..=c.images {
        let t = c.taken.iter().find(|t| t.image == i);
        let fill = match t {
            Some(t) if t.ok => theme::OK,
            Some(_) => theme::BAD,
            None if i == c.image => theme::ACCENT,
            None => theme::PANEL,
        };
        let (row, col) = ((i - 1) / per_row, (i - 1) % per_row);
        let min = rect.min + Vec2::new(col as f32 * (SIDE + GAP), row as f32 * (SIDE + GAP));
        p.rect_filled(egui::Rect::from_min_size(min, Vec2::splat(SIDE)), 4.0, fill);
    }
    let line = match c.taken.iter().rev().find(|t| !t.ok) {
        Some(bad) => format!("Image {}: {}", bad.image, bad.failure),
        None => format!("{} of {} images taken", c.taken.len(), c.images),
    };
    ui.label(RichText::new(line).size(theme::SMALL).color(theme::WARN));
}

/// The sky seen from below: the outer ring is the horizon, the centre the zenith, north up and
/// east right; the target is the boresight's direction.
fn sky_dial(ui: &mut Ui, target: Option<&proto::CalibrationTarget>) {
    let size = ui.available_width().min(ui.available_height()).clamp(120.0, 300.0);
    let (rect, _) = ui.allocate_exact_size(Vec2::splat(size), egui::Sense::hover());
    let p = ui.painter_at(rect);
    let c = rect.center();
    let r = 0.42 * size;
    p.circle_filled(c, r, theme::SKY);
    for k in [1.0, 2.0 / 3.0, 1.0 / 3.0] {
        p.circle_stroke(c, r * k, Stroke::new(1.0, theme::EDGE));
    }
    for (label, az) in [("N", 0.0_f32), ("E", 90.0), ("S", 180.0), ("W", 270.0)] {
        let pos = dial_point(c, r * 1.13, az, 0.0);
        p.text(pos, egui::Align2::CENTER_CENTER, label, theme::font(theme::SMALL), theme::FG);
    }
    if let Some(t) = target {
        let at = dial_point(c, r, t.azimuth_deg as f32, t.elevation_deg.clamp(0.0, 90.0) as f32);
        p.line_segment([c, at], Stroke::new(2.0, theme::ACCENT));
        p.circle_filled(at, 12.0, theme::ACCENT);
        p.circle_stroke(at, 18.0, Stroke::new(2.0, Color32::WHITE));
    }
}

fn dial_point(c: Pos2, r: f32, azimuth_deg: f32, elevation_deg: f32) -> Pos2 {
    let rho = r * (90.0 - elevation_deg) / 90.0;
    let a = azimuth_deg.to_radians();
    Pos2::new(c.x + rho * a.sin(), c.y - rho * a.cos())
}

fn done(ui: &mut Ui, c: &proto::Calibration) {
    ui.label(RichText::new("Calibrated").size(theme::HEADING).color(theme::OK));
    ui.label(RichText::new(&c.message).size(theme::SMALL));
    let Some(r) = &c.result else { return };
    let three = |v: &[f64], f: &dyn Fn(f64) -> String| v.iter().map(|x| f(*x)).collect::<Vec<_>>().join("/");
    ui.add_space(6.0);
    let lines = [
        ("gyro scale", format!("{} ppm", three(&r.gyro_scale_ppm, &|x| format!("{x:+.0}")))),
        ("gyro sigma", format!("{:.0} ppm, worst term", r.gyro_matrix_sigma_ppm_max)),
        ("mount sigma", format!("{}\u{2033}", three(&r.mount_sigma_arcsec, &|x| format!("{x:.0}")))),
        ("accel bias", format!("{} mg", three(&r.accel_bias_mg, &|x| format!("{x:+.1}")))),
        ("used", format!("{} images, {} stills", r.images_used, r.stills_used)),
    ];
    for (k, v) in lines {
        ui.label(RichText::new(format!("{k:<12}{v}")).font(theme::mono(17.0)));
    }
    ui.label(RichText::new(&r.calibration_file).size(theme::SMALL).color(theme::DIM));
}

fn failed(ui: &mut Ui, c: &proto::Calibration) {
    ui.label(RichText::new("Calibration failed").size(theme::HEADING).color(theme::BAD));
    ui.label(RichText::new(&c.message).size(theme::BODY));
}
