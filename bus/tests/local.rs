//! The bus's own logic on the in-process service ([`LocalService`]: nothing in `/dev/shm`):
//! every payload between two nodes, seq gaps, the newest-sample reads, wake-ups, WaitSets,
//! prefixes, reopening. What crosses processes is tested on shared memory in `ipc.rs`.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::{Duration, Instant};

use common::{frame, unique_prefix, WAIT};
use onav_bus::ipc::{qos, Bus, BusError, LocalService, Payload};
use onav_bus::{DriveCommand, DriveMode, NavState, Origin, TickTiming, TrialEvent, TrialEventKind};

/// An in-process bus node `name` under `prefix`.
fn open(name: &str, prefix: &str) -> Result<Bus<LocalService>, BusError> {
    Bus::open_local(name, prefix)
}

/// Publishes `value` on bus `a`, receives it on bus `b`, and checks it arrived unchanged apart
/// from the seq and stamp the publisher sets.
fn round_trip<T: Payload + PartialEq>(a: &Bus<LocalService>, b: &Bus<LocalService>, mut value: T) {
    let mut publisher = a.publisher::<T>().unwrap();
    let mut subscriber = b.subscriber::<T>().unwrap();
    let before = onav_bus::monotonic_ns();
    assert_eq!(publisher.publish(&mut value).unwrap(), 0);
    assert_eq!(publisher.publish(&mut value).unwrap(), 1);
    assert!(
        subscriber.wait(WAIT).unwrap(),
        "{}: nothing arrived",
        T::SERVICE
    );
    let first = subscriber.try_recv().unwrap().unwrap();
    let second = subscriber.try_recv().unwrap().unwrap();
    assert_eq!(first.seq(), 0);
    assert_eq!(second, value, "{}", T::SERVICE);
    assert_eq!(second.seq(), 1);
    assert!(subscriber.try_recv().unwrap().is_none());
    assert_eq!(subscriber.received(), 2);
    assert_eq!(subscriber.gaps(), 0);
    if T::SERVICE != onav_bus::service::CONTROL_TIMING {
        assert!(second.stamp_ns() >= before, "{}: stamp not set", T::SERVICE);
    }
}

#[test]
fn every_payload_crosses_between_two_nodes() {
    let prefix = unique_prefix();
    let a = open("node-a", &prefix).unwrap();
    let b = open("node-b", &prefix).unwrap();
    round_trip(&a, &b, frame(42));
    let mut command = DriveCommand::zero(DriveMode::Run);
    command.v = 0.75;
    command.omega = -0.25;
    command.tick = 9;
    command.input_frame_number = 42;
    command.input_seq = 3;
    round_trip(&a, &b, command);
    let state = NavState {
        z: 0.3,
        u: 1.2,
        focal_id: 1,
        eta_h: 0.1,
        chi: 4.0,
        kappa: 0.99,
        phi: -0.2,
        robot_x: 1.0,
        robot_y: 2.0,
        robot_theta: 0.5,
        mode: DriveMode::Run as u32,
        candidates: 1,
        ..NavState::default()
    };
    round_trip(&a, &b, state);
    let timing = TickTiming {
        tick: 5,
        deadline_ns: 100,
        wake_ns: 110,
        input_received_ns: 111,
        input_published_ns: 90,
        compute_done_ns: 120,
        publish_ns: 125,
        overruns: 1,
        input_gaps: 2,
        ..TickTiming::default()
    };
    round_trip(&a, &b, timing);
    round_trip(
        &a,
        &b,
        TrialEvent::new(
            TrialEventKind::FailsafeEntered,
            Origin::Loop,
            12,
            "stale input",
        ),
    );
}

#[test]
fn gaps_are_counted_per_publisher_when_a_subscriber_falls_behind() {
    let prefix = unique_prefix();
    let a = open("pubs", &prefix).unwrap();
    let b = open("sub", &prefix).unwrap();
    let mut subscriber = b.events_subscriber().unwrap();
    let mut first = a.events_publisher().unwrap();
    let mut second = a.events_publisher().unwrap();
    let mut event = TrialEvent::new(TrialEventKind::Note, Origin::Sim, 0, "x");
    first.publish(&mut event).unwrap();
    second.publish(&mut event).unwrap();
    assert!(subscriber.latest().unwrap().is_some());
    assert_eq!(subscriber.received(), 2);
    assert_eq!(subscriber.gaps(), 0);

    // The first publisher overruns the buffer: safe overflow drops its oldest samples.
    let buffer = qos::TRIAL_EVENTS.buffer as u64;
    let extra = buffer + 10;
    for _ in 0..extra {
        first.publish(&mut event).unwrap();
    }
    second.publish(&mut event).unwrap();
    let mut last_of_first = 0;
    while let Some(e) = subscriber.try_recv().unwrap() {
        if e.seq() > 1 {
            last_of_first = last_of_first.max(e.seq());
        }
    }
    assert_eq!(last_of_first, extra);
    // Each publisher's connection buffers `buffer` samples: the first publisher lost the oldest
    // `extra - buffer`, the second none.
    assert_eq!(subscriber.received(), 2 + buffer + 1);
    assert_eq!(subscriber.gaps(), extra - buffer);
}

#[test]
fn latest_drains_and_returns_the_newest() {
    let prefix = unique_prefix();
    let bus = open("latest", &prefix).unwrap();
    let mut publisher = bus.mocap_publisher().unwrap();
    let mut subscriber = bus.mocap_subscriber().unwrap();
    assert_eq!(subscriber.latest().unwrap(), None);
    for n in 1..=5 {
        publisher.publish(&mut frame(n)).unwrap();
    }
    let newest = subscriber.latest().unwrap().unwrap();
    assert_eq!(newest.frame_number, 5);
    assert_eq!(newest.seq, 4);
    assert_eq!(subscriber.received(), 5);
    assert_eq!(subscriber.latest().unwrap(), None);
}

#[test]
fn latest_into_copies_the_newest_into_the_callers_frame_and_counts_gaps() {
    let prefix = unique_prefix();
    let bus = open("latest_into", &prefix).unwrap();
    let mut publisher = bus.mocap_publisher().unwrap();
    let mut subscriber = bus.mocap_subscriber().unwrap();
    let mut held = frame(99);
    assert!(!subscriber.latest_into(&mut held).unwrap());
    assert_eq!(
        held.frame_number, 99,
        "nothing pending leaves the frame as it was"
    );
    for n in 1..=5 {
        publisher.publish(&mut frame(n)).unwrap();
    }
    assert!(subscriber.latest_into(&mut held).unwrap());
    let mut want = frame(5);
    want.seq = 4;
    want.publish_time_ns = held.publish_time_ns;
    assert_eq!(held, want);
    assert_eq!(subscriber.received(), 5);
    assert!(!subscriber.latest_into(&mut held).unwrap());

    // A burst larger than the buffer: the oldest are lost, counted as gaps, newest kept.
    let buffer = qos::MOCAP_FRAMES.buffer as u64;
    for n in 0..buffer + 7 {
        publisher.publish(&mut frame(100 + n)).unwrap();
    }
    assert!(subscriber.latest_into(&mut held).unwrap());
    assert_eq!(held.frame_number, 100 + buffer + 6);
    assert_eq!(subscriber.gaps(), 7);
    assert_eq!(subscriber.received(), 5 + buffer);
}

#[test]
fn try_recv_into_takes_samples_in_order() {
    let prefix = unique_prefix();
    let bus = open("recv_into", &prefix).unwrap();
    let mut publisher = bus.cmd_publisher().unwrap();
    let mut subscriber = bus.cmd_subscriber().unwrap();
    let mut got = DriveCommand::zero(DriveMode::Hold);
    assert!(!subscriber.try_recv_into(&mut got).unwrap());
    for tick in 0..3 {
        let mut command = DriveCommand::zero(DriveMode::Run);
        command.tick = tick;
        publisher.publish(&mut command).unwrap();
    }
    let mut ticks = Vec::new();
    while subscriber.try_recv_into(&mut got).unwrap() {
        ticks.push((got.tick, got.seq));
    }
    assert_eq!(ticks, [(0, 0), (1, 1), (2, 2)]);
    assert_eq!(got.drive_mode(), Ok(DriveMode::Run));
    assert_eq!((subscriber.received(), subscriber.gaps()), (3, 0));
}

#[test]
fn a_late_subscriber_gets_the_latest_sample() {
    let prefix = unique_prefix();
    let bus = open("late", &prefix).unwrap();
    let mut publisher = bus.cmd_publisher().unwrap();
    let mut early = bus.cmd_subscriber().unwrap();
    for tick in 0..3 {
        let mut command = DriveCommand::zero(DriveMode::Hold);
        command.tick = tick;
        publisher.publish(&mut command).unwrap();
    }
    let mut late = bus.cmd_subscriber().unwrap();
    publisher.update_connections().unwrap();
    let got = late.latest().unwrap().expect("history sample");
    assert_eq!(got.tick, 2);
    assert_eq!(early.latest().unwrap().map(|c| c.tick), Some(2));
}

/// Does nothing: a signal that interrupts a sleep, as a process's SIGINT handler would.
extern "C" fn ignore_signal(_: libc::c_int) {}

#[test]
fn a_signal_ends_a_wait_early_instead_of_failing() {
    // SAFETY: a zeroed sigaction is valid; the handler only returns, and SIGUSR1 is used by
    // nothing else in this test binary.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = ignore_signal as extern "C" fn(libc::c_int) as usize;
        libc::sigemptyset(&mut action.sa_mask);
        assert_eq!(
            libc::sigaction(libc::SIGUSR1, &action, std::ptr::null_mut()),
            0
        );
    }
    let prefix = unique_prefix();
    let (tid_tx, tid_rx) = std::sync::mpsc::channel();
    let waiter = std::thread::spawn(move || {
        let bus = open("signalled", &prefix).unwrap();
        let mut subscriber = bus.cmd_subscriber().unwrap();
        // SAFETY: pthread_self has no preconditions.
        tid_tx.send(unsafe { libc::pthread_self() }).unwrap();
        subscriber.wait(Duration::from_secs(600))
    });
    let thread = tid_rx.recv().unwrap();
    // The signal may land before the thread sleeps: repeat it until the wait has returned.
    let deadline = Instant::now() + WAIT;
    while !waiter.is_finished() && Instant::now() < deadline {
        // SAFETY: `thread` is the waiter, alive until it is joined below.
        unsafe {
            libc::pthread_kill(thread, libc::SIGUSR1);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(waiter.is_finished(), "the signal did not end the wait");
    assert_eq!(waiter.join().unwrap(), Ok(false), "nothing was published");
}

#[test]
fn wait_wakes_on_publish_and_times_out_when_nothing_comes() {
    let prefix = unique_prefix();
    let bus = open("waiter", &prefix).unwrap();
    let mut subscriber = bus.mocap_subscriber().unwrap();

    let started = Instant::now();
    assert!(!subscriber.wait(Duration::from_millis(30)).unwrap());
    assert!(started.elapsed() >= Duration::from_millis(30));

    // A publisher in another thread (its own node) publishes once the waiter is asleep.
    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let thread_prefix = prefix.as_str().to_owned();
    let publisher_thread = std::thread::spawn(move || {
        let bus = open("publisher", &thread_prefix).unwrap();
        let mut publisher = bus.mocap_publisher().unwrap();
        go_rx.recv().unwrap();
        // Give the waiter time to fall asleep so the wake-up path is what is exercised.
        std::thread::sleep(Duration::from_millis(50));
        publisher.publish(&mut frame(7)).unwrap();
        // Keep the publisher alive until the sample is taken.
        go_rx.recv().ok();
    });
    // Make sure the other node's publisher exists before waiting.
    go_tx.send(()).unwrap();
    let started = Instant::now();
    assert!(subscriber.wait(WAIT).unwrap(), "wait timed out");
    assert!(started.elapsed() < WAIT);
    assert_eq!(
        subscriber.try_recv().unwrap().map(|f| f.frame_number),
        Some(7)
    );
    drop(go_tx);
    publisher_thread.join().unwrap();

    // Nothing new: the stale notification does not end the next wait early with a false `true`.
    assert!(!subscriber.wait(Duration::from_millis(20)).unwrap());
}

#[test]
fn a_waitset_wakes_on_the_subscriber_listener() {
    use onav_bus::ipc::CallbackProgression;
    let prefix = unique_prefix();
    let bus = open("ws", &prefix).unwrap();
    let mut publisher = bus.mocap_publisher().unwrap();
    let mut subscriber = bus.mocap_subscriber().unwrap();
    let ws = bus.waitset().unwrap();
    publisher.publish(&mut frame(3)).unwrap();
    let mut woke = false;
    {
        let guard = ws.attach_notification(subscriber.listener()).unwrap();
        ws.wait_and_process_once_with_timeout(
            |id| {
                woke |= id.has_event_from(&guard);
                CallbackProgression::Stop
            },
            WAIT,
        )
        .unwrap();
    }
    assert!(woke);
    assert!(subscriber.take_notifications().unwrap() >= 1);
    assert_eq!(
        subscriber.latest().unwrap().map(|f| f.frame_number),
        Some(3)
    );
}

#[test]
fn two_prefixes_do_not_see_each_other() {
    let one = open("same-name", &unique_prefix()).unwrap();
    let other = open("same-name", &unique_prefix()).unwrap();
    let mut publisher = one.mocap_publisher().unwrap();
    let mut foreign = other.mocap_subscriber().unwrap();
    let mut own = one.mocap_subscriber().unwrap();
    publisher.publish(&mut frame(1)).unwrap();
    assert!(own.wait(WAIT).unwrap());
    assert!(!foreign.wait(Duration::from_millis(20)).unwrap());
    assert_eq!(foreign.received(), 0);
}

#[test]
fn services_reopen_after_every_node_was_dropped() {
    let prefix = unique_prefix();
    {
        let bus = open("first", &prefix).unwrap();
        let mut publisher = bus.cmd_publisher().unwrap();
        let mut subscriber = bus.cmd_subscriber().unwrap();
        publisher.publish(&mut DriveCommand::default()).unwrap();
        assert!(subscriber.latest().unwrap().is_some());
    }
    let bus = open("second", &prefix).unwrap();
    let mut publisher = bus.cmd_publisher().unwrap();
    let mut subscriber = bus.cmd_subscriber().unwrap();
    assert_eq!(publisher.publish(&mut DriveCommand::default()).unwrap(), 0);
    assert_eq!(subscriber.latest().unwrap().map(|c| c.seq), Some(0));
}

#[test]
fn a_bad_prefix_is_refused_naming_it() {
    let err = open("x", "bad/prefix").unwrap_err();
    assert!(err.to_string().contains("bad/prefix"), "{err}");
}
