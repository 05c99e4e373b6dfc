//! Playing a movie's LED schedule (`interreflect movie`'s `leds.csv`) on the installation,
//! in step with its frames: each change is sent when its frame is shown, never before; a
//! change the link could not deliver is sent again at the next frame shown on time
//! (the frames catch up with the clock first), reported as late, and one a newer change
//! overtakes is reported as dropped.

use anyhow::{Context, Result, bail};
use std::ops::Range;
use std::path::Path;
use std::time::{Duration, Instant};

/// A movie's schedule: the frames it covers and the full LED drive at every frame where
/// the drive changes.
#[derive(Clone, Debug, PartialEq)]
pub struct MovieTrack {
    /// Frames per second.
    pub fps: f64,
    /// The frames of the movie (of this piece).
    pub frames: Range<usize>,
    /// `(frame, drive)`: from that frame on, the LEDs hold `drive` (every LED).
    pub changes: Vec<(usize, Vec<f64>)>,
    /// What the scene the movie was made for builds (`report.json`'s `scene_digest`).
    pub scene_digest: Option<String>,
}

impl MovieTrack {
    /// Reads `DIR/report.json` (`fps`, `frames_range`) and `DIR/leds.csv`
    /// (`time_s,index,screen,x,y,z,value`, every LED at the first frame, then changes).
    pub fn read(dir: &Path) -> Result<Self> {
        let report_path = dir.join("report.json");
        let report: serde_json::Value =
            serde_json::from_str(&crate::input::read_text(&report_path, crate::input::MAX_REPORT_BYTES).with_context(|| {
                format!(
                    "{}: cannot read the movie's report (is {} an `interreflect movie` output?)",
                    report_path.display(),
                    dir.display()
                )
            })?)
            .with_context(|| format!("{}: not JSON", report_path.display()))?;
        let fps = report["fps"]
            .as_f64()
            .filter(|f| (crate::movie::MIN_FPS..=crate::movie::MAX_FPS).contains(f))
            .with_context(|| {
                format!(
                    "{}: field `fps` is missing, or not a rate of {} to {} frames per second",
                    report_path.display(),
                    crate::movie::MIN_FPS,
                    crate::movie::MAX_FPS
                )
            })?;
        let range = report["frames_range"]
            .as_array()
            .and_then(|r| Some(r.first()?.as_u64()? as usize..r.get(1)?.as_u64()? as usize))
            .filter(|r| r.start < r.end)
            .with_context(|| {
                format!(
                    "{}: field `frames_range` must be [first, end] with first < end",
                    report_path.display()
                )
            })?;
        // What the movie wrote: one entry per frame it rendered.
        if let Some(frames) = report["frames"].as_array()
            && frames.len() != range.len()
        {
            bail!(
                "{}: field `frames_range` spans {} frames, but `frames` lists {}",
                report_path.display(),
                range.len(),
                frames.len()
            );
        }
        if range.len() > crate::movie::frames::MAX_FRAMES {
            bail!(
                "{}: field `frames_range` spans {} frames; a movie has at most {}",
                report_path.display(),
                range.len(),
                crate::movie::frames::MAX_FRAMES
            );
        }
        if let Some(leds) = report["leds"].as_u64()
            && leds > crate::hardware::protocol::MAX_LEDS as u64
        {
            bail!(
                "{}: field `leds` is {leds}; an LED array carries at most {}",
                report_path.display(),
                crate::hardware::protocol::MAX_LEDS
            );
        }
        let csv_path = dir.join("leds.csv");
        let text = crate::input::read_text(&csv_path, MAX_SCHEDULE_BYTES)
            .with_context(|| format!("cannot read {}", csv_path.display()))?;
        let rows = schedule_rows(&csv_path, &text, fps, &range)?;
        // The count the report gives (a file cut short must not play as a smaller
        // array); a movie made before reports said it, the LEDs the file sets.
        let leds = match report["leds"].as_u64() {
            Some(leds) => leds as usize,
            None => rows.iter().map(|r| r.1 + 1).max().unwrap_or(0),
        };
        if let Some(&(_, index, _)) = rows.iter().find(|r| r.1 >= leds) {
            bail!(
                "{}: LED {index} is set, but {} says the movie has {leds} LEDs",
                csv_path.display(),
                report_path.display()
            );
        }
        let first: Vec<&(usize, usize, f64)> = rows.iter().filter(|r| r.0 == range.start).collect();
        let mut set = vec![false; leds];
        for &&(_, index, _) in &first {
            if std::mem::replace(&mut set[index], true) {
                bail!(
                    "{}: the first frame ({}) sets LED {index} twice",
                    csv_path.display(),
                    range.start
                );
            }
        }
        if leds == 0 || first.len() != leds {
            bail!(
                "{}: the first frame ({}) must set every LED (found {} of {leds})",
                csv_path.display(),
                range.start,
                first.len()
            );
        }
        let mut drive = vec![0.0; leds];
        let mut changes: Vec<(usize, Vec<f64>)> = Vec::new();
        // Two values for one LED at one time: which the driver shows is anyone's guess.
        let mut changed_at = vec![usize::MAX; leds];
        for (frame, index, value) in rows {
            if std::mem::replace(&mut changed_at[index], frame) == frame {
                bail!(
                    "{}: frame {frame} changes LED {index} twice",
                    csv_path.display()
                );
            }
            drive[index] = value;
            match changes.last_mut() {
                Some((f, d)) if *f == frame => *d = drive.clone(),
                _ => changes.push((frame, drive.clone())),
            }
        }
        Ok(Self {
            fps,
            frames: range,
            changes,
            scene_digest: report["scene_digest"].as_str().map(String::from),
        })
    }
}

/// How far from a frame, in frames, a `leds.csv` time may lie (the written times are
/// exact to the last digit; a hundredth of a frame allows times rounded to milliseconds
/// at up to 20 fps, and to microseconds at any rate).
const FRAME_TIME_SLACK: f64 = 0.01;

/// The largest movie `leds.csv` read: a change per LED per frame of a million frames of
/// the paper's 120 LEDs is about 2.5 GB; the file is held whole while it is parsed.
const MAX_SCHEDULE_BYTES: u64 = 4 << 30;

/// How far apart, in seconds, two `leds.csv` times may be and still be one (times written
/// rounded to microseconds).
const SAME_TIME: f64 = 1e-6;

/// The rows of a movie's `leds.csv` (`time_s,index,screen,x,y,z,value`) as
/// `(frame, LED, value)` at `fps`, in frame order (as the file must list them); each line's
/// problem is named with its line number.
fn schedule_rows(
    csv_path: &Path,
    text: &str,
    fps: f64,
    range: &std::ops::Range<usize>,
) -> Result<Vec<(usize, usize, f64)>> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, "time_s,index,screen,x,y,z,value")) => {}
        Some((_, header)) => bail!(
            "{}:1: expected the header `time_s,index,screen,x,y,z,value`, found `{header}`",
            csv_path.display()
        ),
        None => bail!("{}: the file is empty", csv_path.display()),
    }
    let mut rows: Vec<(usize, usize, f64)> = Vec::new();
    let mut latest = 0.0f64;
    for (number, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let at = |what: &str| format!("{}:{}: {what}", csv_path.display(), number + 1);
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 7 {
            bail!(at(&format!("expected 7 fields, found {}", fields.len())));
        }
        let time: f64 = fields[0]
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .with_context(|| at(&format!("time_s `{}` is not a time", fields[0])))?;
        let index: usize = fields[1]
            .trim()
            .parse()
            .with_context(|| at(&format!("index `{}` is not an LED index", fields[1])))?;
        let value: f64 = fields[6]
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| (0.0..=1.0).contains(v))
            .with_context(|| at(&format!("value `{}` is not in [0, 1]", fields[6])))?;
        let shown_time = crate::input::shown(time);
        let at_fps = time * fps;
        // Compared as numbers first: a time of 1e308 is no frame index.
        if !(at_fps.round() >= range.start as f64 && at_fps.round() < range.end as f64) {
            bail!(at(&format!(
                "time_s {shown_time} is frame {}, outside the movie's frames {}..{}",
                crate::input::shown(at_fps.round()),
                range.start,
                range.end
            )));
        }
        // A movie writes every change at its frame's time, in order: another time is a
        // schedule edited by hand or made for another frame rate.
        if (at_fps - at_fps.round()).abs() > FRAME_TIME_SLACK {
            bail!(at(&format!(
                "time_s {shown_time} is not a frame's time at {} fps (it falls at frame {at_fps:.2}); was the schedule made for another frame rate?",
                crate::input::shown(fps)
            )));
        }
        if time < latest {
            bail!(at(&format!(
                "time_s {shown_time} comes before the {} s of a line above: the changes must be in time order",
                crate::input::shown(latest)
            )));
        }
        let frame = at_fps.round() as usize;
        // A movie writes a frame's changes at one time: two times that fall in one frame
        // mean a frame rate far from the schedule's (a frame lasting hours at 1e-6 fps).
        if rows.last().is_some_and(|last| last.0 == frame) && time - latest > SAME_TIME {
            bail!(at(&format!(
                "time_s {shown_time} and the {} s of a line above are both frame {frame} at {} fps; was the schedule made for another frame rate?",
                crate::input::shown(latest),
                crate::input::shown(fps)
            )));
        }
        latest = time;
        rows.push((frame, index, value));
    }
    Ok(rows)
}

/// What playing a track did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Playback {
    /// Changes acknowledged within their frame.
    pub on_time: usize,
    /// `(frame, milliseconds late)`: changes acknowledged after their frame had ended
    /// (resent at a later frame, or a slow link).
    pub late: Vec<(usize, f64)>,
    /// `(frame, why)`: changes never delivered (a newer one overtook them, or the movie
    /// ended).
    pub dropped: Vec<(usize, String)>,
}

/// Plays `track` from `start`: at each frame's time (`start + (k - first) / fps`) it calls
/// `show(k)` (the projector image goes up first), then sends the drive that frame changes
/// to, or a change still owed, with `send`. Never sends a change before its frame.
pub fn play(
    track: &MovieTrack,
    start: Instant,
    show: &mut dyn FnMut(usize) -> Result<()>,
    send: &mut dyn FnMut(&[f64]) -> Result<()>,
) -> Result<Playback> {
    let mut playback = Playback::default();
    let period = 1.0 / track.fps;
    let mut changes = track.changes.iter().peekable();
    // A change not yet delivered: its frame and drive.
    let mut owed: Option<(usize, &Vec<f64>)> = None;
    let mut retrying = false;
    // Behind by less than this, a frame is as good as on time: the scheduler's own slips
    // on a busy machine.
    let catch_up = Duration::from_secs_f64(period).max(Duration::from_millis(100));
    for k in track.frames.clone() {
        let due = start + Duration::from_secs_f64((k - track.frames.start) as f64 * period);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        show(k)?;
        if let Some(&(frame, drive)) = changes.peek().filter(|(f, _)| *f == k) {
            changes.next();
            if let Some((old, _)) = owed.replace((*frame, drive)) {
                playback
                    .dropped
                    .push((old, format!("overtaken by frame {k}'s change")));
            }
        }
        let Some((frame, drive)) = owed else {
            continue;
        };
        // A failed send took its tries' time: the frames catch up with the clock before it
        // is tried again, so that a silent device slows the movie by one send's tries at a
        // time, not by every frame's.
        if retrying && Instant::now() > due + catch_up {
            continue;
        }
        match send(drive) {
            Ok(()) => {
                let frame_end = start
                    + Duration::from_secs_f64((frame + 1 - track.frames.start) as f64 * period);
                let now = Instant::now();
                match now.checked_duration_since(frame_end) {
                    Some(late) => playback.late.push((frame, late.as_secs_f64() * 1e3)),
                    None => playback.on_time += 1,
                }
                owed = None;
                retrying = false;
            }
            // An echoing port delivers nothing, whatever is tried: the movie would show
            // without its LEDs and say so at every frame.
            Err(error)
                if matches!(
                    error.downcast_ref::<super::link::LinkError>(),
                    Some(super::link::LinkError::Echo { .. })
                ) =>
            {
                return Err(error.context(format!("frame {k}: the LED change of frame {frame}")));
            }
            Err(error) => {
                let then = if k + 1 < track.frames.end {
                    "it is sent again at the next frame on time"
                } else {
                    "this was the movie's last frame, so it is not sent again"
                };
                eprintln!(
                    "frame {k}: the LED change of frame {frame} was not delivered ({error:#}); {then}"
                );
                retrying = true;
            }
        }
    }
    if let Some((frame, _)) = owed {
        playback
            .dropped
            .push((frame, "the movie ended before the link delivered it".into()));
    }
    Ok(playback)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track() -> MovieTrack {
        MovieTrack {
            scene_digest: None,
            fps: 100.0,
            frames: 10..20,
            changes: vec![
                (10, vec![0.0, 0.5]),
                (13, vec![1.0, 0.5]),
                (14, vec![1.0, 0.0]),
            ],
        }
    }

    #[test]
    fn a_schedule_cut_short_or_for_more_leds_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let report = r#"{"fps": 10.0, "frames_range": [0, 2], "leds": 3}"#;
        std::fs::write(dir.path().join("report.json"), report).unwrap();
        let schedule = |rows: &[&str]| {
            let mut text = String::from("time_s,index,screen,x,y,z,value\n");
            for row in rows {
                text.push_str(row);
                text.push('\n');
            }
            std::fs::write(dir.path().join("leds.csv"), text).unwrap();
            MovieTrack::read(dir.path()).map_err(|e| format!("{e:#}"))
        };
        let row = |t: f64, k: usize, v: f64| format!("{t},{k},wall,0,0,0,{v}");
        let whole = [
            row(0.0, 0, 0.5),
            row(0.0, 1, 0.0),
            row(0.0, 2, 1.0),
            row(0.1, 1, 0.25),
        ];
        let whole: Vec<&str> = whole.iter().map(String::as_str).collect();
        let track = schedule(&whole).unwrap();
        assert_eq!(
            track.changes,
            [(0, vec![0.5, 0.0, 1.0]), (1, vec![0.5, 0.25, 1.0])]
        );
        // Cut after two of the first frame's rows: a smaller array it must not play as.
        let error = schedule(&whole[..2]).unwrap_err();
        assert!(
            error.contains("must set every LED (found 2 of 3)"),
            "{error}"
        );
        // Three rows, but LED 0 twice and LED 2 not at all.
        let error = schedule(&[whole[0], whole[1], whole[0]]).unwrap_err();
        assert!(error.contains("sets LED 0 twice"), "{error}");
        // A later frame that changes one LED to two values.
        let error =
            schedule(&[whole[0], whole[1], whole[2], whole[3], "0.1,1,wall,0,0,0,1"]).unwrap_err();
        assert!(error.contains("frame 1 changes LED 1 twice"), "{error}");
        let error = schedule(&[whole[0], whole[1], whole[2], "0.1,3,wall,0,0,0,1"]).unwrap_err();
        assert!(
            error.contains("LED 3 is set") && error.contains("3 LEDs"),
            "{error}"
        );
        // A change between frames (made for another frame rate), or one listed after a
        // later one (edited by hand): named with its line, not played at some frame.
        let error = schedule(&[whole[0], whole[1], whole[2], "0.05,1,wall,0,0,0,1"]).unwrap_err();
        assert!(
            error.contains("leds.csv:5: time_s 0.05 is not a frame's time at 10 fps"),
            "{error}"
        );
        let error = schedule(&[whole[0], whole[1], whole[3], whole[2]]).unwrap_err();
        assert!(
            error.contains("leds.csv:5: time_s 0 comes before the 0.1 s of a line above"),
            "{error}"
        );
        // Times rounded to the millisecond still fall on their frames.
        let rounded = schedule(&[whole[0], whole[1], whole[2], "0.1001,1,wall,0,0,0,0.25"]);
        assert_eq!(rounded.unwrap().changes, track.changes);
        // A report whose frame rate makes both times one frame (a frame of 17 minutes).
        let slow = r#"{"fps": 1e-3, "frames_range": [0, 2], "leds": 3}"#;
        std::fs::write(dir.path().join("report.json"), slow).unwrap();
        let error = schedule(&whole).unwrap_err();
        assert!(
            error.contains("leds.csv:5: time_s 0.1 and the 0 s of a line above are both frame 0"),
            "{error}"
        );
        // Slower still, or faster than any projector, the report is refused for it.
        for fps in ["1e-6", "1e-300", "1e6"] {
            let report = format!(r#"{{"fps": {fps}, "frames_range": [0, 2], "leds": 3}}"#);
            std::fs::write(dir.path().join("report.json"), report).unwrap();
            let error = schedule(&whole).unwrap_err();
            assert!(error.contains("field `fps`"), "{fps}: {error}");
        }
        // Frames the report does not list, or more LEDs than a frame can carry.
        for (report, needle) in [
            (
                r#"{"fps": 10.0, "frames_range": [0, 1000000000000], "leds": 3, "frames": [{}, {}]}"#,
                "spans 1000000000000 frames, but `frames` lists 2",
            ),
            (
                r#"{"fps": 10.0, "frames_range": [0, 2], "leds": 9223372036854775807}"#,
                "an LED array carries at most 65535",
            ),
        ] {
            std::fs::write(dir.path().join("report.json"), report).unwrap();
            let error = schedule(&whole).unwrap_err();
            assert!(error.contains(needle), "{error}");
        }
    }

    #[test]
    fn changes_go_out_at_their_frame_after_the_image() {
        let mut log = Vec::new();
        let started = Instant::now();
        let log_cell = std::cell::RefCell::new(&mut log);
        let playback = play(
            &track(),
            started,
            &mut |k| {
                log_cell.borrow_mut().push(format!("show {k}"));
                Ok(())
            },
            &mut |d| {
                log_cell.borrow_mut().push(format!("send {d:?}"));
                Ok(())
            },
        )
        .unwrap();
        assert!(
            started.elapsed() >= Duration::from_millis(90),
            "paced at 100 fps"
        );
        assert_eq!(log[0], "show 10");
        assert_eq!(log[1], "send [0.0, 0.5]");
        let at = |s: &str| log.iter().position(|l| l == s).unwrap();
        assert_eq!(at("send [1.0, 0.5]"), at("show 13") + 1);
        assert_eq!(at("send [1.0, 0.0]"), at("show 14") + 1);
        assert_eq!(playback.on_time + playback.late.len(), 3);
        assert!(playback.dropped.is_empty());
    }

    #[test]
    fn a_failed_change_is_resent_late_and_an_overtaken_one_dropped() {
        let mut attempts = 0;
        let playback = play(&track(), Instant::now(), &mut |_| Ok(()), &mut |d| {
            attempts += 1;
            // The first change fails once; frame 13's fails until 14 overtakes it.
            if (attempts == 1) || d == [1.0, 0.5] {
                bail!("no reply")
            }
            Ok(())
        })
        .unwrap();
        assert_eq!(playback.late.len(), 1, "{playback:?}");
        assert_eq!(playback.late[0].0, 10);
        assert_eq!(playback.dropped.len(), 1, "{playback:?}");
        assert_eq!(playback.dropped[0].0, 13);
    }

    #[test]
    fn an_echoing_port_stops_the_movie_at_its_first_change() {
        let mut attempts = 0;
        let error = play(&track(), Instant::now(), &mut |_| Ok(()), &mut |_| {
            attempts += 1;
            Err(super::super::link::LinkError::Echo {
                port: "/dev/ttyLOOP".into(),
            }
            .into())
        })
        .unwrap_err();
        assert_eq!(attempts, 1);
        let message = format!("{error:#}");
        assert!(
            message.contains("frame 10: the LED change of frame 10") && message.contains("echoes"),
            "{message}"
        );
    }

    /// A silent device, whose every send takes longer to fail than the whole movie lasts:
    /// the frames keep to the clock after the first try, instead of each waiting for one.
    #[test]
    fn a_silent_device_is_retried_only_when_the_frames_are_on_time() {
        let mut attempts = 0;
        let playback = play(&track(), Instant::now(), &mut |_| Ok(()), &mut |_| {
            attempts += 1;
            std::thread::sleep(Duration::from_millis(300));
            bail!("no reply")
        })
        .unwrap();
        // Ten frames of 10 ms: after the first try every frame is overdue.
        assert_eq!(attempts, 1, "{attempts} tries");
        assert_eq!(playback.on_time, 0);
        assert!(!playback.dropped.is_empty());
    }
}
