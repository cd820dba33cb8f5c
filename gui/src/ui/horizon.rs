//! The horizon image's thumbnail with the extracted (observed) horizon points and the fit's
//! prediction drawn over it, scaled from full-image pixels to the thumbnail on screen.

use egui::{
    Color32, ColorImage, Pos2, Rect, RichText, Stroke, TextureHandle, TextureOptions, Ui, pos2, vec2,
};

use crate::model::{Model, Picture};
use crate::theme;

/// The uploaded thumbnail, kept while its picture is the latest.
#[derive(Default)]
pub struct Textures {
    horizon: Option<(u64, TextureHandle)>,
}

impl Textures {
    fn get(&mut self, ctx: &egui::Context, p: &Picture) -> Option<TextureHandle> {
        let t = p.thumbnail.as_ref()?;
        if self.horizon.as_ref().map(|(v, _)| *v) != Some(p.version) {
            let img = ColorImage::from_gray([t.width, t.height], &t.pixels);
            self.horizon =
                Some((p.version, ctx.load_texture("horizon-thumbnail", img, TextureOptions::LINEAR)));
        }
        self.horizon.as_ref().map(|(_, h)| h.clone())
    }
}

/// At most this many observed points are drawn (evenly thinned).
pub const MAX_DRAWN: usize = 600;

pub fn show(ui: &mut Ui, m: &Model, tex: &mut Textures) {
    let Some(p) = &m.horizon_image else {
        super::empty_note(ui, "No horizon image yet", "It appears after the horizon exposure.");
        return;
    };
    let points = m.horizon_points.as_ref().map(|h| &h.msg);
    ui.horizontal_top(|ui| {
        let avail = vec2((ui.available_width() - 220.0).max(80.0), ui.available_height().max(60.0));
        let (w, h) = (p.width_px.max(1) as f32, p.height_px.max(1) as f32);
        let scale = (avail.x / w).min(avail.y / h);
        let size = vec2(w * scale, h * scale);
        let (resp, painter) = ui.allocate_painter(size, egui::Sense::hover());
        let rect = resp.rect;
        match tex.get(ui.ctx(), p) {
            Some(t) => {
                painter.image(
                    t.id(),
                    rect,
                    Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)),
                    Color32::WHITE,
                );
            }
            None => {
                painter.rect_filled(rect, 0.0, theme::PANEL);
                painter.text(
                    rect.center(),
                    egui::Align2::CENTER_CENTER,
                    &p.problem,
                    theme::font(theme::SMALL),
                    theme::DIM,
                );
            }
        }
        if let Some(hp) = points {
            overlay(&painter, rect, p, hp);
        }
        painter.rect_stroke(rect, 0.0, Stroke::new(2.0, theme::EDGE), egui::StrokeKind::Outside);
        ui.add_space(8.0);
        ui.vertical(|ui| {
            ui.label(RichText::new("Horizon").size(theme::HEADING).color(theme::ACCENT));
            match points {
                Some(hp) => {
                    let n = hp.observed_uv_px.len() / 2;
                    let k = hp
                        .predicted_uv_px
                        .chunks_exact(2)
                        .filter(|c| c[0].is_finite() && c[1].is_finite())
                        .count();
                    legend(ui, theme::ACCENT, &format!("Observed: {n}"));
                    legend(ui, theme::PREDICTED, &format!("Predicted: {k}"));
                    if !hp.bundle_id.is_empty() && !p.bundle_id.is_empty() && hp.bundle_id != p.bundle_id {
                        ui.label(
                            RichText::new("Points are from another capture")
                                .size(theme::SMALL)
                                .color(theme::WARN),
                        );
                    }
                }
                None => {
                    ui.label(
                        RichText::new("No horizon points received").size(theme::SMALL).color(theme::DIM),
                    );
                }
            }
            ui.label(
                RichText::new(format!("{} x {} px", p.width_px, p.height_px))
                    .size(theme::SMALL)
                    .color(theme::DIM),
            );
            ui.label(
                RichText::new(format!("exposure {:.3} s", p.exposure_s)).size(theme::SMALL).color(theme::DIM),
            );
            ui.label(RichText::new(&p.bundle_id).size(theme::SMALL).color(theme::DIM));
        });
    });
}

fn legend(ui: &mut Ui, c: Color32, text: &str) {
    ui.horizontal(|ui| {
        let (r, _) = ui.allocate_exact_size(vec2(20.0, 20.0), egui::Sense::hover());
        ui.painter().circle_filled(r.center(), 7.0, c);
        ui.label(text);
    });
}

/// Full-image pixel (u, v) (pixel centres at integers) to a point in `rect`.
pub fn to_screen(rect: Rect, p: &Picture, u: f64, v: f64) -> Pos2 {
    let sx = rect.width() as f64 / p.width_px.max(1) as f64;
    let sy = rect.height() as f64 / p.height_px.max(1) as f64;
    pos2(rect.left() + ((u + 0.5) * sx) as f32, rect.top() + ((v + 0.5) * sy) as f32)
}

fn overlay(painter: &egui::Painter, rect: Rect, p: &Picture, hp: &crate::proto::HorizonPoints) {
    let painter = painter.with_clip_rect(rect.expand(4.0));
    // Observed: dots (thinned to MAX_DRAWN).
    let n = hp.observed_uv_px.len() / 2;
    let step = n.div_ceil(MAX_DRAWN).max(1);
    for c in hp.observed_uv_px.chunks_exact(2).step_by(step) {
        if c[0].is_finite() && c[1].is_finite() {
            painter.circle_filled(to_screen(rect, p, c[0], c[1]), 2.5, theme::ACCENT);
        }
    }
    // Predicted: a line on top, broken where there is no prediction (NaN).
    let mut run: Vec<Pos2> = Vec::new();
    let flush = |run: &mut Vec<Pos2>| {
        if run.len() >= 2 {
            painter.add(egui::Shape::line(std::mem::take(run), Stroke::new(2.0, theme::PREDICTED)));
        }
        run.clear();
    };
    for c in hp.predicted_uv_px.chunks_exact(2) {
        if c[0].is_finite() && c[1].is_finite() {
            run.push(to_screen(rect, p, c[0], c[1]));
        } else {
            flush(&mut run);
        }
    }
    flush(&mut run);
}
