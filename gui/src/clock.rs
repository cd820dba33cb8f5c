//! Wall-clock time, injected: the model and the screens are given the time, tests set it.

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};

/// UTC nanoseconds since the Unix epoch.
pub trait Clock: Send + Sync {
    fn now_ns(&self) -> i64;
}

/// The system clock.
#[derive(Clone, Copy, Debug, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now_ns(&self) -> i64 {
        system_now_ns()
    }
}

/// The system clock's UTC nanoseconds (0 if it is before 1970).
pub fn system_now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

/// A clock that only moves when told (tests); clones share the time.
#[derive(Clone, Debug, Default)]
pub struct ManualClock(Arc<AtomicI64>);

impl ManualClock {
    pub fn new(t_ns: i64) -> Self {
        Self(Arc::new(AtomicI64::new(t_ns)))
    }
    pub fn set_ns(&self, t_ns: i64) {
        self.0.store(t_ns, Ordering::SeqCst);
    }
    pub fn advance_s(&self, s: f64) {
        self.0.fetch_add((s * 1e9) as i64, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}
