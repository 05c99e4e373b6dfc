//! The hardware plugin: a worker thread owns the serial link (so a slow or vanished device
//! never stalls a frame); every published solution is queued to it, the latest winning;
//! while disconnected it tries to reconnect once a second. The UI reads [`LinkState`].

use bevy::prelude::*;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::link::{LedLink, LinkConfig, LinkStats};
use crate::sim::{SimResults, SimSet, SolutionReady};

/// Commands to the link thread.
enum Command {
    Connect(LinkConfig),
    Disconnect,
    Send(Vec<u16>),
}

/// What the link thread reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinkState {
    /// The port in use.
    pub port: Option<String>,
    /// Whether it is open.
    pub connected: bool,
    /// Counters and the last ACK and error.
    pub stats: LinkStats,
    /// Frames sent successfully.
    pub frames: u64,
}

/// The link thread's handle.
#[derive(Resource)]
pub struct Hardware {
    commands: Sender<Command>,
    /// Shared with the thread.
    pub state: Arc<Mutex<LinkState>>,
    /// Send every new solution automatically.
    pub auto_send: bool,
}

impl Hardware {
    /// Opens (or reopens) `config.port`.
    pub fn connect(&self, config: LinkConfig) {
        let _ = self.commands.send(Command::Connect(config));
    }

    /// Closes the port.
    pub fn disconnect(&self) {
        let _ = self.commands.send(Command::Disconnect);
    }

    /// Queues a frame.
    pub fn send(&self, duties: Vec<u16>) {
        let _ = self.commands.send(Command::Send(duties));
    }

    /// A snapshot of the link's state.
    pub fn snapshot(&self) -> LinkState {
        self.state.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// Sends the solution's LED values to the device.
pub struct HardwarePlugin {
    /// Port to open at start, if any.
    pub port: Option<String>,
}

impl Plugin for HardwarePlugin {
    fn build(&self, app: &mut App) {
        let (commands, receiver) = mpsc::channel();
        let state = Arc::new(Mutex::new(LinkState::default()));
        let thread_state = state.clone();
        std::thread::Builder::new()
            .name("interreflect-serial".into())
            .spawn(move || run_link(receiver, thread_state))
            .expect("spawn the serial thread");
        let hardware = Hardware {
            commands,
            state,
            auto_send: true,
        };
        if let Some(port) = &self.port {
            hardware.connect(LinkConfig::new(port.clone()));
        }
        app.insert_resource(hardware).add_systems(
            Update,
            (
                send_solutions,
                send_timeline_leds.after(super::projector_output::update_images),
            )
                .after(SimSet::Publish),
        );
    }
}

fn send_solutions(
    hardware: Res<Hardware>,
    results: Res<SimResults>,
    mut ready: MessageReader<SolutionReady>,
) {
    if ready.read().count() == 0 || !hardware.auto_send {
        return;
    }
    if let Some(simulation) = &results.simulation {
        hardware.send(super::duties(&simulation.solution.led_values));
    }
}

/// Sends the timeline's LED drive to the hardware whenever the frame shown starts another
/// change of the schedule, after the frame's projector image was put up in the same update
/// ([`super::projector_output`]): the LEDs are never ahead of it. While a movie plays, the
/// still's solution is not sent. A change the driver does not acknowledge is said so: the
/// link keeps it and delivers it late when the driver answers, unless a newer one replaces
/// it.
fn send_timeline_leds(
    timeline: Option<Res<crate::sim::timeline::MovieTimeline>>,
    hardware: Option<ResMut<Hardware>>,
    mut sent: Local<Option<usize>>,
    mut failures: Local<u64>,
) {
    let (Some(timeline), Some(mut hardware)) = (timeline, hardware) else {
        return;
    };
    if hardware.auto_send {
        hardware.auto_send = false;
    }
    let link = hardware.snapshot();
    if link.stats.failures > *failures {
        warn!(
            "movie frame {}: the LED driver did not acknowledge the last change ({}); it is applied late when the driver answers, or replaced by the next change",
            timeline.frame(),
            link.stats.last_error.as_deref().unwrap_or("no reply")
        );
        *failures = link.stats.failures;
    }
    let frame = timeline.frame();
    let change = timeline
        .track
        .changes
        .partition_point(|(f, _)| *f <= frame)
        .saturating_sub(1);
    if *sent != Some(change) {
        hardware.send(super::duties(timeline.drive(frame)));
        *sent = Some(change);
    }
}

fn publish(state: &Arc<Mutex<LinkState>>, link: Option<&LedLink>, frames: u64) {
    if let Ok(mut s) = state.lock() {
        s.connected = link.is_some_and(LedLink::is_connected);
        s.port = link.map(|l| l.config().port.clone());
        if let Some(l) = link {
            s.stats = l.stats.clone();
        }
        s.frames = frames;
    }
}

/// The link thread: owns the port, sends the newest queued frame, reconnects.
fn run_link(receiver: Receiver<Command>, state: Arc<Mutex<LinkState>>) {
    let mut link: Option<LedLink> = None;
    let mut pending: Option<Vec<u16>> = None;
    let mut frames = 0u64;
    let mut last_attempt = Instant::now() - Duration::from_secs(10);
    loop {
        match receiver.recv_timeout(Duration::from_millis(100)) {
            Ok(Command::Connect(config)) => {
                let mut l = LedLink::new(config);
                if let Err(error) = l.connect() {
                    l.stats.last_error = Some(error.to_string());
                }
                last_attempt = Instant::now();
                link = Some(l);
            }
            Ok(Command::Disconnect) => link = None,
            Ok(Command::Send(duties)) => pending = Some(duties),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        // Only the newest frame matters: drain the queue before sending.
        while let Ok(command) = receiver.try_recv() {
            match command {
                Command::Send(duties) => pending = Some(duties),
                Command::Disconnect => link = None,
                Command::Connect(config) => link = Some(LedLink::new(config)),
            }
        }
        if let Some(l) = &mut link {
            if !l.is_connected() && last_attempt.elapsed() >= Duration::from_secs(1) {
                last_attempt = Instant::now();
                if let Err(error) = l.connect() {
                    l.stats.last_error = Some(error.to_string());
                }
            }
            if l.is_connected()
                && let Some(duties) = pending.take()
            {
                match l.send(&duties) {
                    Ok(_) => frames += 1,
                    // Keep the frame: it goes out once the device is back.
                    Err(_) if !l.is_connected() => pending = Some(duties),
                    Err(_) => {}
                }
            }
        }
        publish(&state, link.as_ref(), frames);
    }
}
