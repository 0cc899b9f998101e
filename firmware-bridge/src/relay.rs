//! A lossy UDP relay between a host and a receiver, for tests and the HIL
//! rig: real sockets, faults drawn from a seeded RNG (reproducible).
//!
//! The host sends to [`Relay::host_side`]; the relay forwards to the
//! receiver from [`Relay::receiver_side`], and the receiver's replies back
//! to the host. Each datagram meets at most one fault per direction:
//! dropped, duplicated, delayed by [`Faults::reorder_delay`] (so later ones
//! overtake it), or one bit flipped. A direction can also be silenced
//! (everything dropped) or held (everything queued until released: a
//! stalled network that then delivers a burst of old packets).

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use std::vec::Vec;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Fault probabilities of one direction (each in [0, 1], summing to at most 1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Dropped.
    pub drop: f64,
    /// Sent twice.
    pub duplicate: f64,
    /// Delayed by `reorder_delay`.
    pub reorder: f64,
    /// One random bit flipped.
    pub corrupt: f64,
    /// How long a reordered datagram is held.
    pub reorder_delay: Duration,
}

/// What the relay did in one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DirectionCounters {
    /// Datagrams that came in.
    pub received: u64,
    /// Datagrams sent on (duplicates counted twice).
    pub forwarded: u64,
    /// Dropped by the loss fault.
    pub dropped: u64,
    /// Duplicated.
    pub duplicated: u64,
    /// Delayed (reordered).
    pub delayed: u64,
    /// Corrupted (one bit flipped).
    pub corrupted: u64,
    /// Dropped while the direction was silenced.
    pub silenced: u64,
    /// Held while the direction was held, then sent.
    pub held: u64,
}

/// Both directions' counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RelayCounters {
    /// Host → receiver.
    pub to_receiver: DirectionCounters,
    /// Receiver → host.
    pub to_host: DirectionCounters,
}

/// A direction of the relay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Host → receiver.
    ToReceiver,
    /// Receiver → host.
    ToHost,
}

#[derive(Debug, Default)]
struct Control {
    silence: [AtomicBool; 2],
    hold: [AtomicBool; 2],
}

/// A running relay.
#[derive(Debug)]
pub struct Relay {
    host_side: SocketAddr,
    receiver_side: SocketAddr,
    control: Arc<Control>,
    counters: Arc<Mutex<RelayCounters>>,
    shutdown: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

struct Pending {
    due: Instant,
    to_receiver: bool,
    bytes: Vec<u8>,
}

impl Relay {
    /// Starts a relay on 127.0.0.1 to `receiver`.
    ///
    /// Errors: the sockets cannot be bound.
    pub fn spawn(
        receiver: SocketAddr,
        to_receiver: Faults,
        to_host: Faults,
        seed: u64,
    ) -> std::io::Result<Relay> {
        let a = UdpSocket::bind("127.0.0.1:0")?;
        let b = UdpSocket::bind("127.0.0.1:0")?;
        a.set_nonblocking(true)?;
        b.set_nonblocking(true)?;
        let (host_side, receiver_side) = (a.local_addr()?, b.local_addr()?);
        let control = Arc::new(Control::default());
        let counters = Arc::new(Mutex::new(RelayCounters::default()));
        let shutdown = Arc::new(AtomicBool::new(false));
        let (c, k, s) = (control.clone(), counters.clone(), shutdown.clone());
        let (to_receiver_faults, to_host_faults) = (to_receiver, to_host);
        let thread = std::thread::Builder::new()
            .name("bridge-relay".into())
            .spawn(move || {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let mut host: Option<SocketAddr> = None;
                let mut pending: VecDeque<Pending> = VecDeque::new();
                let mut held: Vec<Pending> = Vec::new();
                let mut buf = [0u8; 2048];
                while !s.load(Ordering::Relaxed) {
                    let mut idle = true;
                    // Release held datagrams once the hold ends, ahead of
                    // anything that comes in after it.
                    for (d, to_receiver) in [(0, true), (1, false)] {
                        if !c.hold[d].load(Ordering::Relaxed) {
                            let (go, keep): (Vec<_>, Vec<_>) =
                                held.drain(..).partition(|p| p.to_receiver == to_receiver);
                            held = keep;
                            pending.extend(go);
                        }
                    }
                    for to_receiver in [true, false] {
                        let (sock, faults, d) = if to_receiver {
                            (&a, &to_receiver_faults, 0)
                        } else {
                            (&b, &to_host_faults, 1)
                        };
                        let Ok((n, from)) = sock.recv_from(&mut buf) else {
                            continue;
                        };
                        idle = false;
                        if to_receiver {
                            host = Some(from);
                        } else if from != receiver {
                            continue;
                        }
                        let mut counters = lock(&k);
                        let dc = if to_receiver {
                            &mut counters.to_receiver
                        } else {
                            &mut counters.to_host
                        };
                        dc.received += 1;
                        if c.silence[d].load(Ordering::Relaxed) {
                            dc.silenced += 1;
                            continue;
                        }
                        let bytes = buf[..n].to_vec();
                        if c.hold[d].load(Ordering::Relaxed) {
                            dc.held += 1;
                            held.push(Pending {
                                due: Instant::now(),
                                to_receiver,
                                bytes,
                            });
                            continue;
                        }
                        let x: f64 = rng.random();
                        let cut = [
                            faults.drop,
                            faults.drop + faults.duplicate,
                            faults.drop + faults.duplicate + faults.reorder,
                            faults.drop + faults.duplicate + faults.reorder + faults.corrupt,
                        ];
                        let mut now = Some(bytes);
                        if x < cut[0] {
                            dc.dropped += 1;
                            now = None;
                        } else if x < cut[1] {
                            dc.duplicated += 1;
                            pending.push_back(Pending {
                                due: Instant::now(),
                                to_receiver,
                                bytes: buf[..n].to_vec(),
                            });
                        } else if x < cut[2] {
                            dc.delayed += 1;
                            pending.push_back(Pending {
                                due: Instant::now() + faults.reorder_delay,
                                to_receiver,
                                bytes: buf[..n].to_vec(),
                            });
                            now = None;
                        } else if x < cut[3] {
                            dc.corrupted += 1;
                            if let Some(b) = &mut now {
                                let bit = rng.random_range(0..b.len() * 8);
                                b[bit / 8] ^= 1 << (bit % 8);
                            }
                        }
                        if let Some(b) = now {
                            pending.push_back(Pending {
                                due: Instant::now(),
                                to_receiver,
                                bytes: b,
                            });
                        }
                    }
                    let now = Instant::now();
                    let mut i = 0;
                    while i < pending.len() {
                        if pending[i].due <= now {
                            if let Some(p) = pending.remove(i) {
                                let sent = if p.to_receiver {
                                    b.send_to(&p.bytes, receiver).is_ok()
                                } else if let Some(h) = host {
                                    a.send_to(&p.bytes, h).is_ok()
                                } else {
                                    false
                                };
                                if sent {
                                    let mut counters = lock(&k);
                                    if p.to_receiver {
                                        counters.to_receiver.forwarded += 1;
                                    } else {
                                        counters.to_host.forwarded += 1;
                                    }
                                }
                            }
                        } else {
                            i += 1;
                        }
                    }
                    if idle {
                        std::thread::sleep(Duration::from_micros(50));
                    }
                }
            })?;
        Ok(Relay {
            host_side,
            receiver_side,
            control,
            counters,
            shutdown,
            thread: Some(thread),
        })
    }

    /// Where the host sends.
    pub fn host_side(&self) -> SocketAddr {
        self.host_side
    }

    /// Where the receiver sees the host's datagrams come from.
    pub fn receiver_side(&self) -> SocketAddr {
        self.receiver_side
    }

    /// Counters so far.
    pub fn counters(&self) -> RelayCounters {
        *lock(&self.counters)
    }

    /// Drops everything in `direction` while `on`.
    pub fn silence(&self, direction: Direction, on: bool) {
        self.control.silence[direction as usize].store(on, Ordering::Relaxed);
    }

    /// Queues everything in `direction` while `on`; sends the queue when
    /// turned off.
    pub fn hold(&self, direction: Direction, on: bool) {
        self.control.hold[direction as usize].store(on, Ordering::Relaxed);
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    match m.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
