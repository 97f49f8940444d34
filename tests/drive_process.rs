//! `onav-drive` as a process: what it says about a bad or disabled config, and that it runs
//! from a whole stack config (configs/sim-ros2.toml). Each test runs in its own loopback-only
//! network namespace, so even a drive that wrongly got as far as DDS stays on loopback.
#![allow(clippy::unwrap_used)]

mod common;
mod drive_support;
use drive_support as support;

use std::time::Duration;

use onav_bus::{Origin, TrialEventKind};
use support::{in_loopback_netns, prefix, workspace, DriveProcess, WAIT};

fn refused(table: &str) -> (Option<i32>, String, String) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.toml");
    std::fs::write(&path, table).unwrap();
    let prefix = prefix("refused");
    let out = common::run_bounded(
        &common::bin("onav-drive"),
        &["--config", path.to_str().unwrap()],
        &[(onav_bus::PREFIX_ENV, prefix.as_str())],
        WAIT,
    );
    (out.status.code(), out.stdout, out.stderr)
}

#[test]
fn a_bad_config_is_refused_naming_the_field() {
    if !in_loopback_netns("a_bad_config_is_refused_naming_the_field") {
        return;
    }
    for (table, field) in [
        ("enabled = true\nrate_hz = 5.0\n", "rate_hz"),
        (
            "enabled = true\ncommand_timeout_s = 0\n",
            "command_timeout_s",
        ),
        ("enabled = true\nnamespace = \"j100-0000\"\n", "namespace"),
        ("enabled = true\nmesage = \"Twist\"\n", "mesage"),
        ("[drive]\nenabled = true\nmessage = \"Twisty\"\n", "Twisty"),
    ] {
        let (code, stdout, stderr) = refused(table);
        assert_eq!(code, Some(1), "{table}: {stderr}");
        assert!(!stdout.contains("READY"), "{table}");
        assert!(stderr.contains(field), "{table}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn a_disabled_drive_refuses_to_run() {
    if !in_loopback_netns("a_disabled_drive_refuses_to_run") {
        return;
    }
    let (code, stdout, stderr) = refused("[drive]\nenabled = false\n");
    assert_eq!(code, Some(1));
    assert!(!stdout.contains("READY"));
    assert!(stderr.contains("enabled = false"), "{stderr}");
    let (code, _, stderr) = refused("name = \"x\"\n[loop]\nrate_hz = 100\n[sim]\n");
    assert_eq!(code, Some(1));
    assert!(stderr.contains("[drive]"), "{stderr}");
}

#[test]
fn it_runs_from_the_sim_ros2_stack_config_and_says_so_on_the_bus() {
    if !in_loopback_netns("it_runs_from_the_sim_ros2_stack_config_and_says_so_on_the_bus") {
        return;
    }
    let prefix = prefix("stack");
    let bus = onav_bus::ipc::Bus::open_with_prefix("drive-test-events", prefix.as_str()).unwrap();
    let mut events = bus.events_subscriber().unwrap();
    let stack = std::fs::read_to_string(workspace().join("configs/sim-ros2.toml")).unwrap();
    let drive = DriveProcess::start(&prefix, &stack);
    assert!(events.wait(WAIT).unwrap());
    let start = events.try_recv().unwrap().unwrap();
    assert_eq!(start.event_kind(), Ok(TrialEventKind::Note));
    assert_eq!(start.origin, Origin::Drive as u32);
    assert!(start.reason().contains("/cmd_vel"), "{:?}", start.reason());
    let (status, lines) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    assert!(lines.iter().any(|l| l.starts_with("onav-drive stats:")));
    let mut reasons = Vec::new();
    while events.wait(Duration::from_millis(500)).unwrap() {
        while let Some(e) = events.try_recv().unwrap() {
            reasons.push(e.reason().to_owned());
        }
    }
    assert!(
        reasons.iter().any(|r| r.contains("shutdown")),
        "{reasons:?}"
    );
}
