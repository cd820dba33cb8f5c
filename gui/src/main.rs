//! `horizon-gui`: the on-device GUI. See `horizon-gui --help` and gui/README.md.

use std::path::PathBuf;
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use horizon_gui::app::{AppOptions, HorizonApp};
use horizon_gui::clock::SystemClock;
use horizon_gui::keys::valid_device_id;
use horizon_gui::link::{self, LinkConfig, Mode};
use horizon_gui::ui::Screen;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    Client,
    Peer,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ScreenArg {
    Capture,
    Guide,
    Fix,
    Horizon,
    Health,
    Calibrate,
}

/// When `--screenshot` takes its picture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ShotWhen {
    /// `--screenshot-after` seconds after start.
    Time,
    /// When a capture is running (any state from STAR_EXPOSURE to SOLVE).
    Capturing,
    /// When the device asks to slew (the Guide screen).
    Slew,
    /// When a fix has arrived (the Fix screen).
    Fix,
}

#[derive(Parser, Debug)]
#[command(
    name = "horizon-gui",
    version,
    about = "Horizon Nav's on-device GUI: press to locate, follow the capture, read the fix.",
    long_about = "Horizon Nav's on-device GUI for the 800 x 480 touch display.\n\n\
It connects over Zenoh to the device service (`horizon-nav device`, or `horizon-nav demo`), \
follows one device (the first one that publishes its state, or --device), asks its cache for \
the latest state, fix, track, health and config, and shows: the LOCATE button and the \
capture's progress, slew guidance, the last fix with its error ellipse, the horizon image \
with the extracted and predicted horizon, and health. LOCATE publishes a Locate command on \
horizon_nav/<device>/cmd/locate; Cancel publishes Cancel on cmd/cancel. With nothing to \
connect to it shows \"Waiting for device\" and keeps retrying.",
    after_help = "Keys: Space or Enter = LOCATE, Esc = Cancel, 1-5 or F1-F5 = the screens \
(Capture, Guide, Fix, Horizon, Health), F11 = full screen, Ctrl+Q = quit.\n\n\
Examples:\n  \
horizon-gui                                   # window 800x480, tcp/127.0.0.1:7447, first device\n  \
horizon-gui --kiosk                           # on the device: full screen, no cursor\n  \
horizon-gui --connect tcp/192.168.7.2:7447 --device hn-0001\n  \
horizon-gui --screenshot shot.png --screenshot-when fix --screenshot-timeout 90"
)]
struct Args {
    /// Zenoh endpoint of the device (or a router).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    connect: String,
    /// Zenoh mode: client (connect to the device's session) or peer.
    #[arg(long, value_enum, default_value = "client")]
    mode: ModeArg,
    /// The device id to follow (default: the first device seen on horizon_nav/*/state).
    #[arg(long, value_name = "ID")]
    device: Option<String>,
    /// This GUI's id in command headers and request ids (a device-id-like name).
    #[arg(long, value_name = "ID", default_value = "gui")]
    gui_id: String,
    /// Full screen without decorations or a mouse cursor (the appliance's display).
    #[arg(long, alias = "fullscreen")]
    kiosk: bool,
    /// Window size when not in kiosk mode.
    #[arg(long, value_name = "WxH", default_value = "800x480", value_parser = parse_size)]
    windowed: (f32, f32),
    /// UI zoom (1.0 = one point per pixel, right for 800 x 480).
    #[arg(long, default_value_t = 1.0)]
    zoom: f32,
    /// The screen to start on.
    #[arg(long, value_enum, default_value = "capture")]
    screen: ScreenArg,
    /// Do not switch screens as the capture goes on.
    #[arg(long)]
    no_follow: bool,
    /// Press LOCATE by itself this many seconds after the device is first online (demos and
    /// README screenshots).
    #[arg(long, value_name = "SECONDS")]
    press_locate_after: Option<f64>,
    /// Save one screenshot (PNG) and exit; see --screenshot-when.
    #[arg(long, value_name = "PATH")]
    screenshot: Option<PathBuf>,
    /// What to wait for before the screenshot.
    #[arg(long, value_enum, default_value = "time")]
    screenshot_when: ShotWhen,
    /// Seconds after start (for `time`), or after the event (others), before the screenshot.
    #[arg(long, default_value_t = 3.0)]
    screenshot_after: f64,
    /// Give up waiting for the event after this many seconds (exit status 2).
    #[arg(long, default_value_t = 120.0)]
    screenshot_timeout: f64,
}

fn parse_size(s: &str) -> Result<(f32, f32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or("use WIDTHxHEIGHT, e.g. 800x480")?;
    let w: f32 = w.trim().parse().map_err(|_| "width is not a number")?;
    let h: f32 = h.trim().parse().map_err(|_| "height is not a number")?;
    if w < 200.0 || h < 200.0 {
        return Err("the window must be at least 200x200".into());
    }
    Ok((w, h))
}

struct Shot {
    path: PathBuf,
    when: ShotWhen,
    after: Duration,
    timeout: Duration,
    started: Instant,
    met: Option<Instant>,
    asked: bool,
    rx: mpsc::Receiver<Arc<egui::ColorImage>>,
    tx: mpsc::Sender<Arc<egui::ColorImage>>,
}

struct Shell {
    app: HorizonApp,
    /// (delay, when the device was first online, pressed).
    auto_press: Option<(Duration, Option<Instant>, bool)>,
    fullscreen: bool,
    shot: Option<Shot>,
    cursor_hidden: bool,
    kiosk: bool,
}

impl eframe::App for Shell {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.app.show(ui);
        let ctx = ui.ctx().clone();
        if let Some((delay, online, pressed)) = &mut self.auto_press {
            let now = self.app.now_ns();
            if online.is_none() && horizon_gui::ui::locate::can_locate(&self.app.model, now) {
                *online = Some(Instant::now());
            }
            if !*pressed && online.is_some_and(|t| t.elapsed() >= *delay) {
                self.app.act(horizon_gui::ui::Action::Locate);
                *pressed = true;
            }
        }
        ctx.request_repaint_after(Duration::from_millis(250));
        if self.kiosk && !self.cursor_hidden {
            ctx.send_viewport_cmd(egui::ViewportCommand::CursorVisible(false));
            self.cursor_hidden = true;
        }
        if std::mem::take(&mut self.app.toggle_fullscreen) {
            self.fullscreen = !self.fullscreen;
            ctx.send_viewport_cmd(egui::ViewportCommand::Fullscreen(self.fullscreen));
        }
        if self.app.quit {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
        if let Some(shot) = &mut self.shot {
            screenshot(&ctx, &self.app, shot);
        }
    }
}

fn screenshot(ctx: &egui::Context, app: &HorizonApp, shot: &mut Shot) {
    if let Ok(img) = shot.rx.try_recv() {
        match save_png(&shot.path, &img) {
            Ok(()) => {
                eprintln!("horizon-gui: saved {} ({} x {})", shot.path.display(), img.size[0], img.size[1])
            }
            Err(e) => {
                eprintln!("horizon-gui: cannot write {}: {e}", shot.path.display());
                std::process::exit(1);
            }
        }
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        return;
    }
    if shot.asked {
        ctx.request_repaint();
        return;
    }
    let met = match shot.when {
        ShotWhen::Time => true,
        ShotWhen::Capturing => app.model.capturing(),
        ShotWhen::Slew => app.model.capture_state() == horizon_gui::proto::CaptureState::Slew,
        ShotWhen::Fix => app.model.fix.is_some() && app.screen == Screen::Fix,
    };
    let base = match shot.when {
        ShotWhen::Time => Some(shot.started),
        _ => {
            if met && shot.met.is_none() {
                shot.met = Some(Instant::now());
            }
            shot.met
        }
    };
    if base.is_some_and(|t| t.elapsed() >= shot.after) {
        let tx = shot.tx.clone();
        let c = ctx.clone();
        ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(egui::ScreenshotCallback::new(move |img| {
            let _ = tx.send(img);
            c.request_repaint();
        })));
        shot.asked = true;
    } else if shot.started.elapsed() >= shot.timeout {
        eprintln!("horizon-gui: gave up waiting for {:?} after {:?}", shot.when, shot.timeout);
        std::process::exit(2);
    }
}

fn save_png(path: &std::path::Path, img: &egui::ColorImage) -> Result<(), String> {
    let f = std::fs::File::create(path).map_err(|e| e.to_string())?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), img.size[0] as u32, img.size[1] as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    let data: Vec<u8> = img
        .pixels
        .iter()
        .flat_map(|p| {
            let [r, g, b, _] = p.to_srgba_unmultiplied();
            [r, g, b]
        })
        .collect();
    w.write_image_data(&data).map_err(|e| e.to_string())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    for (what, id) in [("--device", args.device.as_deref()), ("--gui-id", Some(args.gui_id.as_str()))] {
        if let Some(id) = id {
            if !valid_device_id(id) {
                eprintln!(
                    "horizon-gui: {what} {id:?} is not a device id: use 1-64 characters of a-z, 0-9, '-' and '_', starting with a letter or digit"
                );
                return std::process::ExitCode::from(2);
            }
        }
    }
    let screen = match args.screen {
        ScreenArg::Capture => Screen::Capture,
        ScreenArg::Guide => Screen::Guide,
        ScreenArg::Fix => Screen::Fix,
        ScreenArg::Horizon => Screen::Horizon,
        ScreenArg::Health => Screen::Health,
        ScreenArg::Calibrate => Screen::Calibrate,
    };
    let mut viewport = egui::ViewportBuilder::default().with_title("Horizon Nav").with_app_id("horizon-gui");
    viewport = if args.kiosk {
        viewport.with_fullscreen(true).with_decorations(false)
    } else {
        viewport.with_inner_size([args.windowed.0, args.windowed.1]).with_resizable(true)
    };
    let options = eframe::NativeOptions { viewport, ..Default::default() };
    let config = LinkConfig {
        endpoint: args.connect.clone(),
        mode: match args.mode {
            ModeArg::Client => Mode::Client,
            ModeArg::Peer => Mode::Peer,
        },
        device: args.device.clone(),
        gui_id: args.gui_id.clone(),
    };
    let result = eframe::run_native(
        "horizon-gui",
        options,
        Box::new(move |cc| {
            horizon_gui::theme::apply(&cc.egui_ctx);
            cc.egui_ctx.set_zoom_factor(args.zoom);
            let ctx = cc.egui_ctx.clone();
            let handle = link::spawn(config, Arc::new(move || ctx.request_repaint()));
            let app_options = AppOptions {
                device: args.device.clone(),
                gui_id: args.gui_id.clone(),
                follow_capture: !args.no_follow,
                screen,
            };
            let app = HorizonApp::new(handle, Arc::new(SystemClock), app_options);
            let shot = args.screenshot.clone().map(|path| {
                let (tx, rx) = mpsc::channel();
                Shot {
                    path,
                    when: args.screenshot_when,
                    after: Duration::from_secs_f64(args.screenshot_after.max(0.0)),
                    timeout: Duration::from_secs_f64(args.screenshot_timeout.max(1.0)),
                    started: Instant::now(),
                    met: None,
                    asked: false,
                    rx,
                    tx,
                }
            });
            let auto_press =
                args.press_locate_after.map(|s| (Duration::from_secs_f64(s.max(0.0)), None, false));
            Ok(Box::new(Shell {
                app,
                auto_press,
                fullscreen: args.kiosk,
                shot,
                cursor_hidden: false,
                kiosk: args.kiosk,
            }))
        }),
    );
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "horizon-gui: cannot open the display: {e}\n(on the device: is the compositor running and WAYLAND_DISPLAY or DISPLAY set?)"
            );
            std::process::ExitCode::from(1)
        }
    }
}
