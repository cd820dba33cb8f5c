//! The real link against a Python publisher over Zenoh on loopback (a random free port on
//! 127.0.0.1): discovery, the catch-up `get`, live State, malformed and unknown payloads
//! counted, a Locate and a Cancel that pass the device's own validation
//! (`horizon_nav.msgs.encoding.decode`), and a reconnect after the publisher restarts.
//!
//! Needs `uv` and the project's Python environment (`uv sync`); skipped, saying so, when `uv`
//! is not installed.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use horizon_gui::clock::system_now_ns;
use horizon_gui::link::{self, Command as Cmd, LinkConfig, LinkHandle, Mode};
use horizon_gui::model::{LinkState, Model};
use horizon_gui::proto::CaptureState;

const DEVICE: &str = "loop-1";

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn uv() -> Option<PathBuf> {
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_default();
    ["uv".into(), home.join(".local/bin/uv")]
        .into_iter()
        .find(|p: &PathBuf| Command::new(p).arg("--version").output().is_ok_and(|o| o.status.success()))
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().unwrap().port()
}

struct Publisher {
    child: Child,
    lines: Receiver<String>,
}

impl Publisher {
    fn start(uv: &PathBuf, endpoint: &str, lat: f64) -> Publisher {
        let mut child = Command::new(uv)
            .args([
                "run",
                "--frozen",
                "python",
                "gui/tests/publisher.py",
                "--listen",
                endpoint,
                "--device",
                DEVICE,
            ])
            .args(["--lat", &lat.to_string()])
            .current_dir(repo_root())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start the Python publisher");
        let out = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                eprintln!("publisher: {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let p = Publisher { child, lines };
        p.expect_line(|l| l == "READY", Duration::from_secs(120), "READY");
        p
    }

    fn expect_line(&self, ok: impl Fn(&str) -> bool, within: Duration, what: &str) -> String {
        let until = Instant::now() + within;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) if ok(&l) => return l,
                Ok(_) => {}
                Err(_) => break,
            }
        }
        panic!("the publisher did not print {what} within {within:?}");
    }

    /// Close its stdin (it exits by itself) and wait; kill it only if it hangs.
    fn stop(mut self) {
        drop(self.child.stdin.take());
        let until = Instant::now() + Duration::from_secs(15);
        while Instant::now() < until {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Pump link events into the model until `done` holds (or fail after `within`).
fn until(link: &LinkHandle, model: &mut Model, within: Duration, what: &str, done: impl Fn(&Model) -> bool) {
    let t = Instant::now();
    while !done(model) {
        assert!(
            t.elapsed() < within,
            "{what}: not reached within {within:?}; model: link {:?}, device {:?}, state {:?}, counters {:?}, last drop {:?}",
            model.link,
            model.device,
            model.capture_state(),
            model.counters,
            model.last_drop
        );
        if let Some(e) = link.recv_timeout(Duration::from_millis(100)) {
            model.apply(e, system_now_ns());
        }
    }
}

#[test]
fn python_publisher_drives_the_gui_over_zenoh() {
    let Some(uv) = uv() else {
        eprintln!(
            "SKIPPED python_publisher_drives_the_gui_over_zenoh: `uv` is not installed (make setup installs it)"
        );
        return;
    };
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let publisher = Publisher::start(&uv, &endpoint, 25.5);

    let link = link::spawn(
        LinkConfig {
            endpoint: endpoint.clone(),
            mode: Mode::Client,
            device: None,
            gui_id: "gui-test".into(),
        },
        Arc::new(|| {}),
    );
    let mut model = Model::new(None);
    let minute = Duration::from_secs(60);

    // Discovery from State, the Fix and Health from the catch-up get (published only before
    // we connected), and the bad payloads counted.
    until(&link, &mut model, minute, "discover and catch up", |m| {
        m.device.as_deref() == Some(DEVICE)
            && m.fix.as_ref().is_some_and(|f| f.msg.lat_deg == Some(25.5))
            && m.health.is_some()
            && m.capture_state() == CaptureState::Idle
            && m.counters.malformed >= 1
            && m.counters.unknown_stream >= 1
            && m.horizon_image.is_some()
    });
    // The device's JPEG thumbnail (OpenCV) decodes here at its stated size.
    let pic = model.horizon_image.as_ref().unwrap();
    let thumb = pic.thumbnail.as_ref().unwrap_or_else(|| panic!("thumbnail: {}", pic.problem));
    assert_eq!((thumb.width, thumb.height, pic.width_px, pic.height_px), (200, 120, 800, 480));
    assert!(
        thumb.pixels[0] < 64 && thumb.pixels[thumb.pixels.len() - 1] > 192,
        "dark sky over bright ground"
    );
    assert!(matches!(model.link, LinkState::Connected { .. }));

    // Locate: validated by the Python side, echoed in State.
    assert!(link.send(Cmd::Locate {
        device: DEVICE.into(),
        request_id: "gui-test-1".into(),
        azimuth_hint_deg: Some(90.0)
    }));
    let line = publisher.expect_line(|l| l.starts_with("LOCATE-"), minute, "LOCATE-OK");
    assert_eq!(line, "LOCATE-OK gui-test-1 gui-test");
    until(&link, &mut model, minute, "the Locate's echo", |m| {
        m.capture_state() == CaptureState::StarExposure
            && m.state.as_ref().is_some_and(|s| s.msg.request_id == "gui-test-1")
    });
    assert!(link.send(Cmd::Cancel { device: DEVICE.into(), request_id: String::new() }));
    let line = publisher.expect_line(|l| l.starts_with("CANCEL-"), minute, "CANCEL-OK");
    assert_eq!(line, "CANCEL-OK - gui-test");
    until(&link, &mut model, minute, "back to idle", |m| m.capture_state() == CaptureState::Idle);
    assert_eq!(model.counters.send_errors, 0);

    // The device goes away: the link says so; a new one on the same endpoint is picked up
    // again, with a fresh catch-up (its Fix has another latitude).
    publisher.stop();
    until(&link, &mut model, minute, "notice the loss", |m| !m.connected());
    let publisher = Publisher::start(&uv, &endpoint, 10.0);
    until(&link, &mut model, minute, "reconnect and catch up", |m| {
        m.connected() && m.fix.as_ref().is_some_and(|f| f.msg.lat_deg == Some(10.0))
    });
    publisher.stop();
    drop(link);
}
