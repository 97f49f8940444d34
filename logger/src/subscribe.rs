//! Every payload channel's subscriber, for the processes that take the whole bus (the logger
//! and the live viewer): open them, wait until any has something, take everything pending,
//! count the gaps. A payload channel added to the bus is added here, once, for both.

use std::time::Duration;

use onav_bus::ipc::{Bus, BusError, CallbackProgression, IpcService, Subscriber, WaitSet};
use onav_bus::Payload;

use crate::schema::{Channel, Sample};

/// The wait on the bus failed (a WaitSet error, as text: iceoryx2's error types differ per
/// call).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct WaitFailed(pub String);

/// One subscriber per payload channel, in [`Channel::PAYLOADS`] order.
pub struct PayloadSubscribers {
    mocap: Subscriber<onav_bus::MocapFrame>,
    cmd: Subscriber<onav_bus::DriveCommand>,
    sent: Subscriber<onav_bus::SentCommand>,
    state: Subscriber<onav_bus::NavState>,
    timing: Subscriber<onav_bus::TickTiming>,
    events: Subscriber<onav_bus::TrialEvent>,
}

/// Takes every pending sample of one subscriber: each read in place in shared memory and
/// copied once, into the [`Sample`] handed to `take` (a subscriber may borrow only two samples
/// at once, and a borrowed sample cannot cross threads, so it goes back to its publisher here).
fn drain_one<T: Payload>(
    sub: &mut Subscriber<T>,
    wrap: fn(T) -> Sample,
    take: &mut impl FnMut(Sample),
) -> Result<(), BusError> {
    sub.take_notifications()?;
    while let Some(received) = sub.try_recv_ref()? {
        let sample = wrap(*received);
        drop(received);
        take(sample);
    }
    Ok(())
}

impl PayloadSubscribers {
    /// Opens a subscriber on every payload service of `bus`.
    pub fn open(bus: &Bus) -> Result<PayloadSubscribers, BusError> {
        Ok(PayloadSubscribers {
            mocap: bus.mocap_subscriber()?,
            cmd: bus.cmd_subscriber()?,
            sent: bus.sent_subscriber()?,
            state: bus.state_subscriber()?,
            timing: bus.timing_subscriber()?,
            events: bus.events_subscriber()?,
        })
    }

    /// Sleeps on `ws` until any subscriber's publisher notifies, or `timeout`. The guards
    /// borrow the listeners only for the wait; notifications that arrive before the next wait
    /// stay pending on the listener and wake it at once.
    pub fn wait(&self, ws: &WaitSet<IpcService>, timeout: Duration) -> Result<(), WaitFailed> {
        let failed = |e: &dyn std::fmt::Display| WaitFailed(e.to_string());
        let _guards = [
            ws.attach_notification(self.mocap.listener())
                .map_err(|e| failed(&e))?,
            ws.attach_notification(self.cmd.listener())
                .map_err(|e| failed(&e))?,
            ws.attach_notification(self.sent.listener())
                .map_err(|e| failed(&e))?,
            ws.attach_notification(self.state.listener())
                .map_err(|e| failed(&e))?,
            ws.attach_notification(self.timing.listener())
                .map_err(|e| failed(&e))?,
            ws.attach_notification(self.events.listener())
                .map_err(|e| failed(&e))?,
        ];
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| failed(&e))?;
        Ok(())
    }

    /// Takes every pending sample of every channel (channel by channel), each handed to `take`.
    pub fn drain(&mut self, mut take: impl FnMut(Sample)) -> Result<(), BusError> {
        drain_one(&mut self.mocap, Sample::Mocap, &mut take)?;
        drain_one(&mut self.cmd, Sample::Cmd, &mut take)?;
        drain_one(&mut self.sent, Sample::Sent, &mut take)?;
        drain_one(&mut self.state, Sample::State, &mut take)?;
        drain_one(&mut self.timing, Sample::Timing, &mut take)?;
        drain_one(&mut self.events, Sample::Event, &mut take)?;
        Ok(())
    }

    /// The seq gaps each subscriber counted (samples lost before they were taken), per channel
    /// ([`Channel::index`]; 0 for the derived channels).
    pub fn gaps(&self) -> [u64; Channel::COUNT] {
        let mut g = [0; Channel::COUNT];
        g[Channel::MocapFrames.index()] = self.mocap.gaps();
        g[Channel::RobotCmd.index()] = self.cmd.gaps();
        g[Channel::RobotSent.index()] = self.sent.gaps();
        g[Channel::ControlState.index()] = self.state.gaps();
        g[Channel::ControlTiming.index()] = self.timing.gaps();
        g[Channel::TrialEvents.index()] = self.events.gaps();
        g
    }
}
