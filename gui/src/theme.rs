//! The look: white and yellow on black for reading in glare, large type, touch targets of at
//! least 64 px (the 800 x 480 display is about 7 inches: 64 px is about 9.5 mm).

use egui::{Color32, CornerRadius, FontFamily, FontId, Stroke, TextStyle, Visuals};

pub const BG: Color32 = Color32::BLACK;
pub const FG: Color32 = Color32::WHITE;
/// The accent: the primary button, the selected tab, the target.
pub const ACCENT: Color32 = Color32::from_rgb(255, 214, 0);
pub const OK: Color32 = Color32::from_rgb(0, 230, 118);
pub const WARN: Color32 = Color32::from_rgb(255, 160, 0);
pub const BAD: Color32 = Color32::from_rgb(255, 72, 72);
/// Secondary text: still 12:1 against black.
pub const DIM: Color32 = Color32::from_rgb(200, 200, 200);
/// Panels and inactive buttons.
pub const PANEL: Color32 = Color32::from_rgb(28, 28, 28);
pub const EDGE: Color32 = Color32::from_rgb(110, 110, 110);
pub const SKY: Color32 = Color32::from_rgb(16, 56, 120);
pub const GROUND: Color32 = Color32::from_rgb(110, 66, 20);
pub const PREDICTED: Color32 = Color32::from_rgb(0, 230, 255);

/// Minimum touch target side, points.
pub const TOUCH: f32 = 64.0;

pub const SMALL: f32 = 18.0;
pub const BODY: f32 = 24.0;
pub const BUTTON: f32 = 28.0;
pub const HEADING: f32 = 36.0;
pub const HUGE: f32 = 52.0;

pub fn font(size: f32) -> FontId {
    FontId::new(size, FontFamily::Proportional)
}

pub fn mono(size: f32) -> FontId {
    FontId::new(size, FontFamily::Monospace)
}

/// Install the theme on a context (both light and dark styles, so the OS theme cannot
/// change it).
pub fn apply(ctx: &egui::Context) {
    ctx.set_theme(egui::Theme::Dark);
    ctx.all_styles_mut(|style| {
        style.text_styles = [
            (TextStyle::Small, font(SMALL)),
            (TextStyle::Body, font(BODY)),
            (TextStyle::Monospace, mono(BODY)),
            (TextStyle::Button, font(BUTTON)),
            (TextStyle::Heading, font(HEADING)),
        ]
        .into();
        let s = &mut style.spacing;
        s.interact_size = egui::vec2(TOUCH, TOUCH);
        s.button_padding = egui::vec2(16.0, 10.0);
        s.item_spacing = egui::vec2(12.0, 8.0);
        s.scroll.bar_width = 16.0;
        style.animation_time = 0.0;
        style.visuals = visuals();
    });
}

fn visuals() -> Visuals {
    let mut v = Visuals::dark();
    v.override_text_color = Some(FG);
    v.panel_fill = BG;
    v.window_fill = BG;
    v.extreme_bg_color = BG;
    v.faint_bg_color = PANEL;
    v.window_stroke = Stroke::new(2.0, EDGE);
    v.selection.bg_fill = ACCENT;
    v.selection.stroke = Stroke::new(2.0, BG);
    let r = CornerRadius::same(8);
    for (w, fill, edge) in [
        (&mut v.widgets.noninteractive, BG, EDGE),
        (&mut v.widgets.inactive, PANEL, EDGE),
        (&mut v.widgets.hovered, PANEL, FG),
        (&mut v.widgets.active, Color32::from_gray(60), ACCENT),
        (&mut v.widgets.open, PANEL, FG),
    ] {
        w.bg_fill = fill;
        w.weak_bg_fill = fill;
        w.bg_stroke = Stroke::new(2.0, edge);
        w.fg_stroke = Stroke::new(2.0, FG);
        w.corner_radius = r;
        w.expansion = 0.0;
    }
    v.widgets.noninteractive.bg_stroke = Stroke::new(1.0, EDGE);
    v
}
