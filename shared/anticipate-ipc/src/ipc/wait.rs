//! Waiting: what a stage's runner sees of its ports (`Input`, `Output`),
//! what a wait loop can sleep on (`Wakeable`), and the loop itself.

use super::replay::Resend;
use super::{ConnectError, Inbox, Ipc2, Outbox, Payload, ReadPosition, SignalInbox, TransferError};
use super::{orphaned, pending_signal};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// Longest a wait lasts before the loop checks that its parent still lives
/// (and, for a wait without a timeout, looks at its inputs once more).
const WATCHDOG: Duration = Duration::from_millis(250);

/// A stage's input, as the stage runner sees it.
pub trait Input {
    /// Connects to the topic's publishers now (see `Inbox::connect`).
    fn reconnect(&self) -> Result<(), ConnectError>;
    /// See `Inbox::await_publisher`.
    fn await_publisher(&self, timeout: Duration) -> Result<(), ConnectError>;
    /// See `Inbox::position`.
    fn position(&self) -> ReadPosition;
    /// See `Inbox::resume_at`.
    fn resume_at(&self, p: ReadPosition);
    /// What a wait loop sleeps on for this input.
    fn wakeable(&self) -> &dyn Wakeable;
    /// The topic's name (`Topic::NAME`).
    fn topic(&self) -> &'static str;
    /// See `Inbox::publishers`.
    fn publishers(&self) -> usize;
    /// See `Inbox::subscribers`.
    fn subscribers(&self) -> usize;
    /// See `Inbox::subscriber_names`.
    fn subscriber_names(&self) -> Vec<String>;
    /// See `Inbox::lost`.
    fn lost(&self) -> u64;
    /// See `Inbox::refused`.
    fn refused(&self) -> [u64; 3];
    /// Samples refused because their header did not describe their
    /// payload (`Inbox::malformed`; a fixed-size topic has none).
    fn malformed(&self) -> u64 {
        0
    }
    /// See `Inbox::service_name`.
    fn service_name(&self) -> &str;
}

impl<P: Payload> Input for Inbox<P> {
    fn reconnect(&self) -> Result<(), ConnectError> {
        self.connect()
    }
    fn await_publisher(&self, timeout: Duration) -> Result<(), ConnectError> {
        Inbox::await_publisher(self, timeout)
    }
    fn position(&self) -> ReadPosition {
        Inbox::position(self)
    }
    fn resume_at(&self, p: ReadPosition) {
        Inbox::resume_at(self, p);
    }
    fn wakeable(&self) -> &dyn Wakeable {
        self
    }
    fn topic(&self) -> &'static str {
        P::TOPIC
    }
    fn publishers(&self) -> usize {
        Inbox::publishers(self)
    }
    fn subscribers(&self) -> usize {
        Inbox::subscribers(self)
    }
    fn subscriber_names(&self) -> Vec<String> {
        Inbox::subscriber_names(self)
    }
    fn lost(&self) -> u64 {
        Inbox::lost(self)
    }
    fn refused(&self) -> [u64; 3] {
        Inbox::refused(self)
    }
    fn malformed(&self) -> u64 {
        self.malformed.get()
    }
    fn service_name(&self) -> &str {
        Inbox::service_name(self)
    }
}

/// A stage's output, as the stage runner sees it.
pub trait Output {
    /// See `Outbox::check_readers`.
    fn guard(&mut self) -> Result<(), TransferError>;
    /// See `Outbox::flush`.
    fn flush(&mut self) -> Result<(), TransferError>;
    /// See `Outbox::seq`.
    fn seq(&self) -> u64;
    /// See `Outbox::resume_seq`.
    fn resume_seq(&mut self, seq: u64);
    /// See `Outbox::finished`.
    fn finish(&mut self);
    /// Whether the last tick's sample was sent (or `finish` called).
    fn sent_last(&self) -> bool;
    /// See `Outbox::lossless_subscribers`.
    fn lossless_readers(&self) -> usize;
    /// `Outbox::kept`, as bytes (for a checkpoint).
    fn kept(&self) -> Vec<u8>;
    /// `Outbox::restore_kept` from what `kept` encoded.
    fn restore_kept(&mut self, bytes: &[u8]) -> Result<(), String>;
}

/// Every payload's publisher, as a stage's runner sees it (a batch ends as
/// the payload's `Resend::end_batch` says).
impl<P: Payload> Output for Outbox<P>
where
    Self: Resend<P::Kept>,
{
    fn guard(&mut self) -> Result<(), TransferError> {
        self.check_readers()
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        self.end_batch()
    }
    fn seq(&self) -> u64 {
        Outbox::seq(self)
    }
    fn resume_seq(&mut self, seq: u64) {
        Outbox::resume_seq(self, seq);
    }
    fn finish(&mut self) {
        self.finished();
    }
    fn sent_last(&self) -> bool {
        self.last_sent
    }
    fn lossless_readers(&self) -> usize {
        self.lossless_subscribers()
    }
    fn kept(&self) -> Vec<u8> {
        Outbox::kept(self)
    }
    fn restore_kept(&mut self, bytes: &[u8]) -> Result<(), String> {
        Outbox::restore_kept(self, bytes)
    }
}

/// Something a wait loop can sleep on.
pub trait Wakeable: sealed::Listens {}
impl<T: sealed::Listens> Wakeable for T {}

/// The listener behind a `Wakeable`: the adapter's own, so that no
/// iceoryx2 type is part of the public interface.
mod sealed {
    use super::{Inbox, Ipc2, Payload, SignalInbox};
    use iceoryx2::port::listener::Listener;

    pub trait Listens {
        /// None: a periodic reader, looked at every `POLL_PERIOD`.
        fn listener(&self) -> Option<&Listener<Ipc2>>;
    }

    impl<P: Payload> Listens for Inbox<P> {
        fn listener(&self) -> Option<&Listener<Ipc2>> {
            self.listener.as_ref()
        }
    }

    impl Listens for SignalInbox {
        fn listener(&self) -> Option<&Listener<Ipc2>> {
            Some(&self.listener)
        }
    }
}

/// Why `wait_loop` woke its callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// At least one attached inbox was notified (or this is the first call).
    Notified,
    /// The timeout the callback asked for passed (or, when it asked for
    /// none, the periodic look at its inputs: see `wait_loop`).
    Timeout,
}

/// What the callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Sleep until a notification, or at most this long.
    Wait(Option<Duration>),
    /// Sleep until `from_ns` (CLOCK_MONOTONIC; a notification ends the
    /// sleep earlier), then call back again and again without sleeping
    /// (yielding the CPU between calls to whatever else is ready on it),
    /// until `until_ns`; after it, as `Wait(None)`. For a reader
    /// that knows when its next input is due and would rather look for it
    /// for a few microseconds than pay a wake-up on the loop's path (the
    /// tracker: docs/camera.md).
    Poll {
        /// When to start looking.
        from_ns: u64,
        /// When to give up looking and sleep on notifications again.
        until_ns: u64,
    },
    /// Leave the loop.
    Stop,
}

impl Flow {
    /// Sleep until a notification or until `deadline_ns` (CLOCK_MONOTONIC).
    pub fn until(deadline_ns: u64) -> Self {
        let now = crate::clock::now_ns();
        Self::Wait(Some(Duration::from_nanos(deadline_ns.saturating_sub(now))))
    }

    /// `Poll` over `window` (from, until), or without one a sleep until a
    /// notification.
    pub fn looking(window: Option<(u64, u64)>) -> Self {
        window.map_or(Self::Wait(None), |(from_ns, until_ns)| Self::Poll {
            from_ns,
            until_ns,
        })
    }
}

/// Why `wait_loop` returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The callback said `Flow::Stop`.
    Stopped,
    /// SIGINT, SIGTERM or SIGHUP.
    Signal(&'static str),
    /// The process that started us died (we were re-parented).
    Orphaned,
}

/// Sleeps from `now_ns` until `from_ns`, on `wait_once` (a wait set's wait:
/// whether a notification ended it) for the whole milliseconds before the
/// last (its timeout is whole ms, rounded up), then to the ns; whether a
/// notification ended it early.
fn sleep_until<E>(
    from_ns: u64,
    now_ns: u64,
    wait_once: &impl Fn(Duration) -> Result<bool, E>,
) -> Result<bool, E> {
    let ms = from_ns.saturating_sub(now_ns).saturating_sub(1_000_000) / 1_000_000;
    let notified = ms > 0 && wait_once(Duration::from_millis(ms))?;
    if !notified {
        crate::clock::sleep_until_ns(from_ns);
    }
    Ok(notified)
}

/// How often a wait loop looks at periodic readers (`ReaderWake::Periodic`).
pub const POLL_PERIOD: Duration = Duration::from_millis(20);

/// Sleeps until one of `inboxes` is notified or the callback's timeout
/// passes, and calls `f` each time (once at the start, too). Periodic
/// readers among `inboxes` have no notification: the loop then also wakes
/// every `POLL_PERIOD` and calls `f` as for one. The process
/// blocks in the kernel between wake-ups. A wait without a timeout
/// (`Flow::Wait(None)`) still calls `f` every `WATCHDOG` (250 ms): should a
/// notification ever be missed, a lock-step stage then loses a quarter of
/// a second instead of hanging the pipeline (callbacks drain their inputs
/// and take a call without new samples as a no-op).
pub fn wait_loop<E: From<TransferError>>(
    inboxes: &[&dyn Wakeable],
    mut f: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<Exit, E> {
    let wait_err = |e: String| E::from(TransferError::Wait { detail: e });
    let ws = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc2>()
        .map_err(|e| wait_err(format!("{e:?}")))?;
    let mut guards = Vec::with_capacity(inboxes.len());
    let mut periodic = false;
    for i in inboxes {
        let Some(l) = i.listener() else {
            periodic = true;
            continue;
        };
        guards.push(
            ws.attach_notification(l)
                .map_err(|e| wait_err(format!("{e:?}")))?,
        );
    }
    // Sleeps until a notification or `timeout`; whether one came. An
    // interrupted wait (any signal) returns too: only ours end the loop.
    let wait_once = |timeout: Duration| -> Result<bool, E> {
        let mut notified = false;
        if guards.is_empty() {
            // Periodic readers only (iceoryx2's WaitSet needs an attachment).
            std::thread::sleep(timeout);
        } else {
            ws.wait_and_process_once_with_timeout(
                |_| {
                    notified = true;
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| wait_err(format!("{e:?}")))?;
        }
        Ok(notified)
    };
    // A signal of ours, or the parent gone (looked at every `WATCHDOG`).
    let mut last_check = Instant::now();
    let mut ended = || {
        if let Some(sig) = pending_signal() {
            return Some(Exit::Signal(sig));
        }
        if last_check.elapsed() >= WATCHDOG {
            last_check = Instant::now();
            if orphaned() {
                return Some(Exit::Orphaned);
            }
        }
        None
    };
    let mut last_poll = Instant::now();
    let mut flow = f(Wake::Notified)?;
    loop {
        if let Flow::Poll { from_ns, until_ns } = flow {
            let now = crate::clock::now_ns();
            if now < until_ns {
                let notified = match now < from_ns {
                    true => sleep_until(from_ns, now, &wait_once)?,
                    // Looking: yields the CPU to whatever else is ready
                    // on it (on 2 cores, often the world that is to
                    // publish what we look for) and looks again.
                    false => {
                        std::thread::yield_now();
                        false
                    }
                };
                if let Some(exit) = ended() {
                    return Ok(exit);
                }
                let wake = if notified {
                    Wake::Notified
                } else {
                    Wake::Timeout
                };
                flow = f(wake)?;
                continue;
            }
            flow = Flow::Wait(None);
        }
        let timeout = match flow {
            Flow::Stop => return Ok(Exit::Stopped),
            Flow::Wait(t) => t.map_or(WATCHDOG, |t| t.min(WATCHDOG)),
            Flow::Poll { .. } => WATCHDOG,
        };
        let timeout = match periodic {
            true => timeout.min(POLL_PERIOD.saturating_sub(last_poll.elapsed())),
            false => timeout,
        };
        let asked = match flow {
            Flow::Wait(Some(t)) => t,
            _ => Duration::MAX,
        };
        let started = Instant::now();
        let notified = wait_once(timeout)?;
        if let Some(exit) = ended() {
            return Ok(exit);
        }
        let polled = periodic && last_poll.elapsed() >= POLL_PERIOD;
        if polled {
            last_poll = Instant::now();
        }
        if notified || polled {
            flow = f(Wake::Notified)?;
        } else if started.elapsed() >= asked.min(timeout) && asked <= timeout {
            flow = f(Wake::Timeout)?;
        }
        // Otherwise the watchdog cut a longer wait short: wait again, or
        // look again when the callback asked for no timeout.
        else if asked != Duration::MAX {
            flow = Flow::Wait(Some(asked.saturating_sub(started.elapsed())));
        } else {
            flow = f(Wake::Timeout)?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::now_ns;

    /// Contract: `Flow::Poll` calls back no sooner than its `from_ns`, and
    /// once its `until_ns` has passed the loop sleeps again (here, with
    /// nothing to be notified by, until the watchdog's 250 ms).
    #[test]
    fn a_poll_looks_from_its_start_and_sleeps_after_its_end() {
        let t0 = now_ns();
        let (from_ns, until_ns) = (t0 + 30_000_000, t0 + 40_000_000);
        let mut calls = Vec::new();
        let exit = wait_loop::<TransferError>(&[], |_| {
            let now = now_ns();
            calls.push(now);
            Ok(match calls.len() {
                1 => Flow::Poll { from_ns, until_ns },
                _ if now < until_ns => Flow::Poll { from_ns, until_ns },
                _ if calls.len() > 1_000_000 => Flow::Stop,
                _ => match calls[calls.len() - 2] < until_ns {
                    // The first call after the look: the loop sleeps next.
                    true => Flow::Poll { from_ns, until_ns },
                    false => Flow::Stop,
                },
            })
        });
        assert_eq!(exit.ok(), Some(Exit::Stopped));
        let looked = &calls[1..calls.len() - 1];
        assert!(!looked.is_empty(), "{calls:?}");
        assert!(looked.iter().all(|&t| t >= from_ns), "called before from");
        let (last_look, after) = (looked[looked.len() - 1], calls[calls.len() - 1]);
        assert!(
            last_look >= until_ns,
            "looked until {last_look}, not past {until_ns}"
        );
        assert!(
            after - last_look >= WATCHDOG.as_nanos() as u64,
            "called again {} ns after the look ended: it did not sleep",
            after - last_look
        );
    }
}
