//! The Zenoh link, on its own thread.
//!
//! It opens a session (client or peer, one connect endpoint, multicast scouting off),
//! subscribes to the device's streams, asks the device's queryable for its latest State, Fix,
//! Track, Health and Config (`get`, on every connect and reconnect), and puts the GUI's
//! commands. Samples go to the GUI undecoded through a bounded channel (the model decodes and
//! counts), each followed by a wake-up so the screen repaints. When the session cannot open,
//! or loses every Zenoh node it reached, the link says so and retries with a backoff (0.25 s
//! doubling to 4 s). Nothing here panics on what the network sends.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::Wait;

use crate::clock::system_now_ns;
use crate::commands::{self, Outgoing};
use crate::model::{Event, Sample};

/// Zenoh session mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// Connect to the device (or a router) as a client: the default.
    #[default]
    Client,
    /// A peer that connects to the endpoint (and reconnects by itself).
    Peer,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Client => "client",
            Mode::Peer => "peer",
        }
    }
}

/// What the link connects to.
#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// A Zenoh endpoint (`tcp/127.0.0.1:7447`).
    pub endpoint: String,
    pub mode: Mode,
    /// The device to follow; `None` subscribes to every device (the model picks one).
    pub device: Option<String>,
    /// The GUI's own id, in its commands' headers (a valid device id).
    pub gui_id: String,
}

/// A request from the GUI to the link.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    Locate {
        device: String,
        request_id: String,
        azimuth_hint_deg: Option<f64>,
    },
    Cancel {
        device: String,
        request_id: String,
    },
    /// A sky calibration of the IMU (`images` 0: the device's default).
    Calibrate {
        device: String,
        request_id: String,
        images: u32,
    },
    /// End the thread.
    Stop,
}

/// The GUI's end of a link: commands out, events in.
pub struct LinkHandle {
    commands: Sender<Command>,
    events: Receiver<Event>,
    thread: Option<JoinHandle<()>>,
}

/// The other end of a `LinkHandle::pair` (tests play the link with it).
pub struct LinkEnds {
    pub events: SyncSender<Event>,
    pub commands: Receiver<Command>,
}

/// Events buffered between the link and the GUI; past this, samples are dropped (and counted).
pub const EVENT_QUEUE: usize = 4096;

impl LinkHandle {
    /// A handle with no thread behind it, and its other end.
    pub fn pair() -> (LinkHandle, LinkEnds) {
        let (ctx, crx) = mpsc::channel();
        let (etx, erx) = mpsc::sync_channel(EVENT_QUEUE);
        (LinkHandle { commands: ctx, events: erx, thread: None }, LinkEnds { events: etx, commands: crx })
    }

    /// Queue a command; false when the link is gone.
    pub fn send(&self, c: Command) -> bool {
        self.commands.send(c).is_ok()
    }

    /// The events waiting, at most `max`.
    pub fn drain(&self, max: usize) -> Vec<Event> {
        self.events.try_iter().take(max).collect()
    }

    /// Wait up to `timeout` for one event.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Event> {
        self.events.recv_timeout(timeout).ok()
    }
}

impl Drop for LinkHandle {
    fn drop(&mut self) {
        let _ = self.commands.send(Command::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Start the link thread. `wake` is called after every event (the GUI repaints).
pub fn spawn(config: LinkConfig, wake: Arc<dyn Fn() + Send + Sync>) -> LinkHandle {
    let (mut handle, ends) = LinkHandle::pair();
    let thread = std::thread::Builder::new()
        .name("zenoh-link".into())
        .spawn(move || run(config, ends.events, ends.commands, wake))
        .ok();
    handle.thread = thread;
    handle
}

struct Out {
    tx: SyncSender<Event>,
    wake: Arc<dyn Fn() + Send + Sync>,
    dropped: Arc<AtomicU64>,
}

impl Out {
    /// Link events must arrive: block (briefly) rather than drop.
    fn status(&self, e: Event) {
        let _ = self.tx.send(e);
        (self.wake)();
    }
}

fn push_sample(tx: &SyncSender<Event>, dropped: &AtomicU64, wake: &(dyn Fn() + Send + Sync), s: Sample) {
    match tx.try_send(Event::Sample(s)) {
        Ok(()) => wake(),
        Err(TrySendError::Full(_)) => {
            dropped.fetch_add(1, Ordering::Relaxed);
        }
        Err(TrySendError::Disconnected(_)) => {}
    }
}

fn zenoh_config(c: &LinkConfig) -> Result<zenoh::Config, String> {
    let mut z = zenoh::Config::default();
    let json = |s: &str| format!("{s:?}");
    let set = |z: &mut zenoh::Config, k: &str, v: &str| {
        z.insert_json5(k, v).map_err(|e| format!("zenoh config {k}: {e}"))
    };
    set(&mut z, "mode", &json(c.mode.as_str()))?;
    set(&mut z, "connect/endpoints", &format!("[{}]", json(&c.endpoint)))?;
    set(&mut z, "scouting/multicast/enabled", "false")?;
    set(&mut z, "listen/endpoints", "[]")?;
    Ok(z)
}

/// The key expression to subscribe to and ask.
pub fn selector(device: Option<&str>) -> String {
    match device {
        Some(d) => format!("horizon_nav/{d}/**"),
        None => "horizon_nav/*/**".to_owned(),
    }
}

const BACKOFF_START: Duration = Duration::from_millis(250);
const BACKOFF_MAX: Duration = Duration::from_secs(4);
/// A session that reaches no node for this long is closed and opened again.
const REOPEN_AFTER: Duration = Duration::from_secs(5);
const POLL: Duration = Duration::from_millis(200);

fn run(
    config: LinkConfig,
    tx: SyncSender<Event>,
    commands: Receiver<Command>,
    wake: Arc<dyn Fn() + Send + Sync>,
) {
    let out = Out { tx, wake, dropped: Arc::new(AtomicU64::new(0)) };
    let mut seq: u64 = 0;
    let mut attempt: u32 = 0;
    let mut backoff = BACKOFF_START;
    let mut last_error: Option<String> = None;
    loop {
        attempt = attempt.saturating_add(1);
        out.status(Event::Connecting {
            endpoint: config.endpoint.clone(),
            attempt,
            last_error: last_error.clone(),
        });
        let opened = zenoh_config(&config).and_then(|z| zenoh::open(z).wait().map_err(|e| e.to_string()));
        match opened {
            Err(e) => {
                out.status(Event::Disconnected { reason: format!("cannot reach {}: {e}", config.endpoint) });
                last_error = Some(e);
            }
            Ok(session) => {
                let stop = connected(&config, &session, &out, &commands, &mut seq, &mut backoff);
                let _ = session.close().wait();
                if stop {
                    return;
                }
                last_error = Some("lost the connection".to_owned());
            }
        }
        // Wait out the backoff, still answering commands (with a failure) and Stop.
        let until = Instant::now() + backoff;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match commands.recv_timeout(left) {
                Ok(Command::Stop) | Err(RecvTimeoutError::Disconnected) => return,
                Ok(c) => {
                    out.status(Event::Sent { what: what(&c), ok: false, detail: "not connected".into() })
                }
                Err(RecvTimeoutError::Timeout) => break,
            }
        }
        backoff = (backoff * 2).min(BACKOFF_MAX);
    }
}

fn what(c: &Command) -> String {
    match c {
        Command::Locate { request_id, .. } => format!("Locate {request_id}"),
        Command::Cancel { .. } => "Cancel".to_owned(),
        Command::Calibrate { request_id, .. } => format!("Calibrate {request_id}"),
        Command::Stop => "Stop".to_owned(),
    }
}

fn nodes(session: &zenoh::Session) -> usize {
    session.info().routers_zid().wait().count() + session.info().peers_zid().wait().count()
}

/// Serve one open session until it stays unreachable (false) or Stop (true).
fn connected(
    config: &LinkConfig,
    session: &zenoh::Session,
    out: &Out,
    commands: &Receiver<Command>,
    seq: &mut u64,
    backoff: &mut Duration,
) -> bool {
    let sel = selector(config.device.as_deref());
    let cb = {
        let (tx, dropped, wake) = (out.tx.clone(), out.dropped.clone(), out.wake.clone());
        move |sample: zenoh::sample::Sample| {
            let s = Sample::new(
                sample.key_expr().as_str(),
                sample.encoding().to_string(),
                sample.payload().to_bytes().into_owned(),
            );
            push_sample(&tx, &dropped, wake.as_ref(), s);
        }
    };
    let _sub = match session.declare_subscriber(sel.as_str()).callback(cb).wait() {
        Ok(s) => s,
        Err(e) => {
            out.status(Event::Disconnected { reason: format!("cannot subscribe to {sel}: {e}") });
            return false;
        }
    };
    let mut up = false;
    let mut down_since = Instant::now();
    loop {
        let n = nodes(session);
        if n > 0 && !up {
            up = true;
            *backoff = BACKOFF_START;
            out.status(Event::Connected { endpoint: config.endpoint.clone() });
            catch_up(session, &sel, out);
        } else if n == 0 && up {
            up = false;
            down_since = Instant::now();
            out.status(Event::Disconnected { reason: format!("lost {}", config.endpoint) });
        } else if n == 0 && down_since.elapsed() > REOPEN_AFTER {
            if !up {
                out.status(Event::Disconnected { reason: format!("nothing answers at {}", config.endpoint) });
            }
            return false;
        }
        let lost = out.dropped.swap(0, Ordering::Relaxed);
        if lost > 0 {
            out.status(Event::Dropped { count: lost });
        }
        match commands.recv_timeout(POLL) {
            Ok(Command::Stop) | Err(RecvTimeoutError::Disconnected) => return true,
            Ok(c) => {
                let t_ns = system_now_ns();
                let built = match &c {
                    Command::Locate { device, request_id, azimuth_hint_deg } => {
                        commands::locate(device, &config.gui_id, *seq, t_ns, request_id, *azimuth_hint_deg)
                    }
                    Command::Cancel { device, request_id } => {
                        commands::cancel(device, &config.gui_id, *seq, t_ns, request_id)
                    }
                    Command::Calibrate { device, request_id, images } => {
                        commands::calibrate(device, &config.gui_id, *seq, t_ns, request_id, *images)
                    }
                    Command::Stop => continue,
                };
                let result = built.map_err(|e| e.to_string()).and_then(|o| put(session, o));
                *seq += 1;
                match result {
                    Ok(key) => out.status(Event::Sent { what: what(&c), ok: true, detail: key }),
                    Err(e) => out.status(Event::Sent { what: what(&c), ok: false, detail: e }),
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
    }
}

fn put(session: &zenoh::Session, o: Outgoing) -> Result<String, String> {
    session
        .put(o.key.as_str(), o.payload)
        .encoding(zenoh::bytes::Encoding::from(o.encoding.as_str()))
        .wait()
        .map(|()| o.key)
        .map_err(|e| e.to_string())
}

/// Ask the device's queryable for its latest messages (late-joiner catch-up).
fn catch_up(session: &zenoh::Session, sel: &str, out: &Out) {
    let (tx, dropped, wake) = (out.tx.clone(), out.dropped.clone(), out.wake.clone());
    let got = session
        .get(sel)
        .timeout(Duration::from_secs(3))
        .callback(move |reply: zenoh::query::Reply| {
            if let Ok(sample) = reply.result() {
                let s = Sample::new(
                    sample.key_expr().as_str(),
                    sample.encoding().to_string(),
                    sample.payload().to_bytes().into_owned(),
                );
                push_sample(&tx, &dropped, wake.as_ref(), s);
            }
        })
        .wait();
    // A failed get is not fatal: the live streams fill the screens within seconds anyway.
    drop(got);
}
