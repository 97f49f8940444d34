//! The bus across processes, on iceoryx2 shared memory ([`IpcService`]): a child process's
//! frames and events under the prefix from the environment, a restart after `kill -9` getting
//! the dead node's slots back, prefixes apart in `/dev/shm`, and the in-process service
//! putting nothing there. The bus's own logic is tested in-process in `local.rs`.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{frame, unique_prefix, WAIT};
use onav_bus::ipc::{qos, Bus, BusError, IpcService, LocalService, PREFIX_ENV};
use onav_bus::{Origin, TrialEvent, TrialEventKind};

/// The environment variable that makes [`child_process_helper`] act as the child.
const CHILD_ENV: &str = "ONAV_BUS_TEST_CHILD";

/// Starts this test binary again as a child running [`child_process_helper`] in `mode`.
fn spawn_child(prefix: &str, mode: &str) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "child_process_helper",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(PREFIX_ENV, prefix)
        .env(CHILD_ENV, mode)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// Reads the child's stdout until its `READY` line.
fn wait_ready(child: &mut std::process::Child) {
    let stdout = child.stdout.take().unwrap();
    let mut lines = BufReader::new(stdout).lines();
    for line in lines.by_ref() {
        if line.unwrap().trim_end().ends_with("READY") {
            // Keep draining in the background so the child never blocks on a full pipe.
            std::thread::spawn(move || for _ in lines {});
            return;
        }
    }
    panic!("child exited before READY");
}

/// Not a test of its own: the child side of the cross-process tests (a no-op when run normally).
#[test]
fn child_process_helper() {
    let Ok(mode) = std::env::var(CHILD_ENV) else {
        return;
    };
    let bus = Bus::open("child").unwrap();
    match mode.as_str() {
        "publish" => {
            let mut publisher = bus.mocap_publisher().unwrap();
            let mut events = bus.events_publisher().unwrap();
            println!("READY");
            std::io::stdout().flush().unwrap();
            // Send only once the parent's subscribers have connected (see the ipc module doc).
            let mut go = String::new();
            std::io::stdin().read_line(&mut go).unwrap();
            for n in 0..10 {
                publisher.publish(&mut frame(n)).unwrap();
            }
            let mut e = TrialEvent::new(TrialEventKind::Stop, Origin::Sim, 0, "child done");
            events.publish(&mut e).unwrap();
        }
        "hog" => {
            // Takes every publisher slot, then waits to be killed.
            let _publishers: Vec<_> = (0..qos::MOCAP_FRAMES.max_publishers)
                .map(|_| bus.mocap_publisher().unwrap())
                .collect();
            println!("READY");
            std::io::stdout().flush().unwrap();
            let mut sink = Vec::new();
            std::io::stdin().read_to_end(&mut sink).ok();
        }
        other => panic!("unknown child mode {other}"),
    }
    // Wait for the parent to close stdin so the samples stay readable until taken.
    let mut sink = Vec::new();
    std::io::stdin().read_to_end(&mut sink).ok();
}

#[test]
fn frames_cross_from_a_child_process_under_the_env_prefix() {
    let prefix = unique_prefix();
    let bus = Bus::open_with_prefix("parent", &prefix).unwrap();
    let mut frames = bus.mocap_subscriber().unwrap();
    let mut events = bus.events_subscriber().unwrap();
    let mut child = spawn_child(&prefix, "publish");
    wait_ready(&mut child);
    // Looking connects the subscribers to the child's new publishers; then let it send.
    assert!(!frames.has_samples().unwrap());
    assert!(!events.has_samples().unwrap());
    writeln!(child.stdin.as_mut().unwrap(), "go").unwrap();
    let mut got = Vec::new();
    let deadline = Instant::now() + WAIT;
    while got.len() < 10 && Instant::now() < deadline {
        frames.wait(Duration::from_millis(200)).unwrap();
        while let Some(f) = frames.try_recv().unwrap() {
            got.push(f.frame_number);
        }
    }
    assert_eq!(got, (0..10).collect::<Vec<_>>());
    assert_eq!(frames.gaps(), 0);
    assert!(events.wait(WAIT).unwrap());
    assert_eq!(
        events.try_recv().unwrap().map(|e| e.reason().to_string()),
        Some("child done".to_string())
    );
    drop(child.stdin.take());
    assert!(child.wait().unwrap().success());
}

#[test]
fn a_restart_after_kill_9_gets_the_dead_nodes_slots_back() {
    let prefix = unique_prefix();
    let mut child = spawn_child(&prefix, "hog");
    wait_ready(&mut child);
    child.kill().unwrap(); // SIGKILL: the child cleans nothing up
    child.wait().unwrap();
    let bus = Bus::open_with_prefix("restarted", &prefix).unwrap();
    let publishers: Vec<_> = (0..qos::MOCAP_FRAMES.max_publishers)
        .map(|_| bus.mocap_publisher())
        .collect::<Result<_, _>>()
        .expect("the dead node's publisher slots were reclaimed");
    assert_eq!(publishers.len(), qos::MOCAP_FRAMES.max_publishers);
}

/// Where iceoryx2 0.10 keeps a bus's resources with the default configuration the bus builds
/// on: shared memory in `/dev/shm`, service files, node directories and event sockets under
/// its root path `/tmp/iceoryx2/`.
const RESOURCE_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// Every file or directory under [`RESOURCE_DIRS`] whose name holds `prefix`.
fn resources_of(prefix: &str) -> Vec<String> {
    fn walk(dir: &std::path::Path, prefix: &str, found: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if entry.file_name().to_string_lossy().contains(prefix) {
                found.push(path.display().to_string());
            }
            if entry.file_type().is_ok_and(|t| t.is_dir()) {
                walk(&path, prefix, found);
            }
        }
    }
    let mut found = Vec::new();
    for dir in RESOURCE_DIRS {
        walk(std::path::Path::new(dir), prefix, &mut found);
    }
    found
}

/// Opens a node on service type `S`, sends a frame through it and returns the resources its
/// prefix holds while everything is open.
fn resources_while_open<S: onav_bus::ipc::Service>(
    open: fn(&str, &str) -> Result<Bus<S>, BusError>,
    prefix: &str,
) -> Vec<String> {
    let bus = open("resources", prefix).unwrap();
    let mut publisher = bus.mocap_publisher().unwrap();
    let mut subscriber = bus.mocap_subscriber().unwrap();
    let mut events = bus.events_subscriber().unwrap();
    publisher.publish(&mut frame(1)).unwrap();
    assert_eq!(
        subscriber.latest().unwrap().map(|f| f.frame_number),
        Some(1)
    );
    assert!(events.latest().unwrap().is_none());
    resources_of(prefix)
}

#[test]
fn the_local_bus_puts_nothing_in_shared_memory_and_the_ipc_bus_cleans_up() {
    let local = unique_prefix();
    let held = resources_while_open::<LocalService>(Bus::open_local, &local);
    assert_eq!(held, Vec::<String>::new(), "the in-process bus made files");

    let ipc = unique_prefix();
    let held = resources_while_open::<IpcService>(Bus::open_with_prefix, &ipc);
    assert!(
        held.iter().any(|f| f.starts_with("/dev/shm/")),
        "the inter-process bus lives in /dev/shm: {held:?}"
    );
    // iceoryx2 keeps one segment per prefix for good, its node counter (`node.<version>
    // .global_mgmt`), which nodes opened later under the prefix go on counting with.
    let left: Vec<_> = resources_of(&ipc)
        .into_iter()
        .filter(|f| !f.ends_with(".global_mgmt"))
        .collect();
    assert_eq!(
        left,
        Vec::<String>::new(),
        "dropping every port and the node removes what they made"
    );
}

#[test]
fn two_prefixes_do_not_see_each_other_in_shared_memory() {
    let one = Bus::open_with_prefix("same-name", &unique_prefix()).unwrap();
    let other = Bus::open_with_prefix("same-name", &unique_prefix()).unwrap();
    let mut publisher = one.mocap_publisher().unwrap();
    let mut foreign = other.mocap_subscriber().unwrap();
    let mut own = one.mocap_subscriber().unwrap();
    publisher.publish(&mut frame(1)).unwrap();
    assert!(own.wait(WAIT).unwrap());
    assert!(!foreign.wait(Duration::from_millis(20)).unwrap());
    assert_eq!(foreign.received(), 0);
}
