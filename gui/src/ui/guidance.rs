//! Slew guidance: an artificial horizon from the live (gyro) attitude, an arrow from the
//! boresight toward the chosen horizon direction, the turn in words, and "slow down".
//!
//! The view is what the camera sees, +-`HALF_VIEW_DEG` across: the boresight is the white
//! cross in the middle; the horizon line sits `elevation_deg` below it (above it when the
//! camera points down), tilted by `roll_deg` (positive roll: the image's right edge dips, so
//! the horizon rises on the right); the yellow ring is the target, `delta_azimuth_deg` to the
//! right and `delta_elevation_deg` up.

use egui::{Color32, Pos2, Rect, RichText, Shape, Stroke, Ui, Vec2, pos2, vec2};

use crate::model::Model;
use crate::proto::{CaptureState, Guidance};
use crate::theme;

/// Half the view's width, degrees.
pub const HALF_VIEW_DEG: f64 = 60.0;
/// Within this of the target on both axes: "hold still".
pub const ON_TARGET_DEG: f64 = 3.0;

pub fn show(ui: &mut Ui, m: &Model) {
    let g = m.state.as_ref().and_then(|s| s.msg.guidance.as_ref());
    let slewing = m.capture_state() == CaptureState::Slew;
    let Some(g) = g.filter(|_| slewing) else {
        let detail = if slewing {
            m.state.as_ref().map(|s| s.msg.message.clone()).unwrap_or_default()
        } else {
            "Guidance appears when the device asks you to turn to the horizon.".to_owned()
        };
        let title = if slewing { "Turn to the horizon" } else { "No slew in progress" };
        super::empty_note(ui, title, &detail);
        return;
    };
    ui.horizontal_top(|ui| {
        let side = ui.available_height().min(ui.available_width() * 0.5).max(120.0);
        let (resp, painter) = ui.allocate_painter(Vec2::splat(side), egui::Sense::hover());
        draw(&painter, resp.rect, g);
        ui.add_space(12.0);
        ui.vertical(|ui| words(ui, g, m));
    });
}

/// The turn in words: ("Turn right 30°", "Tilt down 40°") or "Hold still".
pub fn instructions(g: &Guidance) -> Vec<String> {
    let deg = |v: f64| format!("{:.0}\u{b0}", v.abs());
    let on_az = g.delta_azimuth_deg.abs() < ON_TARGET_DEG;
    let on_el = g.delta_elevation_deg.abs() < ON_TARGET_DEG;
    if on_az && on_el {
        return vec!["On target: hold still".into()];
    }
    let mut out = Vec::new();
    if !on_az {
        let dir = if g.delta_azimuth_deg > 0.0 { "right" } else { "left" };
        out.push(format!("Turn {dir} {}", deg(g.delta_azimuth_deg)));
    }
    if !on_el {
        let dir = if g.delta_elevation_deg > 0.0 { "up" } else { "down" };
        out.push(format!("Tilt {dir} {}", deg(g.delta_elevation_deg)));
    }
    out
}

fn words(ui: &mut Ui, g: &Guidance, m: &Model) {
    if g.too_fast {
        egui::Frame::new()
            .fill(theme::BAD)
            .corner_radius(8)
            .inner_margin(egui::Margin::symmetric(16, 8))
            .show(ui, |ui| {
                ui.label(RichText::new("SLOW DOWN").size(theme::HUGE).color(theme::FG));
            });
        ui.add_space(6.0);
    }
    for line in instructions(g) {
        ui.label(RichText::new(line).size(44.0).color(theme::ACCENT));
    }
    ui.add_space(8.0);
    ui.label(RichText::new(format!(
        "Facing {:.0}\u{b0}, target {:.0}\u{b0}",
        g.azimuth_deg, g.target_azimuth_deg
    )));
    ui.label(
        RichText::new(format!("Elevation {:+.0}\u{b0}, roll {:+.0}\u{b0}", g.elevation_deg, g.roll_deg))
            .color(theme::DIM),
    );
    if let Some(msg) = m.state.as_ref().map(|s| s.msg.message.as_str()).filter(|s| !s.is_empty()) {
        ui.add_space(6.0);
        ui.label(RichText::new(msg).size(theme::SMALL).color(theme::DIM));
    }
}

/// Where the horizon line passes and which way is "down" (toward the ground) in the view.
fn horizon_line(rect: Rect, g: &Guidance) -> (Pos2, Vec2) {
    let k = rect.width() as f64 * 0.5 / HALF_VIEW_DEG;
    let r = g.roll_deg.to_radians();
    let down = vec2(r.sin() as f32, r.cos() as f32);
    let e = g.elevation_deg.clamp(-90.0, 90.0);
    (rect.center() + down * (e * k) as f32, down)
}

/// Clip a convex polygon to the half-plane (q - p0) . n >= 0.
fn clip(poly: &[Pos2], p0: Pos2, n: Vec2) -> Vec<Pos2> {
    let side = |q: Pos2| (q - p0).dot(n);
    let mut out = Vec::new();
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (da, db) = (side(a), side(b));
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            out.push(a + (b - a) * t);
        }
    }
    out
}

pub fn draw(painter: &egui::Painter, rect: Rect, g: &Guidance) {
    let painter = painter.with_clip_rect(rect);
    painter.rect_filled(rect, 0.0, theme::SKY);
    let (p0, down) = horizon_line(rect, g);
    let corners = [rect.left_top(), rect.right_top(), rect.right_bottom(), rect.left_bottom()];
    let ground = clip(&corners, p0, down);
    if ground.len() >= 3 {
        painter.add(Shape::convex_polygon(ground, theme::GROUND, Stroke::NONE));
    }
    let along = vec2(down.y, -down.x);
    let reach = rect.width() * 1.5;
    painter.line_segment([p0 - along * reach, p0 + along * reach], Stroke::new(4.0, theme::FG));
    // Pitch marks every 20 degrees above and below the horizon.
    let k = rect.width() as f64 * 0.5 / HALF_VIEW_DEG;
    for step in [-2.0f64, -1.0, 1.0, 2.0] {
        let c = p0 - down * (step * 20.0 * k) as f32;
        painter.line_segment([c - along * 30.0, c + along * 30.0], Stroke::new(2.0, Color32::from_gray(220)));
    }
    // Target, clamped to the view's edge.
    let c = rect.center();
    let raw = c + vec2((g.delta_azimuth_deg * k) as f32, (-g.delta_elevation_deg * k) as f32);
    let inner = rect.shrink(26.0);
    let target = pos2(raw.x.clamp(inner.left(), inner.right()), raw.y.clamp(inner.top(), inner.bottom()));
    let on = g.delta_azimuth_deg.abs() < ON_TARGET_DEG && g.delta_elevation_deg.abs() < ON_TARGET_DEG;
    let ring = if on { theme::OK } else { theme::ACCENT };
    painter.circle_stroke(target, 20.0, Stroke::new(5.0, ring));
    // Arrow from the boresight toward the target.
    let d = target - c;
    if d.length() > 36.0 {
        let u = d.normalized();
        let tip = target - u * 24.0;
        let colour = if g.too_fast { theme::BAD } else { theme::ACCENT };
        painter.line_segment([c + u * 18.0, tip - u * 18.0], Stroke::new(10.0, colour));
        let side = vec2(-u.y, u.x);
        painter.add(Shape::convex_polygon(
            vec![tip, tip - u * 30.0 + side * 18.0, tip - u * 30.0 - side * 18.0],
            colour,
            Stroke::NONE,
        ));
    }
    // Boresight cross.
    let s = Stroke::new(3.0, theme::FG);
    painter.line_segment([c - vec2(16.0, 0.0), c + vec2(16.0, 0.0)], s);
    painter.line_segment([c - vec2(0.0, 16.0), c + vec2(0.0, 16.0)], s);
    painter.rect_stroke(rect, 0.0, Stroke::new(2.0, theme::EDGE), egui::StrokeKind::Inside);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(daz: f64, del: f64) -> Guidance {
        Guidance { delta_azimuth_deg: daz, delta_elevation_deg: del, ..Default::default() }
    }

    #[test]
    fn words_follow_the_deltas() {
        assert_eq!(instructions(&g(-30.0, -40.0)), vec!["Turn left 30\u{b0}", "Tilt down 40\u{b0}"]);
        assert_eq!(instructions(&g(12.4, 0.5)), vec!["Turn right 12\u{b0}"]);
        assert_eq!(instructions(&g(1.0, -1.0)), vec!["On target: hold still"]);
    }

    #[test]
    fn horizon_below_when_pointing_up_and_rises_right_with_positive_roll() {
        let rect = Rect::from_min_size(Pos2::ZERO, vec2(300.0, 300.0));
        let (p0, _) = horizon_line(rect, &Guidance { elevation_deg: 30.0, ..Default::default() });
        assert!(p0.y > 150.0);
        let (_, down) = horizon_line(rect, &Guidance { roll_deg: 10.0, ..Default::default() });
        let along = vec2(down.y, -down.x); // toward the right
        assert!(along.x > 0.0 && along.y < 0.0, "right end up on screen");
    }

    #[test]
    fn clip_halves_a_square() {
        let sq = [pos2(0.0, 0.0), pos2(2.0, 0.0), pos2(2.0, 2.0), pos2(0.0, 2.0)];
        let lower = clip(&sq, pos2(1.0, 1.0), vec2(0.0, 1.0));
        assert_eq!(lower.len(), 4);
        assert!(lower.iter().all(|p| p.y >= 1.0 - 1e-6));
    }
}
