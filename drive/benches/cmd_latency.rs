//! One command from `onav/robot/cmd` to a DDS reader, and the iceoryx2 hop beside it, measured
//! side by side in one run (docs/targets.md: the iceoryx2 hop at least 20x faster than a
//! DDS hop on loopback; report both the polled and the woken figures).
//!
//! ```text
//! cargo bench -p onav-drive --bench cmd_latency [-- --rounds 2000]
//! ```
//!
//! Runs inside its own network namespace with only loopback (it re-executes itself under
//! `unshare -n`; root is needed), so no DDS packet leaves the machine. Paths, one sample of
//! each per round, interleaved:
//!
//! | path | from | to |
//! |---|---|---|
//! | `iox2 polled` | bare iceoryx2 `send_copy` of a DriveCommand | the same thread finds it with `receive` |
//! | `bus polled` | onav bus `Publisher::publish` (send + event notify) on `onav/robot/cmd` | the same thread finds it with `try_recv` |
//! | `bus woken` | onav bus publish (another prefix) | a thread asleep in `Subscriber::wait` has it |
//! | `dds polled` | `CmdVelPublisher::publish` (RustDDS writer) | a ros2-client `Subscription` in another participant, polled with `take` |
//! | `dds woken` | the same (another topic) | a thread asleep in a mio poll on a ros2-client subscription has it |
//! | `cmd->dds woken` | bus publish on `onav/robot/cmd` | through the drive's run loop (a thread, as in `onav-drive`) to a woken ros2-client reader on `rt/cmd_vel` |
//!
//! The DESIGN's ratio is `dds polled / iox2 polled` (both readers find the data at their own
//! tick); the woken ratio is `dds woken / bus woken`. The sleeping readers of one path never
//! listen on another path's service, so no measurement wakes a thread of another.
//!
//! Without `--bench` (as `cargo test --all-targets` runs it) it does a short smoke run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use iceoryx2::prelude::ServiceName;
use onav_bus::ipc::Bus;
use onav_bus::prefix::OwnedPrefix;
use onav_bus::{monotonic_ns, DriveCommand, DriveMode};
use onav_drive::config::DriveConfig;
use onav_drive::dds::{qos_profile, type_name, CmdVelPublisher};
use onav_drive::msg::Twist;
use onav_drive::run::run_with;
use onav_drive::stream::Velocity;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Context, Name, Node, NodeName, NodeOptions, Subscription};

const NETNS_ENV: &str = "ONAV_DRIVE_BENCH_NETNS";
const PACE: Duration = Duration::from_millis(2);
const WAIT: Duration = Duration::from_secs(5);

fn interfaces() -> Vec<String> {
    let dev = std::fs::read_to_string("/proc/self/net/dev").unwrap_or_default();
    let mut names: Vec<String> = dev
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next())
        .map(|n| n.trim().to_owned())
        .collect();
    names.sort();
    names
}

/// Re-executes this binary inside a loopback-only network namespace; returns its exit code.
fn reexec_in_netns() -> i32 {
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("cmd_latency: cannot find myself: {e}");
            return 1;
        }
    };
    let status = std::process::Command::new("unshare")
        .args([
            "-n",
            "--",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$@\"",
            "sh",
        ])
        .arg(exe)
        .args(std::env::args().skip(1))
        .env(NETNS_ENV, "1")
        .status();
    match status {
        Ok(s) => s.code().unwrap_or(1),
        Err(e) => {
            eprintln!(
                "cmd_latency: unshare -n failed ({e}); it needs util-linux, iproute2 and root"
            );
            1
        }
    }
}

struct Percentiles {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
    n: usize,
}

fn percentiles(samples_ns: &mut [u64]) -> Percentiles {
    samples_ns.sort_unstable();
    let at = |q: f64| -> f64 {
        if samples_ns.is_empty() {
            return f64::NAN;
        }
        let i = ((samples_ns.len() as f64 - 1.0) * q).round() as usize;
        samples_ns[i] as f64 * 1e-3
    };
    Percentiles {
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: at(1.0),
        n: samples_ns.len(),
    }
}

/// A ros2-client reader of Twist on `topic` (absolute ROS name), in its own participant's node.
fn twist_reader(node: &mut Node, topic: &str) -> Subscription<Twist> {
    let qos = qos_profile(onav_drive::config::Reliability::Reliable, 16);
    let name = Name::parse(topic).expect("topic name");
    let t = node
        .create_topic(&name, type_name(onav_drive::MessageType::Twist), &qos)
        .expect("topic");
    node.create_subscription::<Twist>(&t, Some(qos))
        .expect("subscription")
}

/// A thread asleep in a mio poll on `reader`; sends (receive time, v) per sample.
fn woken_reader(
    mut reader: Subscription<Twist>,
    stop: Arc<AtomicBool>,
) -> (mpsc::Receiver<(u64, f64)>, std::thread::JoinHandle<()>) {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        let mut poll = Poll::new().expect("poll");
        poll.registry()
            .register(&mut reader, Token(0), Interest::READABLE)
            .expect("register");
        let mut events = Events::with_capacity(4);
        while !stop.load(Ordering::Relaxed) {
            if poll
                .poll(&mut events, Some(Duration::from_millis(50)))
                .is_err()
            {
                continue;
            }
            while let Ok(Some((twist, _))) = reader.take() {
                let t = monotonic_ns();
                if tx.send((t, twist.linear.x)).is_err() {
                    return;
                }
            }
        }
    });
    (rx, handle)
}

/// Waits for the sample carrying `v` on `rx`; returns its receive time.
fn expect_v(rx: &mpsc::Receiver<(u64, f64)>, v: f64) -> Option<u64> {
    let deadline = Instant::now() + WAIT;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let (t, got) = rx.recv_timeout(left).ok()?;
        if got.to_bits() == v.to_bits() {
            return Some(t);
        }
    }
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    if std::env::var(NETNS_ENV).as_deref() != Ok("1") {
        std::process::exit(reexec_in_netns());
    }
    if interfaces() != ["lo"] {
        eprintln!(
            "cmd_latency: refusing to run DDS with interfaces {:?}",
            interfaces()
        );
        std::process::exit(1);
    }
    let mut args = std::env::args().skip(1);
    let mut rounds: usize = if full { 2000 } else { 30 };
    while let Some(a) = args.next() {
        if a == "--rounds" {
            rounds = args.next().and_then(|r| r.parse().ok()).unwrap_or(rounds);
        }
    }

    // iceoryx2: a bare service and the bus's polled path under one prefix, the bus's woken
    // path under another, the drive's own command service under a third.
    // Prefixes of this run's own (never the default `onav_`), their files removed at the end.
    let hop_prefix = OwnedPrefix::unique("benchhop");
    let woken_prefix = OwnedPrefix::unique("benchwoken");
    let drive_prefix = OwnedPrefix::unique("benchdrv");
    let hop_bus = Bus::open_with_prefix("bench-hop", &hop_prefix).expect("bus");
    let mut bus_pub = hop_bus.cmd_publisher().expect("publisher");
    let mut polled_sub = hop_bus.cmd_subscriber().expect("subscriber");
    let bare = hop_bus
        .node()
        .service_builder(&ServiceName::new("onav/bench/bare_hop").expect("name"))
        .publish_subscribe::<DriveCommand>()
        .open_or_create()
        .expect("bare service");
    let bare_pub = bare.publisher_builder().create().expect("bare publisher");
    let bare_sub = bare.subscriber_builder().create().expect("bare subscriber");
    let woken_bus = Bus::open_with_prefix("bench-woken", &woken_prefix).expect("bus");
    let mut woken_pub = woken_bus.cmd_publisher().expect("publisher");
    let drive_bus = Bus::open_with_prefix("bench-drive", &drive_prefix).expect("bus");
    let mut cmd_pub = drive_bus.cmd_publisher().expect("publisher");

    // The woken iceoryx2 reader: its own thread and node.
    let stop = Arc::new(AtomicBool::new(false));
    let (iox_tx, iox_rx) = mpsc::channel::<(u64, u64)>();
    let iox_thread = {
        let stop = Arc::clone(&stop);
        let prefix = woken_prefix.to_string();
        let (ready_tx, ready_rx) = mpsc::channel();
        let handle = std::thread::spawn(move || {
            let bus = Bus::open_with_prefix("bench-hop-woken", &prefix).expect("bus");
            let mut sub = bus.cmd_subscriber().expect("subscriber");
            let _ = ready_tx.send(());
            while !stop.load(Ordering::Relaxed) {
                if !sub.wait(Duration::from_millis(50)).unwrap_or(false) {
                    continue;
                }
                while let Ok(Some(c)) = sub.try_recv() {
                    let t = monotonic_ns();
                    if iox_tx.send((t, c.stamp_ns)).is_err() {
                        return;
                    }
                }
            }
        });
        ready_rx.recv_timeout(WAIT).expect("woken iceoryx2 reader");
        handle
    };

    // DDS: the drive's writer on a hop topic, the drive itself on rt/cmd_vel, and a reader
    // participant holding a polled and two woken ros2-client subscriptions.
    let hop_config = DriveConfig {
        enabled: true,
        topic: "bench_hop".into(),
        ..DriveConfig::default()
    };
    hop_config.validate().expect("config");
    let hop_writer = CmdVelPublisher::open(&hop_config).expect("DDS writer");
    let polled_topic = DriveConfig {
        topic: "bench_polled".into(),
        ..hop_config.clone()
    };
    let polled_writer = CmdVelPublisher::open(&polled_topic).expect("DDS writer");
    let drive_config = DriveConfig {
        enabled: true,
        accel_max: 1e9,
        angular_accel_max: 1e9,
        command_timeout_s: 10.0,
        ..DriveConfig::default()
    };
    let reader_context = Context::new().expect("DDS reader participant");
    let mut node = reader_context
        .new_node(
            NodeName::new("/", "onav_bench_peer").expect("node name"),
            NodeOptions::new(),
        )
        .expect("node");
    let polled_reader = twist_reader(&mut node, "/bench_polled");
    let (hop_rx, hop_thread) =
        woken_reader(twist_reader(&mut node, "/bench_hop"), Arc::clone(&stop));
    let (e2e_rx, e2e_thread) = woken_reader(twist_reader(&mut node, "/cmd_vel"), Arc::clone(&stop));

    let drive_stop = Arc::new(AtomicBool::new(false));
    let drive_thread = {
        let drive_stop = Arc::clone(&drive_stop);
        let prefix = drive_prefix.to_string();
        let (ready_tx, ready_rx) = mpsc::channel();
        let handle = std::thread::spawn(move || {
            let bus = Bus::open_with_prefix("bench-drive-loop", &prefix).expect("bus");
            let writer = CmdVelPublisher::open(&drive_config).expect("drive writer");
            run_with(&drive_config, &bus, &writer, &drive_stop, |_| {
                let _ = ready_tx.send(());
            })
            .expect("drive run")
        });
        ready_rx.recv_timeout(WAIT).expect("drive ready");
        handle
    };

    // Discovery: every DDS path must deliver before timing starts.
    let warm = Instant::now() + Duration::from_secs(20);
    let mut k = 0u64;
    let mut warmed = [false; 3];
    while warmed.iter().any(|w| !w) {
        assert!(
            Instant::now() < warm,
            "DDS discovery did not complete: {warmed:?}"
        );
        k += 1;
        let v = 1e-6 * k as f64;
        hop_writer
            .publish(Velocity { v, omega: 0.0 })
            .expect("write");
        polled_writer
            .publish(Velocity { v, omega: 0.0 })
            .expect("write");
        let mut c = DriveCommand::zero(DriveMode::Run);
        c.v = v;
        cmd_pub.publish(&mut c).expect("publish");
        std::thread::sleep(Duration::from_millis(20));
        warmed[0] |= hop_rx.try_iter().count() > 0;
        warmed[1] |= matches!(polled_reader.take(), Ok(Some(_)));
        while let Ok(Some(_)) = polled_reader.take() {}
        warmed[2] |= e2e_rx.try_iter().count() > 0;
    }
    let _ = iox_rx.try_iter().count();

    let mut iox_polled = Vec::with_capacity(rounds);
    let mut bus_polled = Vec::with_capacity(rounds);
    let mut iox_woken = Vec::with_capacity(rounds);
    let mut dds_polled = Vec::with_capacity(rounds);
    let mut dds_woken = Vec::with_capacity(rounds);
    let mut cmd_dds = Vec::with_capacity(rounds);
    let mut lost = 0usize;
    for i in 0..rounds {
        // A value per round that names it (and stays inside the platform limits).
        let v = 0.5 + (i % 1000) as f64 * 1e-4 + 1e-9;

        // Bare iceoryx2, polled: the same thread reads it at once.
        let c = DriveCommand::zero(DriveMode::Run);
        let t0 = monotonic_ns();
        bare_pub.send_copy(c).expect("send");
        loop {
            if let Ok(Some(_)) = bare_sub.receive() {
                iox_polled.push(monotonic_ns().saturating_sub(t0));
                break;
            }
            std::thread::yield_now();
        }
        std::thread::sleep(PACE);

        // The bus, polled.
        let mut c = DriveCommand::zero(DriveMode::Run);
        bus_pub.publish(&mut c).expect("publish");
        loop {
            if let Ok(Some(got)) = polled_sub.try_recv() {
                bus_polled.push(monotonic_ns().saturating_sub(got.stamp_ns));
                break;
            }
            std::thread::yield_now();
        }
        std::thread::sleep(PACE);

        // The bus, woken: the reader was asleep when it was sent.
        let mut c = DriveCommand::zero(DriveMode::Run);
        woken_pub.publish(&mut c).expect("publish");
        match iox_rx.recv_timeout(WAIT) {
            Ok((t, stamp)) => iox_woken.push(t.saturating_sub(stamp)),
            Err(_) => lost += 1,
        }
        std::thread::sleep(PACE);

        // DDS, polled.
        let t0 = monotonic_ns();
        polled_writer
            .publish(Velocity { v, omega: 0.0 })
            .expect("write");
        let deadline = Instant::now() + WAIT;
        loop {
            if let Ok(Some((twist, _))) = polled_reader.take() {
                if twist.linear.x.to_bits() == v.to_bits() {
                    dds_polled.push(monotonic_ns().saturating_sub(t0));
                    break;
                }
            }
            if Instant::now() > deadline {
                lost += 1;
                break;
            }
            // The poller yields between looks, so on a small machine the DDS threads that carry
            // the sample still get a core.
            std::thread::yield_now();
        }
        std::thread::sleep(PACE);

        // DDS, woken.
        let t0 = monotonic_ns();
        hop_writer
            .publish(Velocity { v, omega: 0.0 })
            .expect("write");
        match expect_v(&hop_rx, v) {
            Some(t) => dds_woken.push(t.saturating_sub(t0)),
            None => lost += 1,
        }
        std::thread::sleep(PACE);

        // onav/robot/cmd -> drive -> DDS, woken.
        let mut c = DriveCommand::zero(DriveMode::Run);
        c.v = v;
        cmd_pub.publish(&mut c).expect("publish");
        match expect_v(&e2e_rx, v) {
            Some(t) => cmd_dds.push(t.saturating_sub(c.stamp_ns)),
            None => lost += 1,
        }
        std::thread::sleep(PACE);
    }

    drive_stop.store(true, Ordering::SeqCst);
    let stats = drive_thread.join().expect("drive thread");
    stop.store(true, Ordering::SeqCst);
    let _ = iox_thread.join();
    let _ = hop_thread.join();
    let _ = e2e_thread.join();

    let rows = [
        ("iox2 polled", percentiles(&mut iox_polled)),
        ("bus polled", percentiles(&mut bus_polled)),
        ("bus woken", percentiles(&mut iox_woken)),
        ("dds polled", percentiles(&mut dds_polled)),
        ("dds woken", percentiles(&mut dds_woken)),
        ("cmd->dds woken", percentiles(&mut cmd_dds)),
    ];
    println!(
        "cmd_latency: {rounds} rounds{} in a loopback-only network namespace; microseconds",
        if full {
            ""
        } else {
            " (smoke run; pass --bench for the figures)"
        }
    );
    println!(
        "{:<16} {:>6} {:>9} {:>9} {:>9} {:>9}",
        "path", "n", "p50", "p99", "p99.9", "max"
    );
    for (name, p) in &rows {
        println!(
            "{:<16} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            name, p.n, p.p50, p.p99, p.p999, p.max
        );
    }
    let ratio = |a: &Percentiles, b: &Percentiles| (a.p50 / b.p50, a.p99 / b.p99);
    let polled = ratio(&rows[3].1, &rows[0].1);
    let bus = ratio(&rows[3].1, &rows[1].1);
    let woken = ratio(&rows[4].1, &rows[2].1);
    let e2e_woken = ratio(&rows[5].1, &rows[2].1);
    println!(
        "ratio dds polled / iox2 polled: p50 {:.1}x p99 {:.1}x (target >= 20x)",
        polled.0, polled.1
    );
    println!(
        "ratio dds polled / bus polled:  p50 {:.1}x p99 {:.1}x",
        bus.0, bus.1
    );
    println!(
        "ratio dds woken / bus woken:    p50 {:.1}x p99 {:.1}x",
        woken.0, woken.1
    );
    println!(
        "ratio cmd->dds / bus woken:     p50 {:.1}x p99 {:.1}x",
        e2e_woken.0, e2e_woken.1
    );
    println!("lost samples: {lost}; drive: {stats}");
    let json: Vec<String> = rows
        .iter()
        .map(|(name, p)| {
            format!(
                "\"{name}\":{{\"n\":{},\"p50_us\":{:.2},\"p99_us\":{:.2},\"p999_us\":{:.2},\"max_us\":{:.2}}}",
                p.n, p.p50, p.p99, p.p999, p.max
            )
        })
        .collect();
    println!(
        "cmd_latency json: {{{},\"ratio_polled_p50\":{:.2},\"ratio_polled_p99\":{:.2},\"ratio_woken_p50\":{:.2},\"ratio_woken_p99\":{:.2}}}",
        json.join(","),
        polled.0,
        polled.1,
        woken.0,
        woken.1
    );
    if lost > rounds / 10 {
        eprintln!("cmd_latency: {lost} samples lost");
        // exit skips destructors: the ports and prefixes go first.
        drop((hop_bus, woken_bus, drive_bus));
        drop((hop_prefix, woken_prefix, drive_prefix));
        std::process::exit(1);
    }
}
