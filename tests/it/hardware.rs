//! The serial link against a fake LED driver on a real pseudo-terminal pair. The fake
//! checks magic, version, count and CRC itself (its own CRC code, not the host's) and
//! answers ACK or NAK as a test tells it to.

use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use interreflect::hardware::link::{LedLink, LinkConfig, LinkError};
use interreflect::hardware::protocol;

/// How the fake answers each frame it receives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Answer {
    Ack,
    Nak,
    Silence,
    /// An ACK for another frame than the one received.
    OtherFrame,
    /// The frame sent back as it came (a loopback), its magic split between two writes.
    Echo,
}

fn crc16_ccitt_false(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &byte in bytes {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// A frame as the fake device saw it.
#[derive(Clone, Debug, PartialEq)]
pub struct Received {
    pub sequence: u8,
    pub duties: Vec<u16>,
    pub valid: bool,
}

/// Runs the fake device on `master` until it is told to stop (dropping the master closes
/// the pty: the device "vanishes"). `expected` is the LED count it accepts.
fn fake_device(
    mut master: TTYPort,
    expected: usize,
    answers: Vec<Answer>,
    seen: mpsc::Sender<Received>,
    stop: mpsc::Receiver<()>,
) {
    master.set_timeout(Duration::from_millis(5)).unwrap();
    let mut buffer: Vec<u8> = Vec::new();
    let mut answered = 0usize;
    let mut chunk = [0u8; 256];
    loop {
        if stop.try_recv().is_ok() {
            return;
        }
        match master.read(&mut chunk) {
            Ok(n) if n > 0 => buffer.extend_from_slice(&chunk[..n]),
            _ => {}
        }
        // Resynchronise on the magic, then wait for a whole frame.
        while buffer.len() >= 2 && buffer[..2] != [0xA5, 0x5A] {
            buffer.remove(0);
        }
        if buffer.len() < 6 {
            continue;
        }
        let count = usize::from(u16::from_le_bytes([buffer[4], buffer[5]]));
        let length = 2 + 1 + 1 + 2 + 2 * count + 2;
        if buffer.len() < length {
            continue;
        }
        let frame: Vec<u8> = buffer.drain(..length).collect();
        let sequence = frame[3];
        let crc = u16::from_le_bytes([frame[length - 2], frame[length - 1]]);
        let valid =
            frame[2] == 1 && count == expected && crc == crc16_ccitt_false(&frame[2..length - 2]);
        let duties = (0..count)
            .map(|k| u16::from_le_bytes([frame[6 + 2 * k], frame[7 + 2 * k]]))
            .collect();
        let _ = seen.send(Received {
            sequence,
            duties,
            valid,
        });
        let answer = if valid {
            answers.get(answered).copied().unwrap_or(Answer::Ack)
        } else {
            Answer::Nak
        };
        answered += 1;
        let reply = match answer {
            Answer::Ack => Some([protocol::ACK, sequence]),
            Answer::Nak => Some([protocol::NAK, sequence]),
            Answer::Silence => None,
            Answer::OtherFrame => Some([protocol::ACK, sequence.wrapping_add(100)]),
            Answer::Echo => {
                for part in [&frame[..1], &frame[1..]] {
                    master.write_all(part).unwrap();
                    master.flush().unwrap();
                    std::thread::sleep(Duration::from_millis(20));
                }
                None
            }
        };
        if let Some(reply) = reply {
            master.write_all(&reply).unwrap();
            master.flush().unwrap();
        }
    }
}

pub struct Device {
    pub path: std::path::PathBuf,
    seen: mpsc::Receiver<Received>,
    stop: mpsc::Sender<()>,
    thread: std::thread::JoinHandle<()>,
}

/// Starts a fake device behind a stable path (a symlink to the pty, as udev's by-id links).
pub fn start(link: &std::path::Path, expected: usize, answers: Vec<Answer>) -> Device {
    let (master, slave) = TTYPort::pair().expect("a pseudo-terminal pair");
    // `pair` opens the master without close-on-exec: every process a test running beside
    // this one spawns would hold it open, and an unplugged device would never hang up.
    // SAFETY: `master` owns the descriptor and outlives this borrow.
    let fd =
        unsafe { std::os::fd::BorrowedFd::borrow_raw(std::os::fd::AsRawFd::as_raw_fd(&master)) };
    rustix::io::fcntl_setfd(fd, rustix::io::FdFlags::CLOEXEC).expect("close-on-exec");
    let name = slave.name().expect("pty name");
    drop(slave);
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&name, link).unwrap();
    let (seen_tx, seen) = mpsc::channel();
    let (stop, stop_rx) = mpsc::channel();
    let thread =
        std::thread::spawn(move || fake_device(master, expected, answers, seen_tx, stop_rx));
    Device {
        path: link.to_path_buf(),
        seen,
        stop,
        thread,
    }
}

impl Device {
    /// Unplugs it: the pty closes, the path disappears.
    pub fn unplug(self) -> Vec<Received> {
        let _ = self.stop.send(());
        self.thread.join().unwrap();
        let _ = std::fs::remove_file(&self.path);
        self.seen.try_iter().collect()
    }
}

fn config(path: &std::path::Path) -> LinkConfig {
    let mut config = LinkConfig::new(path.display().to_string());
    config.timeout = Duration::from_millis(200);
    config
}

#[test]
fn a_clean_send_is_acknowledged_and_arrives_intact() {
    let dir = tempfile::tempdir().unwrap();
    let device = start(&dir.path().join("ttyLED"), 3, vec![Answer::Ack]);
    let mut link = LedLink::new(config(&device.path));
    let duties = [0u16, 32768, 65535];
    let sequence = link.send(&duties).unwrap();
    assert_eq!(link.stats.acknowledged, 1);
    assert_eq!(link.stats.retries, 0);
    let received = device.unplug();
    assert_eq!(
        received,
        vec![Received {
            sequence,
            duties: duties.to_vec(),
            valid: true
        }]
    );
}

#[test]
fn a_port_that_echoes_the_frame_is_no_board_even_where_the_frame_holds_an_ack() {
    let dir = tempfile::tempdir().unwrap();
    let device = start(&dir.path().join("ttyLED"), 2, vec![Answer::Echo; 4]);
    let mut link = LedLink::new(config(&device.path));
    // The first frame's sequence is 1, and a duty of 0x0106 is the bytes 06 01 in the
    // frame: an ACK of frame 1, to a reader that skips what it does not know.
    let error = link.send(&[0x0106, 0]).unwrap_err();
    assert!(matches!(error, LinkError::Echo { .. }), "{error}");
    assert!(error.to_string().contains("echoes"), "{error}");
    assert_eq!(link.stats.acknowledged, 0);
    device.unplug();
}

#[test]
fn a_nak_is_followed_by_a_good_resend() {
    let dir = tempfile::tempdir().unwrap();
    let device = start(
        &dir.path().join("ttyLED"),
        2,
        vec![Answer::Nak, Answer::Ack],
    );
    let mut link = LedLink::new(config(&device.path));
    let sequence = link.send(&[1, 2]).unwrap();
    assert_eq!(
        (link.stats.naks, link.stats.retries, link.stats.acknowledged),
        (1, 1, 1)
    );
    let received = device.unplug();
    assert_eq!(received.len(), 2);
    assert!(
        received
            .iter()
            .all(|r| r.sequence == sequence && r.duties == [1, 2])
    );
}

#[test]
fn a_wrong_led_count_is_rejected_every_time() {
    let dir = tempfile::tempdir().unwrap();
    let device = start(&dir.path().join("ttyLED"), 4, vec![]);
    let mut link = LedLink::new(config(&device.path));
    let error = link.send(&[1, 2, 3]).unwrap_err();
    assert!(
        matches!(error, LinkError::Rejected { attempts: 4, .. }),
        "{error}"
    );
    assert!(error.to_string().contains("rejected"), "{error}");
    device.unplug();
}

#[test]
fn a_silent_device_gives_a_clear_error_after_the_retries() {
    let dir = tempfile::tempdir().unwrap();
    let device = start(&dir.path().join("ttyLED"), 2, vec![Answer::Silence; 10]);
    let mut link = LedLink::new(config(&device.path));
    let start_time = Instant::now();
    let error = link.send(&[5, 6]).unwrap_err();
    let elapsed = start_time.elapsed();
    let message = error.to_string();
    assert!(
        matches!(error, LinkError::NoReply { attempts: 4, .. }),
        "{message}"
    );
    assert!(
        message.contains("no reply") && message.contains("4 tries") && message.contains("200 ms"),
        "{message}"
    );
    assert!(
        elapsed >= Duration::from_millis(4 * 200),
        "gave up after {elapsed:?}"
    );
    assert_eq!(link.stats.timeouts, 4);
    assert_eq!(device.unplug().len(), 4, "the first try and three resends");
}

#[test]
fn replies_for_other_frames_are_named_as_such_not_as_silence() {
    let dir = tempfile::tempdir().unwrap();
    let device = start(&dir.path().join("ttyLED"), 2, vec![Answer::OtherFrame; 10]);
    let mut link = LedLink::new(config(&device.path));
    let error = link.send(&[5, 6]).unwrap_err();
    let message = error.to_string();
    assert!(
        matches!(
            error,
            LinkError::OutOfStep {
                sequence: 1,
                answered: 101,
                attempts: 4,
                ..
            }
        ),
        "{message}"
    );
    assert!(
        message.contains("answered frame 101, not frame 1"),
        "{message}"
    );
    device.unplug();
}

#[test]
fn a_device_that_vanishes_and_comes_back_is_reconnected() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ttyLED");
    let device = start(&path, 2, vec![]);
    let mut link = LedLink::new(config(&path));
    link.send(&[1, 1]).unwrap();
    assert_eq!(device.unplug().len(), 1);

    // Gone: the frame fails with an I/O or open error, and the link knows it is down.
    let error = link.send(&[2, 2]).unwrap_err();
    assert!(
        matches!(
            error,
            LinkError::Io { .. } | LinkError::Open { .. } | LinkError::NoReply { .. }
        ),
        "{error}"
    );
    if !matches!(error, LinkError::NoReply { .. }) {
        assert!(!link.is_connected());
    }
    let error = link.send(&[2, 2]).unwrap_err();
    assert!(
        matches!(error, LinkError::Open { .. }),
        "while unplugged, opening fails: {error}"
    );
    assert!(error.to_string().contains("ttyLED"), "{error}");

    // Back (at another pty behind the same path): the next send reconnects and gets through.
    let device = start(&path, 2, vec![]);
    link.send(&[3, 3]).unwrap();
    assert!(link.is_connected());
    assert!(link.stats.connections >= 2);
    let received = device.unplug();
    assert_eq!(received.last().map(|r| r.duties.clone()), Some(vec![3, 3]));
}

#[test]
fn send_dry_run_prints_the_frame_of_a_leds_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("leds.csv");
    std::fs::write(
        &csv,
        "index,screen,x,y,z,value\n0,corner/left,0,0,0,1\n1,corner/left,0,0,0,0\n",
    )
    .unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_interreflect"))
        .args(["hardware", "send", "--dry-run", "--leds"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let hex = String::from_utf8_lossy(&output.stdout).trim().to_string();
    let frame = protocol::encode_frame(1, &[65535, 0]).unwrap();
    assert_eq!(hex, protocol::hex(&frame));
    assert!(hex.starts_with("A5 5A 01 01 02 00 FF FF 00 00"), "{hex}");

    std::fs::write(&csv, "index,screen,x,y,z,value\n0,corner/left,0,0,0,1.5\n").unwrap();
    let error = interreflect::hardware::read_leds_csv(&csv)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("leds.csv:2") && error.contains("outside [0, 1]"),
        "{error}"
    );
}

/// The app's plugin: a solution goes out; the device is unplugged mid-run (reported, the
/// app keeps running); it comes back and the newest frame is delivered after reconnection.
#[test]
fn the_plugin_reports_an_unplugged_device_and_reconnects() {
    use bevy::prelude::*;
    use interreflect::hardware::HardwarePlugin;
    use interreflect::hardware::plugin::Hardware;
    use interreflect::model::optimisation::{Method, MethodKind};
    use interreflect::sim::{Rerun, headless};

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ttyLED");
    let device = start(&path, 120, vec![]);
    let mut app = headless::app();
    app.add_plugins(HardwarePlugin {
        port: Some(path.display().to_string()),
    });
    let file = interreflect::scene::parse(&crate::small_corner_text(), "small").unwrap();
    let target = interreflect::simulate::load_target(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png"),
    )
    .unwrap();
    headless::load(
        &mut app,
        file,
        "small",
        target,
        Method::defaults(MethodKind::Proposed),
    );
    headless::run_until_solved(&mut app, Duration::from_secs(60)).unwrap();

    let wait_for =
        |app: &mut App,
         what: &str,
         done: &dyn Fn(&interreflect::hardware::plugin::LinkState) -> bool| {
            let start = Instant::now();
            loop {
                app.update();
                let state = app.world().resource::<Hardware>().snapshot();
                if done(&state) {
                    return state;
                }
                assert!(
                    start.elapsed() < Duration::from_secs(10),
                    "timed out waiting for {what}: {state:?}"
                );
                std::thread::sleep(Duration::from_millis(10));
            }
        };
    let state = wait_for(&mut app, "the first frame", &|s| s.frames >= 1);
    assert!(state.connected);
    let received = device.unplug();
    assert_eq!(received.len(), 1);
    assert!(received[0].valid);

    // Unplugged: a new solution cannot be sent; the state says so; the app keeps running.
    app.world_mut().resource_mut::<Rerun>().0 += 1;
    headless::run_until_solved(&mut app, Duration::from_secs(60)).unwrap();
    let state = wait_for(&mut app, "the failure to be reported", &|s| {
        !s.connected && s.stats.last_error.is_some()
    });
    assert_eq!(state.frames, 1);

    // Back: the link thread reconnects and delivers the pending frame.
    let device = start(&path, 120, vec![]);
    let state = wait_for(&mut app, "the reconnection", &|s| s.frames >= 2);
    assert!(state.connected && state.stats.connections >= 2, "{state:?}");
    let received = device.unplug();
    assert!(
        received.iter().any(|r| r.valid),
        "the pending frame arrived after reconnection"
    );
}

/// `hardware run --movie`: a movie's LED schedule played on the fake device at its frames'
/// times; the first change meets a silent device (every resend unanswered), so it goes out
/// again at the next frame and is reported late; the next change arrives on time.
#[test]
fn a_movie_schedule_is_played_in_step_and_a_lost_change_reported_late() {
    let dir = tempfile::tempdir().unwrap();
    let scene = crate::scene_file(&dir, "small.ron", &crate::small_corner_text());
    let frames = crate::movie::gif(
        dir.path(),
        "ab.gif",
        &[("camera.png", 500), ("chelsea.png", 500)],
    );
    let out = dir.path().join("movie");
    let (ok, _, err) = crate::interreflect(&[
        "movie",
        scene.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--fps",
        "10",
        "--no-images",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let track = interreflect::hardware::movie::MovieTrack::read(&out).unwrap();
    assert_eq!(track.frames, 0..10);
    assert_eq!(track.changes.len(), 2, "the first frame and the cut");
    let leds = track.changes[0].1.len();
    let device = start(&dir.path().join("ttyLED"), leds, vec![Answer::Silence; 4]);
    let (ok, stdout, stderr) = crate::interreflect(&[
        "hardware",
        "run",
        "--movie",
        out.to_str().unwrap(),
        "--port",
        device.path.to_str().unwrap(),
        "--timeout-ms",
        "15",
    ]);
    assert!(ok, "{stderr}");
    println!("{stdout}{stderr}");
    assert!(
        stdout.contains("1 changes on time, 1 late, 0 dropped"),
        "{stdout}"
    );
    assert!(stdout.contains("frame 0: applied"), "{stdout}");
    assert!(stderr.contains("not delivered"), "{stderr}");
    let received = device.unplug();
    assert_eq!(
        received.len(),
        4 + 1 + 1,
        "four unanswered tries, the resend, the cut"
    );
    let duties = |drive: &[f64]| interreflect::hardware::duties(drive);
    assert_eq!(received[4].duties, duties(&track.changes[0].1));
    assert_eq!(received[5].duties, duties(&track.changes[1].1));
    assert!(stderr.contains("warning: no scene named"), "{stderr}");

    // A movie whose report predates `scene_digest`: the LED count is compared, and a scene
    // with other LEDs is refused (dry runs: no port).
    let report = out.join("report.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("scene_digest");
    std::fs::write(&report, json.to_string()).unwrap();
    let dry_run = |scene: &std::path::Path| {
        crate::interreflect(&[
            "hardware",
            "run",
            scene.to_str().unwrap(),
            "--movie",
            out.to_str().unwrap(),
            "--dry-run",
        ])
    };
    let (ok, _, stderr) = dry_run(&scene);
    assert!(ok, "{stderr}");
    assert!(stderr.contains("only its LED count is checked"), "{stderr}");
    let fewer = crate::scene_file(
        &dir,
        "fewer.ron",
        &crate::small_corner_text().replacen("columns: 6, rows: 10", "columns: 3, rows: 10", 1),
    );
    let (ok, _, stderr) = dry_run(&fewer);
    assert!(!ok, "played for another scene");
    assert!(
        stderr.contains(&format!("drives {leds} LEDs")) && stderr.contains("fewer.ron has 90"),
        "{stderr}"
    );
}

/// A scene without LEDs gives nothing to drive: refused before the work, as `hardware
/// send` refuses a schedule of no LED (it sent a frame of none).
#[test]
fn a_scene_without_leds_has_nothing_to_drive() {
    let dir = tempfile::tempdir().unwrap();
    let text = crate::small_corner_text();
    let start = text.find("    leds: [").unwrap();
    let end = start + text[start..].find("\n    ],\n").unwrap() + "\n    ],\n".len();
    let scene = crate::scene_file(
        &dir,
        "dark.ron",
        &format!("{}    leds: [],\n{}", &text[..start], &text[end..]),
    );
    let target = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png");
    let out = dir.path().join("out");
    let (ok, _, stderr) = crate::interreflect(&[
        "hardware",
        "run",
        scene.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "--dry-run",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("dark.ron: the scene has no LED array"),
        "{stderr}"
    );
    assert!(!out.exists());
}
