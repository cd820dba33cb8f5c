//! The app: drains the link's events into the model, follows the capture from screen to
//! screen, draws the status bar, the current screen and the tab bar, and turns presses into
//! commands. `HorizonApp::show` draws into any `Ui` (eframe's, or a test harness's).

use std::sync::Arc;

use egui::{RichText, Ui};

use crate::clock::Clock;
use crate::link::{Command, LinkHandle};
use crate::model::Model;
use crate::proto::CaptureState;
use crate::theme;
use crate::ui::{self, Action, Screen};

/// At most this many events are taken per frame (the rest wait for the next one).
pub const EVENTS_PER_FRAME: usize = 2000;

/// Options that do not come from the device.
#[derive(Clone, Debug)]
pub struct AppOptions {
    /// The device to follow (None: the first one seen).
    pub device: Option<String>,
    /// The GUI's id in command headers and request ids.
    pub gui_id: String,
    /// Switch screens as the capture goes on (Capture, Guide, Fix).
    pub follow_capture: bool,
    /// The screen to start on.
    pub screen: Screen,
}

impl Default for AppOptions {
    fn default() -> Self {
        Self { device: None, gui_id: "gui".into(), follow_capture: true, screen: Screen::Capture }
    }
}

pub struct HorizonApp {
    pub model: Model,
    pub screen: Screen,
    pub options: AppOptions,
    link: LinkHandle,
    clock: Arc<dyn Clock>,
    textures: ui::horizon::Textures,
    requests: u64,
    session_tag: String,
    seen_state: Option<(i32, i64)>,
    seen_fix: Option<(u64, i64)>,
    saw_capture: bool,
    themed: bool,
    /// Whether the user asked to quit (Ctrl+Q): the shell closes the window.
    pub quit: bool,
    /// Whether the user asked to toggle full screen (F11).
    pub toggle_fullscreen: bool,
}

impl HorizonApp {
    pub fn new(link: LinkHandle, clock: Arc<dyn Clock>, options: AppOptions) -> Self {
        let t = clock.now_ns();
        Self {
            model: Model::new(options.device.clone()),
            screen: options.screen,
            // Request ids: "<gui id>-<start time, ms base 36>-<n>", unique per sender.
            session_tag: radix36((t / 1_000_000).max(0) as u64),
            options,
            link,
            clock,
            textures: Default::default(),
            requests: 0,
            seen_state: None,
            seen_fix: None,
            saw_capture: false,
            themed: false,
            quit: false,
            toggle_fullscreen: false,
        }
    }

    pub fn now_ns(&self) -> i64 {
        self.clock.now_ns()
    }

    /// Take the link's events and follow the capture.
    pub fn pump(&mut self) {
        for e in self.link.drain(EVENTS_PER_FRAME) {
            let now = self.clock.now_ns();
            self.model.apply(e, now);
        }
        self.follow();
    }

    fn follow(&mut self) {
        if let Some(s) = &self.model.state {
            let key = (s.msg.state, s.msg.since_t_ns);
            if self.seen_state.map(|k| k.0) != Some(key.0) {
                if self.options.follow_capture && self.seen_state.is_some() {
                    match self.model.capture_state() {
                        CaptureState::Slew => self.screen = Screen::Guide,
                        CaptureState::StarExposure
                        | CaptureState::StarSolve
                        | CaptureState::HorizonExposure
                        | CaptureState::Solve
                        | CaptureState::Failed => self.screen = Screen::Capture,
                        CaptureState::Calibrating => self.screen = Screen::Calibrate,
                        _ => {}
                    }
                }
                self.seen_state = Some(key);
            }
        }
        if self.model.capturing() {
            self.saw_capture = true;
        }
        if let Some(f) = &self.model.fix {
            let key = (f.msg.header.as_ref().map(|h| h.seq).unwrap_or(0), f.msg.t_ns);
            if self.seen_fix != Some(key) {
                // A new fix while we watch is shown; the catch-up one at start is not.
                if self.options.follow_capture && (self.seen_fix.is_some() || self.saw_capture) {
                    self.screen = Screen::Fix;
                }
                self.seen_fix = Some(key);
                self.saw_capture = false;
            }
        }
    }

    /// Carry out an action (a tap, a key).
    pub fn act(&mut self, a: Action) {
        let now = self.clock.now_ns();
        match a {
            Action::Show(s) => self.screen = s,
            Action::Locate => {
                if !ui::locate::can_locate(&self.model, now) {
                    return;
                }
                let Some(device) = self.model.device.clone() else { return };
                let request_id = self.next_request_id();
                if self.link.send(Command::Locate {
                    device,
                    request_id: request_id.clone(),
                    azimuth_hint_deg: None,
                }) {
                    self.model.command_sent(&request_id, now);
                    if self.options.follow_capture {
                        self.screen = Screen::Capture;
                    }
                } else {
                    self.model.send_error = Some("the link thread is gone".into());
                }
            }
            Action::Cancel => {
                let Some(device) = self.model.device.clone() else { return };
                let _ = self.link.send(Command::Cancel { device, request_id: String::new() });
            }
            Action::Calibrate => {
                if !ui::calibrate::can_calibrate(&self.model, now) {
                    return;
                }
                let Some(device) = self.model.device.clone() else { return };
                let request_id = self.next_request_id();
                if self.link.send(Command::Calibrate { device, request_id: request_id.clone(), images: 0 }) {
                    self.model.command_sent(&request_id, now);
                    self.screen = Screen::Calibrate;
                } else {
                    self.model.send_error = Some("the link thread is gone".into());
                }
            }
        }
    }

    /// "<gui id>-<start time, ms base 36>-<n>": unique per sender.
    fn next_request_id(&mut self) -> String {
        self.requests += 1;
        format!("{}-{}-{}", self.options.gui_id, self.session_tag, self.requests)
    }

    fn keys(&mut self, ctx: &egui::Context) -> Vec<Action> {
        use egui::Key;
        let mut out = Vec::new();
        ctx.input(|i| {
            if i.key_pressed(Key::Space) || i.key_pressed(Key::Enter) {
                out.push(Action::Locate);
            }
            if i.key_pressed(Key::Escape) {
                out.push(Action::Cancel);
            }
            for (k, s) in [Key::F1, Key::F2, Key::F3, Key::F4, Key::F5].into_iter().zip(Screen::ALL) {
                if i.key_pressed(k) {
                    out.push(Action::Show(s));
                }
            }
            for (k, s) in [Key::Num1, Key::Num2, Key::Num3, Key::Num4, Key::Num5].into_iter().zip(Screen::ALL)
            {
                if i.key_pressed(k) {
                    out.push(Action::Show(s));
                }
            }
            if i.key_pressed(Key::F11) {
                self.toggle_fullscreen = true;
            }
            if i.modifiers.ctrl && i.key_pressed(Key::Q) {
                self.quit = true;
            }
        });
        out
    }

    /// Draw everything into `ui` (the whole window).
    pub fn show(&mut self, ui: &mut Ui) {
        if !self.themed {
            theme::apply(ui.ctx());
            self.themed = true;
        }
        self.pump();
        let now = self.clock.now_ns();
        let mut actions = self.keys(ui.ctx());
        let bar = egui::Frame::new().fill(theme::PANEL).inner_margin(egui::Margin::symmetric(12, 4));
        egui::Panel::top("status").exact_size(48.0).frame(bar).show(ui, |ui| {
            ui::status::show(ui, &self.model, now);
        });
        egui::Panel::bottom("tabs")
            .exact_size(theme::TOUCH + 12.0)
            .frame(egui::Frame::new().fill(theme::BG).inner_margin(egui::Margin::symmetric(6, 6)))
            .show(ui, |ui| {
                if let Some(a) = self.tabs(ui) {
                    actions.push(a);
                }
            });
        egui::CentralPanel::default()
            .frame(egui::Frame::new().fill(theme::BG).inner_margin(egui::Margin::symmetric(16, 8)))
            .show(ui, |ui| {
                let a = match self.screen {
                    Screen::Capture => {
                        if self.model.capturing() {
                            ui::progress::show(ui, &self.model, now)
                        } else {
                            ui::locate::show(ui, &self.model, now)
                        }
                    }
                    Screen::Guide => {
                        ui::guidance::show(ui, &self.model);
                        None
                    }
                    Screen::Fix => {
                        ui::fix::show(ui, &self.model, now);
                        None
                    }
                    Screen::Horizon => {
                        ui::horizon::show(ui, &self.model, &mut self.textures);
                        None
                    }
                    Screen::Health => ui::health::show(ui, &self.model, now),
                    Screen::Calibrate => ui::calibrate::show(ui, &self.model, now),
                };
                if let Some(a) = a {
                    actions.push(a);
                }
            });
        for a in actions {
            self.act(a);
        }
    }

    fn tabs(&self, ui: &mut Ui) -> Option<Action> {
        let mut out = None;
        let n = Screen::ALL.len() as f32;
        let gap = ui.spacing().item_spacing.x;
        let w = ((ui.available_width() - gap * (n - 1.0)) / n).max(theme::TOUCH);
        ui.horizontal(|ui| {
            for s in Screen::ALL {
                let selected = s == self.screen;
                let (fill, text) =
                    if selected { (theme::ACCENT, theme::BG) } else { (theme::PANEL, theme::FG) };
                let b = egui::Button::new(RichText::new(s.label()).size(theme::BUTTON).color(text))
                    .fill(fill)
                    .selected(selected)
                    .min_size(egui::vec2(w, theme::TOUCH));
                if ui.add(b).clicked() {
                    out = Some(Action::Show(s));
                }
            }
        });
        out
    }
}

impl eframe::App for HorizonApp {
    fn ui(&mut self, ui: &mut Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
        // Ages and countdowns move without messages.
        ui.ctx().request_repaint_after(std::time::Duration::from_millis(250));
    }
}

fn radix36(mut n: u64) -> String {
    const D: &[u8] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(D[(n % 36) as usize]);
        n /= 36;
        if n == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).unwrap_or_default()
}
