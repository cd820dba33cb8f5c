//! Zenoh key expressions and encodings, as `device/horizon_nav/msgs/keys.py` defines them:
//! `horizon_nav/<device_id>/<stream>`, payload encoding
//! `application/protobuf;horizon_nav.v1.<Message>`.

use std::fmt;

/// The first chunk of every key.
pub const PREFIX: &str = "horizon_nav";
/// The media type of every payload; the message type follows after a `;`.
pub const MEDIA_TYPE: &str = "application/protobuf";

/// A stream of a device (the part of the key after the device id).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stream {
    State,
    Imu,
    ImageStar,
    ImageHorizon,
    HorizonPoints,
    Fix,
    Track,
    Health,
    Config,
    Log,
    Calibration,
    CmdLocate,
    CmdCancel,
    CmdSetPrior,
    CmdCalibrate,
}

impl Stream {
    /// Every stream this version knows.
    pub const ALL: [Stream; 15] = [
        Stream::State,
        Stream::Imu,
        Stream::ImageStar,
        Stream::ImageHorizon,
        Stream::HorizonPoints,
        Stream::Fix,
        Stream::Track,
        Stream::Health,
        Stream::Config,
        Stream::Log,
        Stream::Calibration,
        Stream::CmdLocate,
        Stream::CmdCancel,
        Stream::CmdSetPrior,
        Stream::CmdCalibrate,
    ];

    /// The stream's name in the key (`"image/star"`).
    pub fn as_str(self) -> &'static str {
        match self {
            Stream::State => "state",
            Stream::Imu => "imu",
            Stream::ImageStar => "image/star",
            Stream::ImageHorizon => "image/horizon",
            Stream::HorizonPoints => "horizon/points",
            Stream::Fix => "fix",
            Stream::Track => "track",
            Stream::Health => "health",
            Stream::Config => "config",
            Stream::Log => "log",
            Stream::Calibration => "calibration",
            Stream::CmdLocate => "cmd/locate",
            Stream::CmdCancel => "cmd/cancel",
            Stream::CmdSetPrior => "cmd/set_prior",
            Stream::CmdCalibrate => "cmd/calibrate",
        }
    }

    /// The message type the stream carries (`"Image"`), without the package.
    pub fn message(self) -> &'static str {
        match self {
            Stream::State => "State",
            Stream::Imu => "ImuBatch",
            Stream::ImageStar | Stream::ImageHorizon => "Image",
            Stream::HorizonPoints => "HorizonPoints",
            Stream::Fix => "Fix",
            Stream::Track => "Track",
            Stream::Health => "Health",
            Stream::Config => "Config",
            Stream::Log => "Log",
            Stream::Calibration => "Calibration",
            Stream::CmdLocate => "Locate",
            Stream::CmdCancel => "Cancel",
            Stream::CmdSetPrior => "SetPrior",
            Stream::CmdCalibrate => "Calibrate",
        }
    }

    /// The Zenoh encoding of this stream's payloads.
    pub fn encoding(self) -> String {
        encoding_for(self.message())
    }

    /// A command (GUI or ground to device).
    pub fn is_command(self) -> bool {
        matches!(self, Stream::CmdLocate | Stream::CmdCancel | Stream::CmdSetPrior | Stream::CmdCalibrate)
    }

    /// The stream named `name`, or `None` for one this version does not know.
    pub fn parse(name: &str) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.as_str() == name)
    }
}

impl fmt::Display for Stream {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `application/protobuf;horizon_nav.v1.<message>`.
pub fn encoding_for(message: &str) -> String {
    format!("{MEDIA_TYPE};horizon_nav.v1.{message}")
}

/// Whether `id` is a device id: 1-64 characters of `a-z`, `0-9`, `-`, `_`, starting with a
/// letter or digit.
pub fn valid_device_id(id: &str) -> bool {
    let b = id.as_bytes();
    !b.is_empty()
        && b.len() <= 64
        && (b[0].is_ascii_lowercase() || b[0].is_ascii_digit())
        && b.iter().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == b'-' || *c == b'_')
}

/// The key one device publishes a stream on (or takes a command on). The caller checks the
/// device id (`valid_device_id`).
pub fn key(device_id: &str, stream: Stream) -> String {
    format!("{PREFIX}/{device_id}/{}", stream.as_str())
}

/// Why a key is not one of ours.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum KeyError {
    /// Not `horizon_nav/<device_id>/<stream>`, or a device id that breaks the rules.
    NotOurs(String),
    /// Our scheme, but a stream this version does not know (a newer sender).
    UnknownStream { device_id: String, stream: String },
}

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KeyError::NotOurs(k) => write!(f, "key {k:?} is not {PREFIX}/<device_id>/<stream>"),
            KeyError::UnknownStream { device_id, stream } => {
                write!(f, "device {device_id}: unknown stream {stream:?}")
            }
        }
    }
}

/// `(device_id, stream)` of a concrete key.
pub fn parse_key(key: &str) -> Result<(String, Stream), KeyError> {
    let mut parts = key.splitn(3, '/');
    let (Some(prefix), Some(device), Some(rest)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(KeyError::NotOurs(key.to_owned()));
    };
    if prefix != PREFIX || !valid_device_id(device) {
        return Err(KeyError::NotOurs(key.to_owned()));
    }
    match Stream::parse(rest) {
        Some(s) => Ok((device.to_owned(), s)),
        None => Err(KeyError::UnknownStream { device_id: device.to_owned(), stream: rest.to_owned() }),
    }
}

/// The message type an encoding names (`"State"` for
/// `application/protobuf;horizon_nav.v1.State`), or `None` when it names none of ours.
pub fn encoding_message(encoding: &str) -> Option<&str> {
    let (media, schema) = encoding.split_once(';')?;
    if media != MEDIA_TYPE {
        return None;
    }
    schema.strip_prefix("horizon_nav.v1.").filter(|m| !m.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_ids() {
        assert!(valid_device_id("hn-0001"));
        assert!(valid_device_id("0"));
        assert!(valid_device_id(&"a".repeat(64)));
        assert!(!valid_device_id(&"a".repeat(65)));
        assert!(!valid_device_id(""));
        assert!(!valid_device_id("-a"));
        assert!(!valid_device_id("Hn"));
        assert!(!valid_device_id("a*"));
    }

    #[test]
    fn keys_round_trip() {
        for s in Stream::ALL {
            let k = key("demo", s);
            assert_eq!(parse_key(&k), Ok(("demo".to_owned(), s)));
        }
        assert!(matches!(parse_key("horizon_nav/demo/bogus"), Err(KeyError::UnknownStream { .. })));
        assert!(matches!(parse_key("other/demo/state"), Err(KeyError::NotOurs(_))));
        assert!(matches!(parse_key("horizon_nav/Demo/state"), Err(KeyError::NotOurs(_))));
        assert!(matches!(parse_key("horizon_nav"), Err(KeyError::NotOurs(_))));
    }

    #[test]
    fn encodings() {
        assert_eq!(Stream::ImageStar.encoding(), "application/protobuf;horizon_nav.v1.Image");
        assert_eq!(encoding_message("application/protobuf;horizon_nav.v1.Fix"), Some("Fix"));
        assert_eq!(encoding_message("application/protobuf"), None);
        assert_eq!(encoding_message("text/plain;horizon_nav.v1.Fix"), None);
        assert_eq!(encoding_message("application/protobuf;horizon_nav.v1."), None);
    }
}
