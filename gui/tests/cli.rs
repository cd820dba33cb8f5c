//! The binary's command line: `--help` teaches, bad ids are refused before any window opens.

use std::process::Command;

fn gui() -> Command {
    Command::new(env!("CARGO_BIN_EXE_horizon-gui"))
}

#[test]
fn help_names_the_options_and_keys() {
    let out = gui().arg("--help").output().expect("run horizon-gui --help");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for want in [
        "--connect",
        "--device",
        "--kiosk",
        "--windowed",
        "--screenshot",
        "tcp/127.0.0.1:7447",
        "Esc = Cancel",
    ] {
        assert!(text.contains(want), "--help lacks {want:?}:\n{text}");
    }
}

#[test]
fn refuses_an_invalid_device_id() {
    let out = gui().args(["--device", "Not/A/Device"]).output().expect("run horizon-gui");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not a device id"));
}

#[test]
fn refuses_a_bad_window_size() {
    let out = gui().args(["--windowed", "big"]).output().expect("run horizon-gui");
    assert!(!out.status.success());
}
