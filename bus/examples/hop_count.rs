//! Runs N bus hops of one variant (publisher and subscriber in this thread), for instruction
//! counts under callgrind, the repeatable figure on a noisy VM:
//! `valgrind --tool=callgrind --toggle-collect='hop_count::hops*'
//! target/release/examples/hop_count stack mocap 10000` counts the hops alone (no setup);
//! the total divided by 10000 is the variant's instructions per message.
//!
//! Variants (as in `benches/bus_hop.rs`): `stack` (publish + `try_recv`), `stack_into`
//! (publish + `try_recv_into`), `stack_latest` (publish + `latest`), `stack_latest_into`
//! (publish + `latest_into`), `stack_latest20` / `stack_latest20_into` (20 publishes, one
//! `latest` / `latest_into`), `bare` (loan, write, send, receive, read seq in place),
//! `bare_notify` (plus one event notify), `bare_notify_copy` (plus copying the payload out),
//! `bare_contract` (`bare_notify_copy` plus the publish stamp: by hand, everything the bus
//! contract asks of a hop), `bare_latest20` (20 sends with notify, then a drain keeping the
//! newest sample, copied out once), `stack_loan` (`Publisher::loan`, the message written in
//! place, `Loan::send`, `try_recv_ref` reading seq in place: the zero-copy contract) and
//! `bare_loan` (iceoryx2's own `loan`, the same write, send, notify, receive, seq read in
//! place). Payloads: `mocap` (32 bodies) or `cmd`. It also prints the
//! wall-clock ns per message (a noisy figure on a shared VM; compare variants run back to
//! back).

use std::hint::black_box;
use std::time::Instant;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use onav_bus::ipc::{Bus, IpcService, Payload, Publisher, Subscriber};
use onav_bus::{Body, DriveCommand, DriveMode, MocapFrame, MAX_BODIES};

/// Messages per burst of the `*latest20*` variants.
const BURST: u64 = 20;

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

/// A running command.
fn command() -> DriveCommand {
    let mut cmd = DriveCommand::zero(DriveMode::Run);
    cmd.v = 0.5;
    cmd.omega = -0.1;
    cmd
}

/// A prefix no other process of the host uses, of the same length in every run (iceoryx2
/// formats names on its send path, so a longer name would cost more instructions).
fn unique_prefix(side: &str) -> String {
    format!("onav_hopcount_{side:_<5}_{:010}_", std::process::id())
}

/// Bare iceoryx2 ports with the QoS `onav_bus::ipc` gives the payload.
struct Bare<T: Payload> {
    publisher: iceoryx2::port::publisher::Publisher<IpcService, T, ()>,
    subscriber: iceoryx2::port::subscriber::Subscriber<IpcService, T, ()>,
    notifier: Notifier<IpcService>,
    _listener: Listener<IpcService>,
    _node: Node<IpcService>,
}

impl<T: Payload> Bare<T> {
    fn open() -> Result<Bare<T>, Box<dyn std::error::Error>> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(unique_prefix("bare").as_bytes())?;
        config.global.node.cleanup_dead_nodes_on_creation = true;
        config.global.node.cleanup_dead_nodes_on_destruction = true;
        config.global.service.cleanup_dead_nodes_on_open = true;
        let node = NodeBuilder::new()
            .name(&NodeName::new("hop_count_bare")?)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<IpcService>()?;
        let qos = T::QOS;
        let service = node
            .service_builder(&ServiceName::new(T::SERVICE)?)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(qos.buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(qos.history)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()?;
        let publisher = service.publisher_builder().create()?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(qos.buffer)
            .create()?;
        let event = node
            .service_builder(&ServiceName::new(&format!("{}/event", T::SERVICE))?)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()?;
        let notifier = event.notifier_builder().create()?;
        let listener = event.listener_builder().create()?;
        Ok(Bare {
            publisher,
            subscriber,
            notifier,
            _listener: listener,
            _node: node,
        })
    }

    fn send(&self, value: &T) -> Result<(), Box<dyn std::error::Error>> {
        let mut sample = self.publisher.loan_uninit()?;
        sample.payload_mut().write(*value);
        // SAFETY: the line above initialised the whole payload (the sample has no user header).
        let sample = unsafe { sample.assume_init() };
        sample.send()?;
        Ok(())
    }
}

/// Opens both sides, runs `n` messages of `variant` with payload `msg`, reports.
fn run<T: Payload + Default>(
    variant: &str,
    n: u64,
    msg: T,
) -> Result<(), Box<dyn std::error::Error>> {
    let bus = Bus::open_with_prefix("hop_count_stack", &unique_prefix("stack"))?;
    let mut publisher: Publisher<T> = bus.publisher()?;
    let mut subscriber: Subscriber<T> = bus.subscriber()?;
    let bare = Bare::<T>::open()?;
    let start = Instant::now();
    hops(variant, n, msg, &mut publisher, &mut subscriber, &bare)?;
    let elapsed = start.elapsed();
    if subscriber.gaps() != 0 {
        return Err(format!("the stack lost {} samples", subscriber.gaps()).into());
    }
    println!(
        "{variant}: {n} messages, {:.1} ns per message (wall clock; {} received by the stack)",
        elapsed.as_nanos() as f64 / n.max(1) as f64,
        subscriber.received()
    );
    Ok(())
}

/// The measured part: `n` messages of `variant` and nothing else (callgrind's
/// `--toggle-collect='hop_count::hops*'` counts this function alone).
#[inline(never)]
fn hops<T: Payload + Default>(
    variant: &str,
    n: u64,
    mut msg: T,
    publisher: &mut Publisher<T>,
    subscriber: &mut Subscriber<T>,
    bare: &Bare<T>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut into = msg;
    let mut bare_seq = 0u64;
    let mut bare_next = |msg: &mut T| {
        msg.set_seq(bare_seq);
        bare_seq += 1;
    };
    match variant {
        "stack" => {
            for _ in 0..n {
                publisher.publish(&mut msg)?;
                black_box(&subscriber.try_recv()?);
            }
        }
        "stack_into" => {
            for _ in 0..n {
                publisher.publish(&mut msg)?;
                black_box(subscriber.try_recv_into(&mut into)?);
                black_box(&into);
            }
        }
        "stack_latest" => {
            for _ in 0..n {
                publisher.publish(&mut msg)?;
                black_box(&subscriber.latest()?);
            }
        }
        "stack_latest_into" => {
            for _ in 0..n {
                publisher.publish(&mut msg)?;
                black_box(subscriber.latest_into(&mut into)?);
                black_box(&into);
            }
        }
        "stack_latest20" => {
            for _ in 0..n.div_ceil(BURST) {
                for _ in 0..BURST {
                    publisher.publish(&mut msg)?;
                }
                black_box(&subscriber.latest()?);
            }
        }
        "stack_latest20_into" => {
            for _ in 0..n.div_ceil(BURST) {
                for _ in 0..BURST {
                    publisher.publish(&mut msg)?;
                }
                black_box(subscriber.latest_into(&mut into)?);
                black_box(&into);
            }
        }
        "bare" => {
            for _ in 0..n {
                bare_next(&mut msg);
                bare.send(&msg)?;
                if let Some(sample) = bare.subscriber.receive()? {
                    black_box(sample.payload().seq());
                }
            }
        }
        "bare_notify" => {
            for _ in 0..n {
                bare_next(&mut msg);
                bare.send(&msg)?;
                let _ = bare.notifier.notify();
                if let Some(sample) = bare.subscriber.receive()? {
                    black_box(sample.payload().seq());
                }
            }
        }
        "bare_notify_copy" => {
            for _ in 0..n {
                bare_next(&mut msg);
                bare.send(&msg)?;
                let _ = bare.notifier.notify();
                if let Some(sample) = bare.subscriber.receive()? {
                    let value: T = *sample.payload();
                    black_box(&value);
                }
            }
        }
        "bare_contract" => {
            for _ in 0..n {
                bare_next(&mut msg);
                msg.set_stamp_ns(onav_bus::monotonic_ns());
                bare.send(&msg)?;
                let _ = bare.notifier.notify();
                if let Some(sample) = bare.subscriber.receive()? {
                    let value: T = *sample.payload();
                    black_box(&value);
                }
            }
        }
        "stack_loan" => {
            for _ in 0..n {
                let mut loan = publisher.loan()?;
                *loan = msg;
                loan.send()?;
                if let Some(sample) = subscriber.try_recv_ref()? {
                    black_box(sample.seq());
                }
            }
        }
        "bare_loan" => {
            for _ in 0..n {
                bare_next(&mut msg);
                let mut sample = bare.publisher.loan()?;
                *sample.payload_mut() = msg;
                sample.send()?;
                let _ = bare.notifier.notify();
                if let Some(sample) = bare.subscriber.receive()? {
                    black_box(sample.payload().seq());
                }
            }
        }
        "bare_latest20" => {
            for _ in 0..n.div_ceil(BURST) {
                for _ in 0..BURST {
                    bare_next(&mut msg);
                    bare.send(&msg)?;
                    let _ = bare.notifier.notify();
                }
                let mut newest = None;
                while let Some(sample) = bare.subscriber.receive()? {
                    newest = Some(sample);
                }
                let value: Option<T> = newest.map(|sample| *sample.payload());
                black_box(&value);
            }
        }
        other => return Err(format!("unknown variant {other:?}").into()),
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: hop_count VARIANT (mocap|cmd) N";
    let variant = args.get(1).ok_or(usage)?;
    let payload = args.get(2).ok_or(usage)?;
    let n: u64 = args.get(3).ok_or(usage)?.parse()?;
    match payload.as_str() {
        "mocap" => run(variant, n, full_frame()),
        "cmd" => run(variant, n, command()),
        other => Err(format!("unknown payload {other:?}; {usage}").into()),
    }
}
