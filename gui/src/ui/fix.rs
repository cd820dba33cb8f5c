//! The last fix: latitude, longitude, height, its age, the horizontal error ellipse from the
//! ENU covariance, its integrity (OK / AMBIGUOUS / FAULT and the protection level), and how
//! it was obtained (solver, stars, horizon points, residual, time).

use egui::{Color32, Pos2, Rect, RichText, Shape, Stroke, Ui, Vec2, vec2};

use crate::model::{Ellipse, Model};
use crate::proto::{self, IntegrityStatus};
use crate::theme;

pub fn show(ui: &mut Ui, m: &Model, now_ns: i64) {
    let Some(f) = &m.fix else {
        super::empty_note(ui, "No fix yet", "Press LOCATE on the Capture screen.");
        return;
    };
    let f = &f.msg;
    let age = m.fix_age_s(now_ns).map(super::duration).unwrap_or_else(|| "?".into());
    if !f.ok {
        ui.label(RichText::new("No fix").size(theme::HEADING).color(theme::BAD));
        ui.label(RichText::new(&f.reason).size(theme::BODY));
        if let Some(g) = &f.integrity {
            integrity(ui, g, None);
        }
        ui.label(RichText::new(format!("Cause: {}", super::failure_text(f.failure))).color(theme::DIM));
        ui.label(RichText::new(format!("{age} ago, bundle {}", f.bundle_id)).color(theme::DIM));
        return;
    }
    let ellipse = Ellipse::from_covariance(&f.covariance_enu_m2);
    ui.horizontal_top(|ui| {
        let w = (ui.available_width() - 290.0).max(200.0);
        ui.allocate_ui(vec2(w, ui.available_height()), |ui| {
            ui.vertical(|ui| {
                let big = theme::mono(40.0);
                if let (Some(la), Some(lo), Some(h)) = (f.lat_deg, f.lon_deg, f.height_m) {
                    ui.label(RichText::new(super::lat(la)).font(big.clone()).color(theme::ACCENT));
                    ui.label(RichText::new(super::lon(lo)).font(big).color(theme::ACCENT));
                    ui.label(RichText::new(format!("Height {}", super::metres(h))).size(theme::BODY));
                }
                ui.label(RichText::new(format!("{age} ago")).size(theme::BODY));
                if let Some(e) = ellipse {
                    ui.label(RichText::new(format!(
                        "Error (1 sigma): {} x {}, up {}",
                        super::metres(e.major_m),
                        super::metres(e.minor_m),
                        super::metres(e.vertical_m)
                    )));
                }
                if let Some(g) = &f.integrity {
                    let guidance = m.state.as_ref().and_then(|s| s.msg.guidance.as_ref());
                    integrity(ui, g, guidance);
                }
                ui.label(RichText::new(how(f)).size(theme::SMALL).color(theme::DIM));
                if let Some(t) = &f.truth_error {
                    ui.label(
                        RichText::new(format!(
                            "Simulated: off by {} across, {} up",
                            super::metres(t.horizontal_m),
                            super::metres(t.vertical_m)
                        ))
                        .size(theme::SMALL)
                        .color(theme::DIM),
                    );
                }
            });
        });
        let side = ui.available_height().clamp(120.0, 280.0);
        let (resp, painter) = ui.allocate_painter(Vec2::splat(side), egui::Sense::hover());
        draw_ellipse(&painter, resp.rect, ellipse);
    });
}

/// The integrity status as a word and its colour (green, amber, red).
pub fn integrity_word(status: i32) -> (&'static str, Color32) {
    match IntegrityStatus::try_from(status) {
        Ok(IntegrityStatus::Ok) => ("OK", theme::OK),
        Ok(IntegrityStatus::Ambiguous) => ("AMBIGUOUS", theme::WARN),
        Ok(IntegrityStatus::Fault) => ("FAULT", theme::BAD),
        Ok(IntegrityStatus::Unspecified) => ("UNKNOWN", theme::DIM),
        Err(_) => ("NEWER", theme::DIM),
    }
}

/// "Integrity OK, HPL 23.4 m"; a fault without a bound says only "Integrity FAULT", with its
/// kind when the device names it ("Integrity FAULT (near horizon)").
pub fn integrity_summary(g: &proto::Integrity) -> String {
    let (word, _) = integrity_word(g.status);
    let word = if g.status == IntegrityStatus::Fault as i32 && !g.fault.is_empty() {
        format!("{word} ({})", g.fault.replace('_', " "))
    } else {
        word.to_owned()
    };
    match g.hpl_m {
        Some(h) => format!("Integrity {word}, HPL {}", super::metres(h)),
        None if g.status == IntegrityStatus::Fault as i32 => format!("Integrity {word}"),
        None => format!("Integrity {word}, HPL unbounded"),
    }
}

/// The line under the summary: for an ambiguous fix what to do (the heading the device
/// suggests in the state's guidance, else its reason), for a fault its reason; `None` for OK.
pub fn integrity_hint(g: &proto::Integrity, guidance: Option<&proto::Guidance>) -> Option<String> {
    match IntegrityStatus::try_from(g.status) {
        Ok(IntegrityStatus::Ambiguous) => {
            let n = g.hypotheses.len();
            let fit = if n >= 2 { format!("{n} places fit") } else { "Several places fit".to_owned() };
            Some(match guidance {
                Some(h) => format!("{fit}: press again facing {:.0}\u{b0}", h.target_azimuth_deg),
                None if !g.reason.is_empty() => format!("{fit}: {}", g.reason),
                None => format!("{fit}: press again facing another way"),
            })
        }
        Ok(IntegrityStatus::Fault) if !g.reason.is_empty() => Some(g.reason.clone()),
        _ => None,
    }
}

/// The integrity summary in its status's colour, and the hint under it.
fn integrity(ui: &mut Ui, g: &proto::Integrity, guidance: Option<&proto::Guidance>) {
    let (_, colour) = integrity_word(g.status);
    ui.label(RichText::new(integrity_summary(g)).size(theme::BODY).color(colour));
    if let Some(hint) = integrity_hint(g, guidance) {
        ui.label(RichText::new(hint).size(theme::SMALL).color(colour));
    }
}

/// How the fix was obtained, one line.
pub fn how(f: &crate::proto::Fix) -> String {
    let mut parts = vec![format!("solver {}", if f.method.is_empty() { "?" } else { &f.method })];
    if let Some(n) = f.stars_matched {
        parts.push(format!("{n} stars"));
    }
    if let Some(n) = f.horizon_points {
        parts.push(format!("{n} horizon points"));
    }
    if let Some(r) = f.rms_px {
        parts.push(format!("rms {r:.2} px"));
    }
    if let Some(t) = f.elapsed.iter().find(|e| e.stage == "total") {
        parts.push(format!("{:.1} s", t.elapsed_s));
    }
    parts.push(if f.request_id.is_empty() {
        "button press".into()
    } else {
        format!("request {}", f.request_id)
    });
    parts.join(", ")
}

fn draw_ellipse(painter: &egui::Painter, rect: Rect, e: Option<Ellipse>) {
    painter.rect_filled(rect, 8.0, theme::PANEL);
    let c = rect.center();
    let axis = Stroke::new(1.0, theme::EDGE);
    painter.line_segment([rect.center_top() + vec2(0.0, 30.0), rect.center_bottom() - vec2(0.0, 8.0)], axis);
    painter.line_segment([rect.left_center() + vec2(8.0, 0.0), rect.right_center() - vec2(8.0, 0.0)], axis);
    painter.text(
        rect.center_top() + vec2(0.0, 4.0),
        egui::Align2::CENTER_TOP,
        "N",
        theme::font(theme::BODY),
        theme::FG,
    );
    let Some(e) = e.filter(|e| e.major_m > 0.0) else {
        painter.text(c, egui::Align2::CENTER_CENTER, "no covariance", theme::font(theme::SMALL), theme::DIM);
        return;
    };
    // The 2-sigma ellipse fills 80 % of the box; 1 sigma inside it.
    let k = 0.4 * rect.width().min(rect.height()) as f64 / (2.0 * e.major_m);
    let th = e.azimuth_deg.to_radians();
    let (major, minor) = ((th.sin(), th.cos()), (th.cos(), -th.sin())); // (east, north)
    let ring = |n_sigma: f64| -> Vec<Pos2> {
        (0..72)
            .map(|i| {
                let t = i as f64 / 72.0 * std::f64::consts::TAU;
                let (a, b) = (n_sigma * e.major_m * t.cos(), n_sigma * e.minor_m * t.sin());
                let east = a * major.0 + b * minor.0;
                let north = a * major.1 + b * minor.1;
                c + vec2((east * k) as f32, (-north * k) as f32)
            })
            .collect()
    };
    painter.add(Shape::closed_line(ring(2.0), Stroke::new(2.0, theme::DIM)));
    painter.add(Shape::closed_line(ring(1.0), Stroke::new(4.0, theme::ACCENT)));
    painter.circle_filled(c, 5.0, theme::FG);
    painter.text(
        rect.center_bottom() - vec2(0.0, 6.0),
        egui::Align2::CENTER_BOTTOM,
        format!("2 sigma: {} across", super::metres(4.0 * e.major_m)),
        theme::font(theme::SMALL),
        theme::DIM,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(status: IntegrityStatus, hpl_m: Option<f64>, reason: &str, n: usize) -> proto::Integrity {
        proto::Integrity {
            status: status as i32,
            hpl_m,
            reason: reason.into(),
            hypotheses: vec![proto::Hypothesis::default(); n],
            ..Default::default()
        }
    }

    #[test]
    fn integrity_words_summaries_and_hints() {
        assert_eq!(integrity_word(IntegrityStatus::Ok as i32), ("OK", theme::OK));
        assert_eq!(integrity_word(IntegrityStatus::Ambiguous as i32), ("AMBIGUOUS", theme::WARN));
        assert_eq!(integrity_word(IntegrityStatus::Fault as i32), ("FAULT", theme::BAD));
        assert_eq!(integrity_word(9).0, "NEWER");
        let ok = g(IntegrityStatus::Ok, Some(23.4), "", 1);
        assert_eq!(integrity_summary(&ok), "Integrity OK, HPL 23.4 m");
        assert_eq!(integrity_hint(&ok, None), None);
        let amb = g(IntegrityStatus::Ambiguous, None, "", 3);
        assert_eq!(integrity_summary(&amb), "Integrity AMBIGUOUS, HPL unbounded");
        assert_eq!(integrity_hint(&amb, None).unwrap(), "3 places fit: press again facing another way");
        let heading = proto::Guidance { target_azimuth_deg: 359.6, ..Default::default() };
        assert_eq!(
            integrity_hint(&amb, Some(&heading)).unwrap(),
            "3 places fit: press again facing 360\u{b0}"
        );
        let fault = g(IntegrityStatus::Fault, None, "press again", 0);
        assert_eq!(integrity_summary(&fault), "Integrity FAULT");
        assert_eq!(integrity_hint(&fault, None).as_deref(), Some("press again"));
        let near = proto::Integrity { fault: "near_horizon".into(), ..fault };
        assert_eq!(integrity_summary(&near), "Integrity FAULT (near horizon)");
    }
}
