//! Transport cost per message: one hop through `onav_bus::ipc` against a bare iceoryx2 0.10
//! publish-subscribe of the same payload with the same QoS, measured in the same run
//! (docs/targets.md: the stack within 1.2x of bare).
//!
//! Publisher and subscriber live in one thread of one process; one iteration is one message:
//! loan and write (copy in), send, receive. Each side runs under its own unique iceoryx2 prefix,
//! so the two never share a service (nor meet another run's).
//!
//! Variants, for [`MocapFrame`] (32 bodies, the big payload) and [`DriveCommand`] (the small
//! one):
//! - `stack`: [`Publisher::publish`] (seq, stamp, send, event notify) then
//!   [`Subscriber::try_recv`] (receive, copy out, seq-gap accounting);
//! - `stack_latest`: the same with [`Subscriber::latest`] (the loop's newest-frame read: it
//!   receives until the buffer is empty, so one more empty receive per message);
//! - `bare`: `loan_uninit` + `write_payload` + `send`, then `receive` and a read of the sample in
//!   place;
//! - `bare_notify`: `bare` plus one event notify after each send to a listener that is never
//!   drained, as the stack's subscriber in this bench never drains its own: the like-for-like
//!   baseline for the stack's wake-up service;
//! - `bare_notify_copy`: `bare_notify` plus copying the payload out of the sample, as
//!   [`Subscriber::try_recv`] returns it by value: the stack's work done by hand;
//! - `stack_loan` / `bare_loan`: the zero-copy contract (ingest's path to the loop and the
//!   logger): [`Publisher::loan`], the message written in place, `Loan::send` (seq, stamp,
//!   send, notify), [`Subscriber::try_recv_ref`] reading the sample in place; against bare
//!   iceoryx2's own `loan` (default-initialised, as the stack's), the same write, send, notify,
//!   receive and read in place. The figure of issue 13: within 1.1x;
//! - `stack_latest20` / `bare_latest20`: bursts of 20 messages then one read of the newest
//!   (a 100 Hz loop reading a 2 kHz mocap stream): the stack's [`Subscriber::latest`] against a
//!   bare drain that copies out only the newest sample (both with the notify), per message.
//!
//! At the end the medians are read back from criterion's `estimates.json` and the ratios
//! stack/bare, stack/bare_notify, stack/bare_notify_copy and stack_latest20/bare_latest20
//! printed per payload. Then a paired phase runs every variant in turn, 41 rounds of 20,000
//! messages with the order rotating, and reports the median of the same-round ratios: on a
//! shared 2-core VM whose load changes between criterion's (sequential) benchmarks, that is
//! the steadier figure. Both go to `target/criterion/bus_hop_ratio.json`. These are figures,
//! not assertions.
//!
//! Run: `cargo bench -p onav --bench bus_hop -- --warm-up-time 1 --measurement-time 5`.

#[path = "support/ratio.rs"]
mod ratio;

use std::hint::black_box;
use std::time::{Duration, Instant, SystemTime};

use criterion::{BenchmarkId, Criterion};
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use onav_bus::ipc::{Bus, IpcService, Payload, Publisher, Subscriber};
use onav_bus::prefix::OwnedPrefix;
use onav_bus::{Body, DriveCommand, DriveMode, MocapFrame, MAX_BODIES};
use serde_json::json;

/// The group every bus_hop benchmark belongs to (its directory under `target/criterion`).
const GROUP: &str = "bus_hop";

/// A frame with every one of its 32 slots holding a tracked body.
fn full_frame() -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    for i in 0..MAX_BODIES {
        let x = i as f64 * 0.25;
        frame.push(Body::tracked(
            i as u32,
            &format!("body_{i:02}"),
            [x, -x, 0.9],
            [1.0, 0.0, 0.0, 0.0],
        ));
    }
    frame.frame_number = 1;
    frame
}

/// A running command, as the loop sends at every tick.
fn command() -> DriveCommand {
    let mut cmd = DriveCommand::zero(DriveMode::Run);
    cmd.v = 0.5;
    cmd.omega = -0.1;
    cmd
}

/// A prefix no other process of the host uses: the bench, the side and the process id (never
/// under the default `onav_`, which a real stack on the host uses).
fn unique_prefix(side: &str) -> String {
    format!("onavbench_{side}_{}_", std::process::id())
}

/// The stack's ports, opened through `onav_bus::ipc` as every onav process opens them.
struct Stack<T: Payload> {
    publisher: Publisher<T>,
    subscriber: Subscriber<T>,
    _bus: Bus,
}

impl<T: Payload> Stack<T> {
    fn open(node: &str) -> Stack<T> {
        let bus = Bus::open_with_prefix(node, &unique_prefix("stack")).expect("open the stack bus");
        let publisher = bus.publisher::<T>().expect("stack publisher");
        let subscriber = bus.subscriber::<T>().expect("stack subscriber");
        Stack {
            publisher,
            subscriber,
            _bus: bus,
        }
    }
}

/// A bare iceoryx2 publish-subscribe service (and an event service beside it), set up by hand
/// with the QoS `onav_bus::ipc` gives the same payload.
struct Bare<T: Payload> {
    publisher: iceoryx2::port::publisher::Publisher<IpcService, T, ()>,
    subscriber: iceoryx2::port::subscriber::Subscriber<IpcService, T, ()>,
    notifier: Notifier<IpcService>,
    _listener: Listener<IpcService>,
    _node: Node<IpcService>,
}

impl<T: Payload> Bare<T> {
    fn open(node_name: &str) -> Bare<T> {
        // The same configuration ipc.rs builds: defaults, the prefix, dead-node cleanup.
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(unique_prefix("bare").as_bytes()).expect("valid bare prefix");
        config.global.node.cleanup_dead_nodes_on_creation = true;
        config.global.node.cleanup_dead_nodes_on_destruction = true;
        config.global.service.cleanup_dead_nodes_on_open = true;
        let node = NodeBuilder::new()
            .name(&NodeName::new(node_name).expect("valid node name"))
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<IpcService>()
            .expect("bare node");
        let qos = T::QOS;
        let service = node
            .service_builder(&ServiceName::new(T::SERVICE).expect("valid service name"))
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(qos.buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(qos.history)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .expect("bare service");
        let publisher = service
            .publisher_builder()
            .create()
            .expect("bare publisher");
        let subscriber = service
            .subscriber_builder()
            .buffer_size(qos.buffer)
            .create()
            .expect("bare subscriber");
        let event_name = format!("{}/event", T::SERVICE);
        let event = node
            .service_builder(&ServiceName::new(&event_name).expect("valid event name"))
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .expect("bare event service");
        let notifier = event.notifier_builder().create().expect("bare notifier");
        let listener = event.listener_builder().create().expect("bare listener");
        Bare {
            publisher,
            subscriber,
            notifier,
            _listener: listener,
            _node: node,
        }
    }

    /// Loan, write (one copy of the payload, straight into the loaned sample), send.
    #[inline(always)]
    fn send(&self, value: &T) {
        let mut sample = self.publisher.loan_uninit().expect("bare loan");
        sample.payload_mut().write(*value);
        // SAFETY: the line above initialised the whole payload (the sample has no user header).
        let sample = unsafe { sample.assume_init() };
        sample.send().expect("bare send");
    }

    /// The zero-copy contract by hand: iceoryx2's own `loan` (the sample default-initialised,
    /// as `onav_bus`'s `Publisher::loan`), the message written in place, send, notify.
    #[inline(always)]
    fn send_loaned(&self, value: &T)
    where
        T: Default,
    {
        let mut sample = self.publisher.loan().expect("bare loan");
        *sample.payload_mut() = *value;
        sample.send().expect("bare send");
        let _ = self.notifier.notify();
    }

    /// Receives the sample just sent and reads its seq in place (zero copy).
    #[inline(always)]
    fn receive_in_place(&self) -> u64 {
        let sample = self
            .subscriber
            .receive()
            .expect("bare receive")
            .expect("a sample is pending");
        sample.payload().seq()
    }

    /// Receives every pending sample and copies out only the newest.
    #[inline(always)]
    fn receive_newest_copy(&self) -> Option<T> {
        let mut newest = None;
        // At most two samples borrowed at once (the newest so far and the next), as the QoS
        // allows.
        while let Some(sample) = self.subscriber.receive().expect("bare receive") {
            newest = Some(sample);
        }
        newest.map(|sample| *sample.payload())
    }

    /// Receives the sample just sent and copies it out.
    #[inline(always)]
    fn receive_copy(&self) -> T {
        let sample = self
            .subscriber
            .receive()
            .expect("bare receive")
            .expect("a sample is pending");
        *sample.payload()
    }
}

/// Messages per burst of the `*_latest20` variants: a 2 kHz mocap stream read by a 100 Hz loop.
const BURST: u64 = 20;

/// The variants, by name; each times `iters` messages (one message = one loop pass below).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Variant {
    Stack,
    StackLatest,
    StackLatest20,
    Bare,
    BareNotify,
    BareNotifyCopy,
    BareLatest20,
    StackLoan,
    BareLoan,
}

impl Variant {
    const ALL: [Variant; 9] = [
        Variant::Stack,
        Variant::StackLatest,
        Variant::StackLatest20,
        Variant::Bare,
        Variant::BareNotify,
        Variant::BareNotifyCopy,
        Variant::BareLatest20,
        Variant::StackLoan,
        Variant::BareLoan,
    ];

    fn name(self) -> &'static str {
        match self {
            Variant::Stack => "stack",
            Variant::StackLatest => "stack_latest",
            Variant::StackLatest20 => "stack_latest20",
            Variant::Bare => "bare",
            Variant::BareNotify => "bare_notify",
            Variant::BareNotifyCopy => "bare_notify_copy",
            Variant::BareLatest20 => "bare_latest20",
            Variant::StackLoan => "stack_loan",
            Variant::BareLoan => "bare_loan",
        }
    }
}

/// Both sides of one payload type, open at once, and the message they send.
struct Hop<T: Payload + Default> {
    stack: Stack<T>,
    bare: Bare<T>,
    msg: T,
    bare_seq: u64,
}

impl<T: Payload + Default> Hop<T> {
    fn open(value: T) -> Hop<T> {
        Hop {
            stack: Stack::open("bench_stack"),
            bare: Bare::open("bench_bare"),
            msg: value,
            bare_seq: 0,
        }
    }

    /// Numbers the next message bare sends (as any user would).
    #[inline(always)]
    fn next_bare(&mut self) {
        self.msg.set_seq(self.bare_seq);
        self.bare_seq += 1;
    }

    /// Times `iters` messages of `variant` (for the `*_latest20` ones, `iters` is rounded up
    /// to whole bursts of [`BURST`] messages and the time scaled back to `iters`).
    fn run(&mut self, variant: Variant, iters: u64) -> Duration {
        let start = Instant::now();
        match variant {
            Variant::Stack => {
                for _ in 0..iters {
                    self.stack
                        .publisher
                        .publish(&mut self.msg)
                        .expect("stack publish");
                    let value = self.stack.subscriber.try_recv().expect("stack receive");
                    black_box(&value);
                }
            }
            Variant::StackLatest => {
                for _ in 0..iters {
                    self.stack
                        .publisher
                        .publish(&mut self.msg)
                        .expect("stack publish");
                    let value = self.stack.subscriber.latest().expect("stack receive");
                    black_box(&value);
                }
            }
            Variant::StackLatest20 => {
                for _ in 0..iters.div_ceil(BURST) {
                    for _ in 0..BURST {
                        self.stack
                            .publisher
                            .publish(&mut self.msg)
                            .expect("stack publish");
                    }
                    let value = self.stack.subscriber.latest().expect("stack receive");
                    black_box(&value);
                }
            }
            Variant::Bare => {
                for _ in 0..iters {
                    self.next_bare();
                    self.bare.send(&self.msg);
                    black_box(self.bare.receive_in_place());
                }
            }
            Variant::BareNotify => {
                for _ in 0..iters {
                    self.next_bare();
                    self.bare.send(&self.msg);
                    let _ = self.bare.notifier.notify();
                    black_box(self.bare.receive_in_place());
                }
            }
            Variant::BareNotifyCopy => {
                for _ in 0..iters {
                    self.next_bare();
                    self.bare.send(&self.msg);
                    let _ = self.bare.notifier.notify();
                    let value = self.bare.receive_copy();
                    black_box(&value);
                }
            }
            Variant::StackLoan => {
                for _ in 0..iters {
                    let mut loan = self.stack.publisher.loan().expect("stack loan");
                    *loan = self.msg;
                    loan.send().expect("stack send");
                    let sample = self
                        .stack
                        .subscriber
                        .try_recv_ref()
                        .expect("stack receive")
                        .expect("a sample is pending");
                    black_box(sample.seq());
                }
            }
            Variant::BareLoan => {
                for _ in 0..iters {
                    self.next_bare();
                    self.bare.send_loaned(&self.msg);
                    black_box(self.bare.receive_in_place());
                }
            }
            Variant::BareLatest20 => {
                for _ in 0..iters.div_ceil(BURST) {
                    for _ in 0..BURST {
                        self.next_bare();
                        self.bare.send(&self.msg);
                        let _ = self.bare.notifier.notify();
                    }
                    let value = self.bare.receive_newest_copy();
                    black_box(&value);
                }
            }
        }
        let elapsed = start.elapsed();
        if matches!(variant, Variant::StackLatest20 | Variant::BareLatest20) {
            let sent = iters.div_ceil(BURST) * BURST;
            return elapsed.mul_f64(iters as f64 / sent as f64);
        }
        elapsed
    }
}

/// Benchmarks every variant for one payload type, under `bus_hop/<variant>/<label>`.
fn bench_payload<T: Payload + Default>(c: &mut Criterion, hop: &mut Hop<T>, label: &str) {
    let mut group = c.benchmark_group(GROUP);
    for variant in Variant::ALL {
        group.bench_function(BenchmarkId::new(variant.name(), label), |b| {
            b.iter_custom(|iters| hop.run(variant, iters))
        });
    }
    group.finish();
    assert_eq!(hop.stack.subscriber.gaps(), 0, "the stack lost samples");
}

/// Rounds of the paired phase.
const PAIRED_ROUNDS: usize = 41;
/// Messages per variant per paired round (some ms each).
const PAIRED_MESSAGES: u64 = 20_000;

/// The median of `values` (sorted in place).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// One variant's figures from the paired phase.
#[derive(Clone, Copy)]
struct PairedFigure {
    variant: Variant,
    /// Median ns per message.
    ns: f64,
    /// Median of the same-round ratios to `bare`.
    over_bare: f64,
    /// Median of the same-round ratios to `bare_notify`.
    over_notify: f64,
}

/// Every variant in turn, [`PAIRED_ROUNDS`] times (the order rotating each round), so that
/// load changes on a shared machine hit all alike. Returns per variant the median ns per
/// message and, against `bare` and `bare_notify`, the median of the same-round ratios.
fn paired<T: Payload + Default>(hop: &mut Hop<T>) -> Vec<PairedFigure> {
    let n = Variant::ALL.len();
    for variant in Variant::ALL {
        hop.run(variant, PAIRED_MESSAGES);
    }
    let mut ns = vec![Vec::new(); n];
    let mut over_bare = vec![Vec::new(); n];
    let mut over_notify = vec![Vec::new(); n];
    for round in 0..PAIRED_ROUNDS {
        let mut this = vec![0.0; n];
        for k in 0..n {
            let i = (k + round) % n;
            let d = hop.run(Variant::ALL[i], PAIRED_MESSAGES);
            this[i] = d.as_nanos() as f64 / PAIRED_MESSAGES as f64;
        }
        let bare = this[Variant::ALL
            .iter()
            .position(|v| *v == Variant::Bare)
            .unwrap_or(0)];
        let notify = this[Variant::ALL
            .iter()
            .position(|v| *v == Variant::BareNotify)
            .unwrap_or(0)];
        for i in 0..n {
            ns[i].push(this[i]);
            over_bare[i].push(this[i] / bare);
            over_notify[i].push(this[i] / notify);
        }
    }
    (0..n)
        .map(|i| PairedFigure {
            variant: Variant::ALL[i],
            ns: median(&mut ns[i]),
            over_bare: median(&mut over_bare[i]),
            over_notify: median(&mut over_notify[i]),
        })
        .collect()
}

/// `a / b` when both were measured.
fn ratio_of(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    Some(a? / b?)
}

/// The comparisons reported: (name, numerator, denominator).
const COMPARISONS: [(&str, Variant, Variant); 5] = [
    (
        "stack_loan_over_bare_loan",
        Variant::StackLoan,
        Variant::BareLoan,
    ),
    ("stack_over_bare", Variant::Stack, Variant::Bare),
    (
        "stack_over_bare_notify",
        Variant::Stack,
        Variant::BareNotify,
    ),
    (
        "stack_over_bare_notify_copy",
        Variant::Stack,
        Variant::BareNotifyCopy,
    ),
    (
        "stack_latest20_over_bare_latest20",
        Variant::StackLatest20,
        Variant::BareLatest20,
    ),
];

/// Prints the ratios per payload (criterion medians, then the paired rounds) and writes
/// `bus_hop_ratio.json`.
fn report(since: SystemTime, payloads: &[(&str, Vec<PairedFigure>)]) {
    let mut out = serde_json::Map::new();
    for (label, paired) in payloads {
        let median = |v: Variant| ratio::median_ns(&format!("{GROUP}/{}/{label}", v.name()), since);
        let fmt_ns = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.0} ns"));
        let mut medians = serde_json::Map::new();
        for v in Variant::ALL {
            medians.insert(v.name().to_owned(), json!(median(v)));
        }
        let mut ratios = serde_json::Map::new();
        for (name, a, b) in COMPARISONS {
            let r = ratio_of(median(a), median(b));
            ratios.insert(name.to_owned(), json!(r));
            let what = if b == Variant::Bare {
                String::new()
            } else {
                format!(" {} vs {}", a.name(), b.name())
            };
            match r {
                Some(r) => println!(
                    "bus_hop ratio {label}{what}: {r:.2}x ({} {}, {} {})",
                    a.name(),
                    fmt_ns(median(a)),
                    b.name(),
                    fmt_ns(median(b))
                ),
                None => {
                    println!("bus_hop ratio {label}{what}: not measured by criterion in this run")
                }
            }
        }
        let find = |v: Variant| paired.iter().find(|p| p.variant == v).copied();
        let mut paired_ns = serde_json::Map::new();
        let mut paired_ratios = serde_json::Map::new();
        for p in paired {
            paired_ns.insert(p.variant.name().to_owned(), json!(p.ns));
        }
        for (name, a, b) in COMPARISONS {
            let (Some(pa), Some(pb)) = (find(a), find(b)) else {
                continue;
            };
            // Same-round ratios are kept against bare and bare_notify; others from medians.
            let r = match b {
                Variant::Bare => pa.over_bare,
                Variant::BareNotify => pa.over_notify,
                _ => pa.ns / pb.ns,
            };
            paired_ratios.insert(name.to_owned(), json!(r));
            println!(
                "bus_hop paired ratio {label} {} vs {}: {r:.2}x ({:.0} ns, {:.0} ns; {PAIRED_ROUNDS} rounds of {PAIRED_MESSAGES})",
                a.name(),
                b.name(),
                pa.ns,
                pb.ns
            );
        }
        out.insert(
            (*label).to_owned(),
            json!({
                "criterion": { "median_ns": medians, "ratios": ratios },
                "paired": {
                    "rounds": PAIRED_ROUNDS,
                    "messages_per_round": PAIRED_MESSAGES,
                    "median_ns": paired_ns,
                    "ratios": paired_ratios,
                },
                "target": 1.2,
            }),
        );
    }
    ratio::write_report(
        "bus_hop_ratio",
        &json!({
            "bench": GROUP,
            "what": "ns per message (loan/copy in, send, receive), one thread, one process",
            "payloads": out,
        }),
    );
}

fn main() {
    // Both sides' iceoryx2 files go when main returns (declared first: dropped last).
    let _stack_files = OwnedPrefix::new(unique_prefix("stack"));
    let _bare_files = OwnedPrefix::new(unique_prefix("bare"));
    let since = SystemTime::now() - Duration::from_secs(1);
    let mut c = Criterion::default().configure_from_args();
    let mut frames = Hop::open(full_frame());
    let mut commands = Hop::open(command());
    bench_payload(&mut c, &mut frames, "MocapFrame");
    bench_payload(&mut c, &mut commands, "DriveCommand");
    c.final_summary();
    let ids: Vec<String> = ["MocapFrame", "DriveCommand"]
        .iter()
        .flat_map(|p| Variant::ALL.map(|v| format!("{GROUP}/{}/{p}", v.name())))
        .collect();
    if ratio::measuring() && ratio::any_measured(&ids, since) {
        let payloads = [
            ("MocapFrame", paired(&mut frames)),
            ("DriveCommand", paired(&mut commands)),
        ];
        report(since, &payloads);
    }
}
