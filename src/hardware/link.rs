//! The host end of the serial LED link: send a frame, wait for its ACK, resend on NAK or
//! silence, reconnect after the device went away.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use super::protocol::{self, Reply};

/// How to reach the device.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkConfig {
    /// Serial port path (`/dev/ttyACM0`, a `/dev/serial/by-id/...` link, a pty).
    pub port: String,
    /// Baud rate (the firmware uses 115200).
    pub baud: u32,
    /// How long to wait for a reply before resending.
    pub timeout: Duration,
    /// Resends after the first try before giving up.
    pub resends: usize,
}

impl LinkConfig {
    /// The defaults of the protocol: 115200 baud, 200 ms timeout, 3 resends.
    pub fn new(port: impl Into<String>) -> Self {
        Self {
            port: port.into(),
            baud: 115_200,
            timeout: Duration::from_millis(200),
            resends: 3,
        }
    }
}

/// Why a frame did not get through.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The port could not be opened.
    #[error("cannot open serial port {port}: {cause}")]
    Open {
        /// The port.
        port: String,
        /// The cause (shown in the message, so not also a `source`).
        cause: serialport::Error,
    },
    /// Reading or writing failed: the device went away.
    #[error("serial port {port} failed ({cause}); the device was disconnected")]
    Io {
        /// The port.
        port: String,
        /// The cause (shown in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// The frame cannot be encoded.
    #[error(transparent)]
    Frame(#[from] protocol::TooManyLeds),
    /// Every try was answered with NAK.
    #[error(
        "the device rejected frame {sequence} {attempts} times (NAK: bad CRC or wrong LED count?)"
    )]
    Rejected {
        /// Sequence number of the frame.
        sequence: u8,
        /// Tries made.
        attempts: usize,
    },
    /// Every reply that came answered another frame: something else speaks on the port,
    /// or the device counts its frames out of step with the host.
    #[error(
        "{port} answered frame {answered}, not frame {sequence}, to each of {attempts} tries: is another program using the port, or does the device's firmware not echo the frame's sequence number?"
    )]
    OutOfStep {
        /// The port.
        port: String,
        /// Sequence number of the frame.
        sequence: u8,
        /// The sequence number of the last reply that came.
        answered: u8,
        /// Tries made.
        attempts: usize,
    },
    /// What came back holds a frame's own start: the port echoes what it is sent (a
    /// loopback plug, a jumper between RX and TX, an adapter set to echo), and an echoed
    /// frame's bytes could read as an ACK.
    #[error(
        "{port} sent back the frame it was sent (its bytes A5 5A 01): the port echoes, and an echoed frame cannot be told from a board's reply (a loopback plug, RX joined to TX, or an adapter set to echo?)"
    )]
    Echo {
        /// The port.
        port: String,
    },
    /// No reply to any try.
    #[error(
        "no reply from {port} to frame {sequence} after {attempts} tries of {timeout_ms} ms each"
    )]
    NoReply {
        /// The port.
        port: String,
        /// Sequence number of the frame.
        sequence: u8,
        /// Tries made.
        attempts: usize,
        /// Wait per try.
        timeout_ms: u128,
    },
}

/// What the link has seen, for the UI.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinkStats {
    /// Frames acknowledged.
    pub acknowledged: u64,
    /// Resends (after NAK or silence).
    pub retries: u64,
    /// NAKs received.
    pub naks: u64,
    /// Tries without a reply in time.
    pub timeouts: u64,
    /// Frames that failed for good.
    pub failures: u64,
    /// Connections made.
    pub connections: u64,
    /// Sequence number and time of the last ACK.
    pub last_ack: Option<(u8, Instant)>,
    /// The last error, as text.
    pub last_error: Option<String>,
}

/// A serial link to the LED driver.
pub struct LedLink {
    config: LinkConfig,
    port: Option<Box<dyn serialport::SerialPort>>,
    sequence: u8,
    /// What happened so far.
    pub stats: LinkStats,
}

impl LedLink {
    /// A link that connects on first use.
    pub fn new(config: LinkConfig) -> Self {
        Self {
            config,
            port: None,
            sequence: 0,
            stats: LinkStats::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// Whether the port is open.
    pub fn is_connected(&self) -> bool {
        self.port.is_some()
    }

    /// Opens the port (again).
    pub fn connect(&mut self) -> Result<(), LinkError> {
        let port = serialport::new(&self.config.port, self.config.baud)
            .timeout(Duration::from_millis(10))
            .open()
            .map_err(|cause| LinkError::Open {
                port: self.config.port.clone(),
                cause,
            })?;
        let _ = port.clear(serialport::ClearBuffer::All);
        self.port = Some(port);
        self.stats.connections += 1;
        Ok(())
    }

    /// Closes the port.
    pub fn disconnect(&mut self) {
        self.port = None;
    }

    fn io_error(&mut self, cause: std::io::Error) -> LinkError {
        self.port = None;
        LinkError::Io {
            port: self.config.port.clone(),
            cause,
        }
    }

    /// Sends one frame of duty values and waits for its ACK, resending on NAK or silence.
    /// Connects first if needed. Returns the frame's sequence number.
    pub fn send(&mut self, duties: &[u16]) -> Result<u8, LinkError> {
        let outcome = self.try_send(duties);
        match &outcome {
            Ok(sequence) => self.stats.last_ack = Some((*sequence, Instant::now())),
            Err(error) => {
                self.stats.failures += 1;
                self.stats.last_error = Some(error.to_string());
            }
        }
        outcome
    }

    fn try_send(&mut self, duties: &[u16]) -> Result<u8, LinkError> {
        if self.port.is_none() {
            self.connect()?;
        }
        self.sequence = self.sequence.wrapping_add(1);
        let sequence = self.sequence;
        let frame = protocol::encode_frame(sequence, duties)?;
        let attempts = 1 + self.config.resends;
        let mut naks = 0;
        // The tries answered only for other frames, and the last such answer's number.
        let (mut out_of_step, mut answered) = (0, 0);
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.retries += 1;
            }
            let written = {
                let port = self.port.as_mut().expect("connected");
                port.write_all(&frame).and_then(|()| port.flush())
            };
            if let Err(source) = written {
                return Err(self.io_error(source));
            }
            let mut stray = None;
            let reply = self.await_reply(sequence, &mut stray)?;
            if let (None, Some(other)) = (&reply, stray) {
                out_of_step += 1;
                answered = other;
            }
            match reply {
                Some(Reply::Ack(_)) => {
                    self.stats.acknowledged += 1;
                    return Ok(sequence);
                }
                Some(Reply::Nak(_)) => {
                    self.stats.naks += 1;
                    naks += 1;
                }
                None => self.stats.timeouts += 1,
            }
        }
        if naks == attempts {
            Err(LinkError::Rejected { sequence, attempts })
        } else if out_of_step == attempts {
            Err(LinkError::OutOfStep {
                port: self.config.port.clone(),
                sequence,
                answered,
                attempts,
            })
        } else {
            Err(LinkError::NoReply {
                port: self.config.port.clone(),
                sequence,
                attempts,
                timeout_ms: self.config.timeout.as_millis(),
            })
        }
    }

    /// Reads until the reply to `sequence` arrives or the timeout passes. Replies to other
    /// sequence numbers (late answers to earlier tries) are skipped, the last one's number
    /// kept in `stray`.
    fn await_reply(
        &mut self,
        sequence: u8,
        stray: &mut Option<u8>,
    ) -> Result<Option<Reply>, LinkError> {
        let deadline = Instant::now() + self.config.timeout;
        let mut pending: Vec<u8> = Vec::new();
        // The last bytes read, for a frame's start split between two reads.
        let mut recent: Vec<u8> = Vec::new();
        let mut buffer = [0u8; 64];
        while Instant::now() < deadline {
            let read = self.port.as_mut().expect("connected").read(&mut buffer);
            match read {
                Ok(0) => std::thread::sleep(Duration::from_millis(1)),
                Ok(n) => {
                    recent.extend_from_slice(&buffer[..n]);
                    if protocol::holds_frame_start(&recent) {
                        // The rest of the echo is still on its way: read by the next send,
                        // its duty bytes could pass for an ACK. Reconnecting clears it.
                        self.disconnect();
                        return Err(LinkError::Echo {
                            port: self.config.port.clone(),
                        });
                    }
                    recent.drain(..recent.len().saturating_sub(protocol::FRAME_START.len() - 1));
                    pending.extend_from_slice(&buffer[..n]);
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(source) => return Err(self.io_error(source)),
            }
            loop {
                let (reply, used) = protocol::parse_reply(&pending);
                pending.drain(..used);
                match reply {
                    Some(Reply::Ack(s) | Reply::Nak(s)) if s != sequence => *stray = Some(s),
                    Some(reply) => return Ok(Some(reply)),
                    None => break,
                }
            }
        }
        Ok(None)
    }
}

/// The serial ports the system knows of.
pub fn ports() -> Vec<String> {
    serialport::available_ports()
        .map(|ports| ports.into_iter().map(|p| p.port_name).collect())
        .unwrap_or_default()
}
