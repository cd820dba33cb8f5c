//! The commands the GUI publishes, as the device validates them
//! (`horizon_nav/msgs/validate.py`): a header naming the sender (a valid device id, t_ns from
//! 1970), `Locate.request_id` non-empty, an azimuth hint (if any) in [0, 360),
//! `Calibrate` with a non-empty request id and 6-20 orientations (0: the device's default).

use prost::Message;

use crate::keys::{self, Stream};
use crate::proto;

/// One payload ready to put: key, Zenoh encoding, bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct Outgoing {
    pub key: String,
    pub encoding: String,
    pub payload: Vec<u8>,
}

/// Why a command could not be built.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CommandError {
    BadDeviceId(String),
    BadSenderId(String),
    EmptyRequestId,
    BadHint,
    BadImages(u32),
}

impl std::fmt::Display for CommandError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CommandError::BadDeviceId(d) => write!(f, "invalid device id {d:?}"),
            CommandError::BadSenderId(d) => write!(f, "invalid GUI id {d:?} (use a-z, 0-9, - and _)"),
            CommandError::EmptyRequestId => f.write_str("empty request id"),
            CommandError::BadHint => f.write_str("azimuth hint not in [0, 360)"),
            CommandError::BadImages(n) => {
                write!(f, "{n} orientations: use 6-20, or 0 for the device's default")
            }
        }
    }
}

fn header(sender: &str, seq: u64, t_ns: i64) -> Result<proto::Header, CommandError> {
    if !keys::valid_device_id(sender) {
        return Err(CommandError::BadSenderId(sender.to_owned()));
    }
    Ok(proto::Header { device_id: sender.to_owned(), seq, t_ns: t_ns.max(0) })
}

fn target(device: &str, stream: Stream) -> Result<String, CommandError> {
    if !keys::valid_device_id(device) {
        return Err(CommandError::BadDeviceId(device.to_owned()));
    }
    Ok(keys::key(device, stream))
}

/// `Locate` on `horizon_nav/<device>/cmd/locate`.
pub fn locate(
    device: &str,
    sender: &str,
    seq: u64,
    t_ns: i64,
    request_id: &str,
    azimuth_hint_deg: Option<f64>,
) -> Result<Outgoing, CommandError> {
    if request_id.is_empty() {
        return Err(CommandError::EmptyRequestId);
    }
    if let Some(h) = azimuth_hint_deg {
        if !(h.is_finite() && (0.0..360.0).contains(&h)) {
            return Err(CommandError::BadHint);
        }
    }
    let msg = proto::Locate {
        header: Some(header(sender, seq, t_ns)?),
        request_id: request_id.to_owned(),
        azimuth_hint_deg,
    };
    Ok(Outgoing {
        key: target(device, Stream::CmdLocate)?,
        encoding: Stream::CmdLocate.encoding(),
        payload: msg.encode_to_vec(),
    })
}

/// `Cancel` on `horizon_nav/<device>/cmd/cancel` (`request_id` "" cancels whatever runs).
pub fn cancel(
    device: &str,
    sender: &str,
    seq: u64,
    t_ns: i64,
    request_id: &str,
) -> Result<Outgoing, CommandError> {
    let msg = proto::Cancel { header: Some(header(sender, seq, t_ns)?), request_id: request_id.to_owned() };
    Ok(Outgoing {
        key: target(device, Stream::CmdCancel)?,
        encoding: Stream::CmdCancel.encoding(),
        payload: msg.encode_to_vec(),
    })
}

/// `Calibrate` on `horizon_nav/<device>/cmd/calibrate`: a sky calibration of the IMU with
/// `images` orientations (0: the device's default).
pub fn calibrate(
    device: &str,
    sender: &str,
    seq: u64,
    t_ns: i64,
    request_id: &str,
    images: u32,
) -> Result<Outgoing, CommandError> {
    if request_id.is_empty() {
        return Err(CommandError::EmptyRequestId);
    }
    if images != 0 && !(6..=20).contains(&images) {
        return Err(CommandError::BadImages(images));
    }
    let msg = proto::Calibrate {
        header: Some(header(sender, seq, t_ns)?),
        request_id: request_id.to_owned(),
        images,
    };
    Ok(Outgoing {
        key: target(device, Stream::CmdCalibrate)?,
        encoding: Stream::CmdCalibrate.encoding(),
        payload: msg.encode_to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_round_trips() {
        let out = locate("demo", "gui", 3, 1_773_000_000_000_000_000, "gui-1", Some(12.5)).unwrap();
        assert_eq!(out.key, "horizon_nav/demo/cmd/locate");
        assert_eq!(out.encoding, "application/protobuf;horizon_nav.v1.Locate");
        let m = proto::Locate::decode(out.payload.as_slice()).unwrap();
        assert_eq!(m.request_id, "gui-1");
        assert_eq!(m.azimuth_hint_deg, Some(12.5));
        assert_eq!(m.header.unwrap().device_id, "gui");
    }

    #[test]
    fn refuses_what_the_device_would_drop() {
        assert_eq!(locate("demo", "gui", 0, 0, "", None), Err(CommandError::EmptyRequestId));
        assert_eq!(locate("demo", "gui", 0, 0, "r", Some(360.0)), Err(CommandError::BadHint));
        assert!(matches!(locate("de/mo", "gui", 0, 0, "r", None), Err(CommandError::BadDeviceId(_))));
        assert!(matches!(cancel("demo", "GUI", 0, 0, ""), Err(CommandError::BadSenderId(_))));
        assert_eq!(calibrate("demo", "gui", 0, 0, "r", 5), Err(CommandError::BadImages(5)));
        assert_eq!(calibrate("demo", "gui", 0, 0, "", 10), Err(CommandError::EmptyRequestId));
    }

    #[test]
    fn calibrate_round_trips() {
        let out = calibrate("demo", "gui", 4, 1_773_000_000_000_000_000, "gui-2", 0).unwrap();
        assert_eq!(out.key, "horizon_nav/demo/cmd/calibrate");
        assert_eq!(out.encoding, "application/protobuf;horizon_nav.v1.Calibrate");
        let m = proto::Calibrate::decode(out.payload.as_slice()).unwrap();
        assert_eq!((m.request_id.as_str(), m.images), ("gui-2", 0));
    }
}
