//! The screens, clicked through by role and label with a fake link and a manual clock:
//! what a user sees and what the GUI sends. Each test ends with a snapshot image
//! (tests/snapshots/<name>.png, compared with the threshold in kittest.toml).
//! `UPDATE_SNAPSHOTS=true cargo test` rewrites the images that differ.

mod common;

use common::*;
use egui::accesskit::Role;
use egui_kittest::kittest::{NodeT, Queryable};
use horizon_gui::keys::Stream;
use horizon_gui::link::Command;
use horizon_gui::model::{Event, Sample};
use horizon_gui::proto::{self, CaptureState};
use horizon_gui::ui::Screen;

#[test]
fn waiting_for_device_with_nothing_connected() {
    let mut rig = Rig::new();
    rig.events([Event::Connecting {
        endpoint: "tcp/127.0.0.1:7447".into(),
        attempt: 3,
        last_error: Some("connection refused".into()),
    }]);
    assert!(rig.has_label("Waiting for device"));
    assert!(rig.has_label("Connecting to tcp/127.0.0.1:7447 (attempt 3)"));
    let locate = rig.harness.get_by_role_and_label(Role::Button, "LOCATE");
    assert!(locate.accesskit_node().is_disabled(), "no device: LOCATE must be disabled");
    locate.click();
    rig.harness.run();
    assert!(rig.commands().is_empty());
    rig.harness.snapshot("waiting_for_device");
}

#[test]
fn starting_up_shows_progress_and_takes_a_queued_press() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Warming, |s| {
        s.message = "starting up: compiled horizon sweep (62 s) (1/7)".into();
        s.warm_up = Some(proto::WarmUp {
            step: 1,
            steps: 7,
            what: "compiled horizon sweep (62 s)".into(),
            press_queued: false,
        });
    });
    assert!(rig.has_label("Starting up"));
    assert!(rig.has_label("compiled horizon sweep (62 s)"));
    // A press while starting up is sent: the device queues it.
    rig.harness.get_by_role_and_label(Role::Button, "LOCATE").click();
    rig.harness.run();
    assert!(matches!(rig.commands().as_slice(), [Command::Locate { .. }]));
    rig.state(CaptureState::Warming, |s| {
        s.warm_up = Some(proto::WarmUp {
            step: 3,
            steps: 7,
            what: "loading horizon sweep".into(),
            press_queued: true,
        });
    });
    assert!(rig.has_label("Your press is queued: it starts when ready"));
}

#[test]
fn press_to_locate_through_to_the_fix() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |s| s.message = "ready: press to locate".into());
    let h = rig.header();
    rig.publish(Stream::Health, &health(h));
    assert!(rig.has_label("hn-0001 connected"));
    rig.harness.snapshot("ready");

    // Press: a Locate to this device's cmd/locate, with a request id.
    rig.harness.get_by_role_and_label(Role::Button, "LOCATE").click();
    rig.harness.run();
    let cmds = rig.commands();
    let [Command::Locate { device, request_id, azimuth_hint_deg: None }] = cmds.as_slice() else {
        panic!("expected one Locate, got {cmds:?}");
    };
    assert_eq!(device, DEV);
    assert!(request_id.starts_with("gui-"), "{request_id}");
    assert!(rig.has_label("Asking the device..."));
    let rid = request_id.clone();

    // The device starts: progress with exposure and time left, counting down on the clock.
    rig.advance(0.5);
    rig.state(CaptureState::StarExposure, |s| {
        s.message = "Hold still: exposing the stars".into();
        s.exposure = Some(proto::Exposure { exposure_s: 0.8, gain: 4.0, start_t_ns: T0 });
        s.remaining_s = Some(9.5);
        s.attempt = 1;
        s.request_id = rid.clone();
    });
    assert!(rig.has_label("Exposing the stars"));
    assert!(rig.has_label("0.80 s at gain 4.0"));
    assert!(rig.has_label("about 10 s"));
    rig.advance(4.0);
    assert!(rig.has_label("about 6 s"), "time left counts down with the (mocked) clock");
    rig.harness.snapshot("star_exposure");

    rig.state(CaptureState::StarSolve, |s| {
        s.stars_matched = Some(42);
        s.remaining_s = Some(7.0);
        s.request_id = rid.clone();
    });
    assert!(rig.has_label("42"));

    // Slew: the app follows to the Guide screen.
    rig.state(CaptureState::Slew, |s| {
        s.message = "slow down: turn left 30 deg, tilt down 40 deg".into();
        s.stars_matched = Some(42);
        s.request_id = rid.clone();
        s.guidance = Some(proto::Guidance {
            delta_azimuth_deg: -30.0,
            delta_elevation_deg: -40.0,
            too_fast: true,
            target_azimuth_deg: 350.0,
            azimuth_deg: 20.0,
            elevation_deg: 45.5,
            roll_deg: -3.25,
        });
    });
    assert_eq!(rig.harness.state().screen, Screen::Guide);
    assert!(rig.has_label("Turn left 30\u{b0}"));
    assert!(rig.has_label("Tilt down 40\u{b0}"));
    assert!(rig.has_label("SLOW DOWN"));
    rig.harness.snapshot("slew_guidance");

    // The fix: shown by itself, with its age on the mocked clock.
    rig.state(CaptureState::Solve, |s| s.request_id = rid.clone());
    let h = rig.header();
    rig.publish(Stream::Fix, &fix_ok(h, &rid));
    rig.state(CaptureState::Fix, |s| s.request_id = rid.clone());
    assert_eq!(rig.harness.state().screen, Screen::Fix);
    assert!(rig.has_label("25.51235\u{b0} N"));
    assert!(rig.has_label("30.48765\u{b0} E"));
    assert!(rig.has_label("Height -1843 m"));
    assert!(rig.has_label_containing("Error (1 sigma): 2.5 m x 2.0 m, up 1.0 m"));
    assert!(rig.has_label_containing("solver tdlt, 23 stars, 1456 horizon points"));
    rig.clock.set_ns(T0 + 20 * S);
    rig.harness.run();
    assert!(rig.has_label("12 s ago"));
    rig.harness.snapshot("fix");
}

#[test]
fn cancel_sends_cancel() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::HorizonExposure, |s| s.message = "Hold still: exposing the horizon".into());
    rig.harness.get_by_role_and_label(Role::Button, "Cancel").click();
    rig.harness.run();
    assert_eq!(rig.commands(), vec![Command::Cancel { device: DEV.into(), request_id: String::new() }]);
    rig.state(CaptureState::Failed, |s| {
        s.failure = proto::FailureKind::Cancelled as i32;
        s.message = "Cancelled".into();
    });
    assert!(rig.has_label("Last capture failed"));
    assert!(rig.has_label("Cause: cancelled"));
}

#[test]
fn tabs_reach_every_screen() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    for (tab, expect) in [
        ("Guide", "No slew in progress"),
        ("Fix", "No fix yet"),
        ("Horizon", "No horizon image yet"),
        ("Health", "no Health message yet"),
        ("Capture", "LOCATE"),
    ] {
        rig.harness.get_by_role_and_label(Role::Button, tab).click();
        rig.harness.run();
        assert!(rig.has_label(expect), "{tab}: no {expect:?}");
    }
    // Keys: 3 is the Fix screen, Space presses LOCATE.
    rig.harness.key_press(egui::Key::Num3);
    rig.harness.run();
    assert_eq!(rig.harness.state().screen, Screen::Fix);
    rig.harness.key_press(egui::Key::Space);
    rig.harness.run();
    assert!(matches!(rig.commands().as_slice(), [Command::Locate { .. }]));
}

#[test]
fn horizon_thumbnail_with_points() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    let h = rig.header();
    let (img, observed) = horizon_image(h, 160, 100);
    rig.publish(Stream::ImageHorizon, &img);
    let predicted: Vec<f64> = observed
        .chunks(2)
        .enumerate()
        .flat_map(|(i, c)| if (60..75).contains(&i) { [f64::NAN, f64::NAN] } else { [c[0], c[1] + 3.0] })
        .collect();
    let h = rig.header();
    let points = proto::HorizonPoints {
        header: h,
        bundle_id: img.bundle_id.clone(),
        t_ns: img.t_ns,
        observed_uv_px: observed,
        predicted_uv_px: predicted,
        ..Default::default()
    };
    rig.publish(Stream::HorizonPoints, &points);
    rig.harness.get_by_role_and_label(Role::Button, "Horizon").click();
    rig.harness.run();
    assert!(rig.has_label("Observed: 160"));
    assert!(rig.has_label("Predicted: 145"));
    assert!(rig.has_label("640 x 400 px"));
    rig.harness.snapshot("horizon");
}

#[test]
fn health_counts_malformed_and_unknown() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    let h = rig.header();
    rig.publish(Stream::Health, &health(h));
    let enc = Stream::State.encoding();
    rig.events([
        Event::Sample(Sample::new("horizon_nav/hn-0001/state", enc.clone(), vec![0xff, 0x01, 0x02])),
        Event::Sample(Sample::new("horizon_nav/hn-0001/fix", "text/plain", b"hello".to_vec())),
        Event::Sample(Sample::new("horizon_nav/hn-0001/some/new/stream", enc, vec![])),
    ]);
    rig.harness.get_by_role_and_label(Role::Button, "Health").click();
    rig.harness.run();
    assert!(rig.has_label("5 messages, 2 malformed, 1 unknown, 0 dropped"));
    assert!(rig.has_label("OK (picamera2)"));
    assert!(rig.has_label("DEGRADED (icm42688): 3 FIFO overflows in the last minute, 3 errors"));
    assert!(rig.has_label("48.3 GB free of 62.3 GB (78 %)"));
    assert!(rig.has_label("82 %, 7.90 V, on battery"));
    assert!(rig.harness.state().model.state.is_some(), "still running, the state kept");
    rig.harness.snapshot("health");

    // Silence: the device is reported silent after a while, and LOCATE is refused.
    rig.advance(30.0);
    assert!(rig.has_label("hn-0001 silent for 30 s"));
}

#[test]
fn reconnect_asks_again_and_recovers() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    rig.events([Event::Disconnected { reason: "lost tcp/127.0.0.1:7447".into() }]);
    assert!(rig.has_label("Waiting for device hn-0001"));
    assert!(rig.harness.get_by_role_and_label(Role::Button, "LOCATE").accesskit_node().is_disabled());
    rig.connect();
    rig.advance(1.0);
    rig.state(CaptureState::Idle, |_| {});
    assert!(rig.has_label("hn-0001 connected"));
    assert!(!rig.harness.get_by_role_and_label(Role::Button, "LOCATE").accesskit_node().is_disabled());
}

fn hypothesis(lat_deg: f64, lon_deg: f64, cost: f64) -> proto::Hypothesis {
    proto::Hypothesis { lat_deg, lon_deg, cost: Some(cost), covariance_enu_m2: vec![4.0, 0.5, 0.5, 6.25] }
}

#[test]
fn fix_shows_its_integrity_ok_then_ambiguous_with_a_heading() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    let h = rig.header();
    let mut fix = fix_ok(h, "gui-1");
    fix.integrity = Some(proto::Integrity {
        status: proto::IntegrityStatus::Ok as i32,
        hpl_m: Some(23.4),
        integrity_risk: 1e-5,
        test_statistic: Some(1380.5),
        threshold: Some(1523.25),
        dof: 1450,
        hypotheses: vec![hypothesis(25.512345678, 30.487654321, 0.48)],
        ..Default::default()
    });
    rig.publish(Stream::Fix, &fix);
    rig.harness.get_by_role_and_label(Role::Button, "Fix").click();
    rig.harness.run();
    assert!(rig.has_label_containing("Error (1 sigma): 2.5 m x 2.0 m, up 1.0 m"));
    assert!(rig.has_label("Integrity OK, HPL 23.4 m"));
    assert!(!rig.has_label_containing("places fit"));

    // Ambiguous: amber, the HPL holding both, and what to do.
    let h = rig.header();
    let mut amb = fix_ok(h, "gui-2");
    amb.integrity = Some(proto::Integrity {
        status: proto::IntegrityStatus::Ambiguous as i32,
        hpl_m: Some(812.5),
        integrity_risk: 1e-5,
        reason: "two valleys explain the horizon".into(),
        hypotheses: vec![hypothesis(25.5123, 30.4876, 0.51), hypothesis(25.51625, 30.4921875, 0.52)],
        ..Default::default()
    });
    rig.publish(Stream::Fix, &amb);
    assert!(rig.has_label("Integrity AMBIGUOUS, HPL 812 m"));
    assert!(rig.has_label("2 places fit: two valleys explain the horizon"));
    // The device suggests a heading (guidance in the state): the hint names it.
    rig.state(CaptureState::Idle, |s| {
        s.guidance = Some(proto::Guidance { target_azimuth_deg: 120.0, ..Default::default() });
    });
    assert_eq!(rig.harness.state().screen, Screen::Fix);
    assert!(rig.has_label("2 places fit: press again facing 120\u{b0}"));
    rig.harness.snapshot("fix_ambiguous");
}

#[test]
fn a_fault_says_no_fix_and_why_in_red() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    let h = rig.header();
    let fault = proto::Fix {
        header: h,
        ok: false,
        reason: "solve: the horizon does not fit (residual test 4210.5 > 1523.25)".into(),
        failure: proto::FailureKind::Solve as i32,
        t_ns: T0,
        bundle_id: "hn-0001-20260308T200031Z".into(),
        integrity: Some(proto::Integrity {
            status: proto::IntegrityStatus::Fault as i32,
            integrity_risk: 1e-5,
            test_statistic: Some(4210.5),
            threshold: Some(1523.25),
            dof: 1450,
            reason: "the camera may have moved between the images: press again".into(),
            ..Default::default()
        }),
        ..Default::default()
    };
    rig.publish(Stream::Fix, &fault);
    rig.harness.get_by_role_and_label(Role::Button, "Fix").click();
    rig.harness.run();
    assert!(rig.has_label("No fix"));
    assert!(rig.has_label("Integrity FAULT"));
    assert!(rig.has_label("the camera may have moved between the images: press again"));
    assert!(rig.has_label("Cause: position solve"));
    rig.harness.snapshot("fix_fault");
}

fn calibration(
    h: Option<proto::Header>,
    request_id: &str,
    phase: proto::CalibrationPhase,
    f: impl FnOnce(&mut proto::Calibration),
) -> proto::Calibration {
    let mut c = proto::Calibration {
        header: h,
        request_id: request_id.into(),
        phase: phase as i32,
        images: 10,
        ..Default::default()
    };
    f(&mut c);
    c
}

#[test]
fn calibrate_the_imu_from_health_through_to_the_result() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    rig.harness.get_by_role_and_label(Role::Button, "Health").click();
    rig.harness.run();
    rig.harness.get_by_role_and_label(Role::Button, "Calibrate the IMU...").click();
    rig.harness.run();
    assert!(rig.has_label("Calibrate the IMU"));
    rig.harness.get_by_role_and_label(Role::Button, "START").click();
    rig.harness.run();
    let cmds = rig.commands();
    let [Command::Calibrate { device, request_id, images: 0 }] = cmds.as_slice() else {
        panic!("expected one Calibrate, got {cmds:?}");
    };
    assert_eq!(device, DEV);
    let rid = request_id.clone();

    // The device runs it: the state, then a step with the orientation to point at.
    rig.state(CaptureState::Calibrating, |s| {
        s.message = "Image 3 of 10: point at azimuth 220 deg, elevation 45 deg".into();
        s.request_id = rid.clone();
    });
    let h = rig.header();
    let step = calibration(h, &rid, proto::CalibrationPhase::Point, |c| {
        c.image = 3;
        c.message = "Image 3 of 10: point at azimuth 220 deg, elevation 45 deg, rolled 60 deg \
                     counter-clockwise, hold still and press the button"
            .into();
        c.target =
            Some(proto::CalibrationTarget { azimuth_deg: 220.0, elevation_deg: 45.0, roll_deg: -60.0 });
        c.taken = vec![
            proto::CalibrationImage { image: 1, ok: true, failure: String::new() },
            proto::CalibrationImage { image: 2, ok: false, failure: "not held still within 60 s".into() },
        ];
    });
    rig.publish(Stream::Calibration, &step);
    assert_eq!(rig.harness.state().screen, Screen::Calibrate);
    assert!(rig.has_label("Image 3 of 10"));
    assert!(rig.has_label("Image 2: not held still within 60 s"));
    let now = rig.harness.state().now_ns();
    let locate_blocked = !horizon_gui::ui::locate::can_locate(&rig.harness.state().model, now);
    assert!(locate_blocked, "no press while calibrating");
    rig.harness.snapshot("calibrate_point");

    rig.harness.get_by_role_and_label(Role::Button, "CANCEL").click();
    rig.harness.run();
    assert!(matches!(rig.commands().last(), Some(Command::Cancel { .. })));

    // Done: the figures the device stored.
    let h = rig.header();
    let done = calibration(h, &rid, proto::CalibrationPhase::Done, |c| {
        c.message =
            "Calibrated from 10 images: gyro to 96 ppm, mount to 14\" (1 sigma); every press uses it".into();
        c.result = Some(proto::CalibrationResult {
            gyro_scale_ppm: vec![812.5, -403.0, 1250.0],
            gyro_matrix_sigma_ppm_max: 96.0,
            mount_sigma_arcsec: vec![12.5, 14.0, 9.5],
            accel_bias_mg: vec![3.25, -8.0, 1.5],
            images_used: 10,
            stills_used: 10,
            residual_rms_arcsec: 21.0,
            calibration_file: "/var/lib/horizon-nav/imu_calibration.json".into(),
            session_dir: String::new(),
        });
    });
    rig.publish(Stream::Calibration, &done);
    rig.state(CaptureState::Idle, |_| {});
    assert!(rig.has_label("Calibrated"));
    assert!(rig.has_label("gyro sigma  96 ppm, worst term"));
    assert!(rig.has_label("gyro scale  +812/-403/+1250 ppm"));
    rig.harness.snapshot("calibrate_done");
}

#[test]
fn a_refused_calibration_shows_why() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    let h = rig.header();
    let refused = calibration(h, "gui-x", proto::CalibrationPhase::Failed, |c| {
        c.message = "a press is running: wait for its fix (or cancel it), then calibrate".into();
    });
    rig.publish(Stream::Calibration, &refused);
    rig.harness.get_by_role_and_label(Role::Button, "Health").click();
    rig.harness.run();
    rig.harness.get_by_role_and_label(Role::Button, "Calibrate the IMU...").click();
    rig.harness.run();
    assert!(rig.has_label("Calibration failed"));
    assert!(rig.has_label("a press is running: wait for its fix (or cancel it), then calibrate"));
}

#[test]
fn health_shows_the_clock_and_a_low_battery_shutdown() {
    let mut rig = Rig::new();
    rig.connect();
    rig.state(CaptureState::Idle, |_| {});
    let mut h = health(rig.header());
    h.time = Some(proto::TimeQuality {
        source: proto::TimeSource::Rtc as i32,
        uncertainty_s: Some(2.0),
        synchronized: false,
        detail: "RV-3028 at boot, 10 ppm".into(),
    });
    if let Some(b) = h.battery.as_mut() {
        b.charge_fraction = Some(0.04);
        b.shutdown_reason = "battery at 4 % on battery: powering off in 30 s".into();
    }
    h.imu_calibration = Some(proto::ImuCalibrationStatus { calibrated: false, ..Default::default() });
    rig.publish(Stream::Health, &h);
    rig.harness.get_by_role_and_label(Role::Button, "Health").click();
    rig.harness.run();
    assert!(rig.has_label("RTC, within 2 s (RV-3028 at boot, 10 ppm)"));
    assert!(rig.has_label("none: presses use the datasheet figures; calibrate it (button above)"));
    assert!(rig.has_label("battery at 4 % on battery: powering off in 30 s"));
    assert!(rig.has_label("Powering off"), "the status bar says it on every screen");
    let mut unset = health(rig.header());
    unset.time = Some(proto::TimeQuality { source: proto::TimeSource::None as i32, ..Default::default() });
    unset.imu_calibration = Some(proto::ImuCalibrationStatus {
        calibrated: true,
        created_utc: "2026-12-24T13:20:00+00:00".into(),
        images: 10,
        gyro_matrix_sigma_ppm_max: 114.3,
        mount_sigma_arcsec_max: 14.7,
        source: "/var/lib/horizon-nav/imu_calibration.json".into(),
    });
    rig.publish(Stream::Health, &unset);
    assert!(rig.has_label("never set, unbounded"));
    assert!(rig.has_label(
        "2026-12-24, 10 images: gyro 114 ppm, mount 15 arcsec (1 sigma), /var/lib/horizon-nav/imu_calibration.json"
    ));
    assert!(!rig.has_label("Powering off"));
}
