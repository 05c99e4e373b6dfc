//! The exact state of the screen between two pieces of a movie (`--state FILE`): every
//! patch's and every coating node's reflectance, the LED drive, the planner's plan and the
//! last radiosity (which starts the next forward solve), so that a piece resumed from it
//! renders the same frames as one run straight through.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::FrameSource;
use crate::model::RgbField;
use crate::model::devices::{CoatingField, PhcMaterial, UvField};
use crate::simulate::Simulator;

/// What the file starts with, so that another JSON file is not taken for a state.
const FORMAT: &str = "interreflect movie state 1";

/// Holds the movie state at `path` for one run: while a run holds it, another run given
/// the same `--state` is refused, so that two pieces cannot start from one state at once
/// (an advisory lock on the file, released when the run ends). `None` when there is no
/// state yet to hold, or its file system keeps no locks.
pub fn hold(path: &Path) -> Result<Option<std::fs::File>> {
    // Asked first: opening a pipe would wait for a writer that never comes.
    match crate::input::check_regular(path, u64::MAX) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e)
                .with_context(|| format!("{}: cannot open the movie state", path.display()));
        }
        Ok(_) => {}
    }
    let file = match std::fs::File::open(path) {
        Ok(file) => file,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e)
                .with_context(|| format!("{}: cannot open the movie state", path.display()));
        }
    };
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "{}: the movie state is in use by another run; wait for it to finish, or give this run another --state",
            path.display()
        ),
        Err(std::fs::TryLockError::Error(_)) => Ok(None),
    }
}

/// The screen after a frame.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ScreenState {
    /// [`FORMAT`].
    pub format: String,
    /// The scene's name.
    pub scene: String,
    /// A digest of what the scene builds (screens, projectors, viewer, coating, LEDs,
    /// occluders): a piece of another version of the scene is refused, whatever its name.
    /// Empty in a state written before it was kept.
    #[serde(default)]
    pub scene_digest: String,
    /// The run's planner and method: pieces planned differently are not one movie.
    #[serde(default)]
    pub settings: String,
    /// Its patch count.
    pub patches: usize,
    /// The movie's frame rate.
    pub fps: f64,
    /// The frame that comes next.
    pub next_frame: usize,
    /// Per channel, every patch's reflectance.
    pub patch_reflectance: [Vec<f64>; 3],
    /// Every coating node's reflectance (the viewer's and the projectors' points).
    pub coating: Vec<[f64; 3]>,
    /// The LED drive of the last frame.
    pub drive: Vec<f64>,
    /// The lookahead's plan (empty for greedy) and the frame it starts at.
    pub plan: Vec<Vec<f64>>,
    /// The frame the plan starts at.
    pub plan_start: usize,
    /// Per channel, the last frame's radiosity.
    pub radiosity: Option<[Vec<f64>; 3]>,
    /// The movie's frame count (0 in a state written before it was kept).
    #[serde(default)]
    pub movie_frames: usize,
    /// [`FrameSource::checksum_of`] the last frame shown, frame `next_frame - 1`: with the
    /// frame count, what tells a piece of another movie (whose plan looked ahead at other
    /// frames) from one of this movie.
    #[serde(default)]
    pub last_frame_checksum: Option<u32>,
    /// The file it was read from, for errors that refuse it.
    #[serde(skip)]
    pub source: Option<PathBuf>,
}

impl ScreenState {
    /// The state after the frame before `next_frame`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        simulator: &Simulator,
        fps: f64,
        next_frame: usize,
        reflectance: &RgbField,
        coating: &CoatingField,
        drive: &[f64],
        (plan, plan_start): (&[Vec<f64>], usize),
        radiosity: Option<&RgbField>,
        settings: &str,
    ) -> Self {
        let channels = |f: &RgbField| std::array::from_fn(|c| f[c].to_vec());
        let installation = &simulator.transport.installation;
        Self {
            format: FORMAT.into(),
            scene: installation.name.clone(),
            scene_digest: installation.digest(),
            settings: settings.into(),
            patches: reflectance.len(),
            fps,
            next_frame,
            patch_reflectance: channels(reflectance),
            coating: coating.nodes().copied().collect(),
            drive: drive.to_vec(),
            plan: plan.to_vec(),
            plan_start,
            radiosity: radiosity.map(channels),
            movie_frames: 0,
            last_frame_checksum: None,
            source: None,
        }
    }

    /// Records which movie this state is of: `source`'s frame count and its last frame
    /// shown.
    pub fn of_movie(mut self, source: &FrameSource) -> Result<Self> {
        self.movie_frames = source.len();
        if let Some(last) = self.next_frame.checked_sub(1) {
            self.last_frame_checksum = Some(source.checksum_of(last)?);
        }
        Ok(self)
    }

    /// Refuses a state of another movie than `source`: another frame count, or another
    /// last frame shown (a state written before they were kept passes).
    pub fn check_movie(&self, source: &FrameSource) -> Result<()> {
        if self.movie_frames != 0 && self.movie_frames != source.len() {
            bail!(
                "{} is of a movie of {} frames; {} has {}",
                self.named(),
                self.movie_frames,
                source.name(),
                source.len()
            );
        }
        if let (Some(recorded), Some(last)) =
            (self.last_frame_checksum, self.next_frame.checked_sub(1))
            && last < source.len()
            && source.checksum_of(last)? != recorded
        {
            bail!(
                "{} is of another movie: the frame it last showed is not frame {last} of {}",
                self.named(),
                source.name()
            );
        }
        Ok(())
    }

    /// Reads a state file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::input::read_text(path, crate::input::MAX_STATE_BYTES)
            .with_context(|| format!("{}: cannot read the movie state", path.display()))?;
        let mut state: Self = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a movie state written by --state", path.display()))?;
        if state.format != FORMAT {
            bail!(
                "{}: field `format`: expected \"{FORMAT}\", got \"{}\"",
                path.display(),
                state.format
            );
        }
        state.source = Some(path.to_path_buf());
        Ok(state)
    }

    /// How errors name the state: its file, when it was read from one.
    fn named(&self) -> String {
        match &self.source {
            Some(path) => format!("{}: the movie state", path.display()),
            None => "the movie state".into(),
        }
    }

    /// Writes the state to `path` (atomically). `resumed` says whether the run started from
    /// the state there: a run that found none does not replace one another run wrote
    /// meanwhile (two first pieces of one movie at once), it is refused.
    pub fn save(&self, path: &Path, resumed: bool) -> Result<()> {
        // Through a link to where it points: the user's link stays, its file is replaced.
        let target = match std::fs::read_link(path) {
            Ok(link) => match path.canonicalize() {
                Ok(resolved) => resolved,
                Err(_) => path
                    .parent()
                    .map_or(link.clone(), |folder| folder.join(&link)),
            },
            Err(_) => path.to_path_buf(),
        };
        let text = serde_json::to_string(self)?;
        if resumed {
            crate::output::write_atomically(&target, text.as_bytes())
        } else {
            crate::output::write_new_atomically(&target, text.as_bytes()).with_context(|| {
                format!(
                    "{}: this run started without a movie state and another run wrote one meanwhile; it is kept, and this run's outputs are not written (run the pieces of a movie one after the other)",
                    path.display()
                )
            })
        }
    }

    /// Refuses a state of another scene, frame rate, planner or method, or of another
    /// place in the movie.
    pub fn check(
        &self,
        simulator: &Simulator,
        (fps, settings): (f64, &str),
        first_frame: usize,
    ) -> Result<()> {
        let installation = &simulator.transport.installation;
        let n = installation.patches.len();
        let leds = simulator.transport.led_weights.leds();
        if self.scene != installation.name {
            bail!(
                "{} is of the scene `{}`, this run's is `{}`",
                self.named(),
                self.scene,
                installation.name
            );
        }
        if !self.scene_digest.is_empty() && self.scene_digest != installation.digest() {
            bail!(
                "{} is of another version of the scene `{}` (its screens, projectors, viewer, coating, LEDs or occluders differ)",
                self.named(),
                self.scene
            );
        }
        if !self.settings.is_empty() && self.settings != settings {
            bail!(
                "{} was made with {}; this run has {}",
                self.named(),
                readable_settings(&self.settings),
                readable_settings(settings)
            );
        }
        if self.patches != n {
            bail!(
                "{} is for {} patches, the scene has {n}",
                self.named(),
                self.patches
            );
        }
        for (c, channel) in self.patch_reflectance.iter().enumerate() {
            if channel.len() != n {
                bail!(
                    "{}: field `patch_reflectance[{c}]` holds {} values, one per patch ({n}) expected",
                    self.named(),
                    channel.len()
                );
            }
        }
        self.check_values(&installation.material)?;
        if self.drive.len() != leds {
            bail!(
                "{} drives {} LEDs, the scene has {leds}",
                self.named(),
                self.drive.len()
            );
        }
        if let Some(j) = self.plan.iter().position(|p| p.len() != leds) {
            bail!(
                "{}: field `plan[{j}]` drives {} LEDs, the scene has {leds}",
                self.named(),
                self.plan[j].len()
            );
        }
        // A plan is made at a frame already shown: it cannot start after the next one.
        if !self.plan.is_empty() && self.plan_start > self.next_frame {
            bail!(
                "{}: field `plan_start` is frame {}, after the next frame {} (was the state edited?)",
                self.named(),
                self.plan_start,
                self.next_frame
            );
        }
        if self.fps != fps {
            bail!(
                "{} is at {} fps, this run at {}",
                self.named(),
                crate::input::shown(self.fps),
                crate::input::shown(fps)
            );
        }
        if self.next_frame != first_frame {
            bail!(
                "{} ends before frame {}, but --frames-range starts at {first_frame}",
                self.named(),
                self.next_frame
            );
        }
        Ok(())
    }

    /// Refuses a reflectance the coating cannot have or a drive outside `0..=1`: a state
    /// edited by hand or of another coating.
    fn check_values(&self, material: &PhcMaterial) -> Result<()> {
        // The coating's reflectance stays between its bounds; rounding may cross them.
        let slack = 1e-9;
        let within = |c: usize, r: f64| {
            r >= material.r_min[c] * (1.0 - slack) && r <= material.r_max[c] * (1.0 + slack)
        };
        let channels = self.patch_reflectance.iter().enumerate();
        for (c, channel) in channels {
            if let Some((x, r)) = channel.iter().enumerate().find(|&(_, &r)| !within(c, r)) {
                bail!(
                    "{}: field `patch_reflectance[{c}][{x}]`: {} is outside the coating's range {}..={} for that channel",
                    self.named(),
                    crate::input::shown(*r),
                    material.r_min[c],
                    material.r_max[c]
                );
            }
        }
        for (k, node) in self.coating.iter().enumerate() {
            if let Some(c) = (0..3).find(|&c| !within(c, node[c])) {
                bail!(
                    "{}: field `coating[{k}][{c}]`: {} is outside the coating's range {}..={} for that channel",
                    self.named(),
                    crate::input::shown(node[c]),
                    material.r_min[c],
                    material.r_max[c]
                );
            }
        }
        for (c, channel) in self.radiosity.iter().flatten().enumerate() {
            if channel.len() != self.patches {
                bail!(
                    "{}: field `radiosity[{c}]` holds {} values, one per patch ({}) expected",
                    self.named(),
                    channel.len(),
                    self.patches
                );
            }
            if let Some((x, b)) = channel
                .iter()
                .enumerate()
                .find(|&(_, &b)| !(b.is_finite() && b >= 0.0))
            {
                bail!(
                    "{}: field `radiosity[{c}][{x}]`: {} is not a radiosity (finite, at least 0)",
                    self.named(),
                    crate::input::shown(*b)
                );
            }
        }
        let drives = std::iter::once(("drive".to_string(), &self.drive)).chain(
            self.plan
                .iter()
                .enumerate()
                .map(|(j, p)| (format!("plan[{j}]"), p)),
        );
        for (field, values) in drives {
            if let Some((k, v)) = values
                .iter()
                .enumerate()
                .find(|&(_, &v)| !(0.0..=1.0).contains(&v))
            {
                bail!(
                    "{}: field `{field}[{k}]`: {} is outside 0..=1",
                    self.named(),
                    crate::input::shown(*v)
                );
            }
        }
        Ok(())
    }

    /// The patches' reflectance.
    pub fn reflectance(&self) -> RgbField {
        RgbField::from_channels(self.patch_reflectance.clone())
    }

    /// Refuses a saved radiosity above `bound`, the most any patch can reach on this
    /// screen: such a start would overflow the solve it begins, far from the file.
    pub fn check_radiosity_bound(&self, bound: f64) -> Result<()> {
        for (c, channel) in self.radiosity.iter().flatten().enumerate() {
            if let Some((x, b)) = channel.iter().enumerate().find(|&(_, &b)| b > bound) {
                bail!(
                    "{}: field `radiosity[{c}][{x}]`: {} is more than any patch of this screen can reach ({}, every projector at full white and the light inter-reflected without loss)",
                    self.named(),
                    crate::input::shown(*b),
                    crate::input::shown(bound)
                );
            }
        }
        Ok(())
    }

    /// The last radiosity, when there was a frame.
    pub fn warm_radiosity(&self) -> Option<RgbField> {
        self.radiosity.clone().map(RgbField::from_channels)
    }

    /// The coating's nodes on `uv`'s grid.
    pub fn coating(&self, material: &PhcMaterial, uv: &UvField) -> Result<CoatingField> {
        let mut coating = CoatingField::unexposed(material, uv);
        if !coating.set_nodes(&self.coating) {
            bail!(
                "{} has {} coating nodes, the scene {}",
                self.named(),
                self.coating.len(),
                coating.nodes().count()
            );
        }
        Ok(coating)
    }
}

/// A state's planner settings (kept as the planner's debug form, which every saved state
/// compares) as a message shows them: `the lookahead planner (horizon_s 8, ...)`.
fn readable_settings(settings: &str) -> String {
    const LOOKAHEAD: &str = "Lookahead(LookaheadOptions { ";
    let settings = settings.replace("Greedy", "the greedy planner");
    let Some(start) = settings.find(LOOKAHEAD) else {
        return settings;
    };
    let fields_start = start + LOOKAHEAD.len();
    let Some(length) = settings[fields_start..].find(" })") else {
        return settings;
    };
    let fields: Vec<String> = settings[fields_start..fields_start + length]
        .split(", ")
        .map(|field| match field.split_once(": ") {
            Some((name, value)) => {
                let value = value.strip_suffix(".0").unwrap_or(value);
                match name.strip_suffix("_s") {
                    Some(name) => format!("{} {value} s", name.replace('_', " ")),
                    None => format!("{} {value}", name.replace('_', " ")),
                }
            }
            None => field.to_string(),
        })
        .collect();
    format!(
        "{}the lookahead planner ({}){}",
        &settings[..start],
        fields.join(", "),
        &settings[fields_start + length + 3..]
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn planner_settings_read_as_words() {
        assert_eq!(
            super::readable_settings(
                "Lookahead(LookaheadOptions { horizon_s: 8.0, control_interval_s: 0.5, max_iterations: 30 }), method projection"
            ),
            "the lookahead planner (horizon 8 s, control interval 0.5 s, max iterations 30), method projection"
        );
        assert_eq!(
            super::readable_settings("Greedy, method proposed"),
            "the greedy planner, method proposed"
        );
    }

    use super::*;

    /// A state held by one run is refused to another until the first lets it go; a state
    /// not yet written holds nothing.
    #[test]
    fn a_state_in_use_by_another_run_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.json");
        assert!(hold(&path).unwrap().is_none());
        std::fs::write(&path, "{}").unwrap();
        let first = hold(&path).unwrap().expect("a state file is held");
        let refused = hold(&path).unwrap_err().to_string();
        assert!(
            refused.contains("state.json") && refused.contains("in use by another run"),
            "{refused}"
        );
        drop(first);
        assert!(hold(&path).unwrap().is_some());
    }

    /// A state kept behind a link (shared between machines, say) is written where the
    /// link points; the link stays.
    #[cfg(unix)]
    #[test]
    fn a_state_saved_through_a_link_replaces_its_file_not_the_link() {
        let dir = tempfile::tempdir().unwrap();
        let shared = dir.path().join("shared");
        std::fs::create_dir(&shared).unwrap();
        let link = dir.path().join("state.json");
        std::os::unix::fs::symlink("shared/state.json", &link).unwrap();
        let state = ScreenState {
            format: FORMAT.into(),
            next_frame: 7,
            ..ScreenState::default()
        };
        // Dangling first, then pointing at the file the first save made.
        for frame in [7, 8] {
            let state = ScreenState {
                next_frame: frame,
                ..state.clone()
            };
            state.save(&link, frame > 7).unwrap();
            assert!(link.symlink_metadata().unwrap().file_type().is_symlink());
            let saved = std::fs::read_to_string(shared.join("state.json")).unwrap();
            assert!(
                saved.contains(&format!("\"next_frame\":{frame}")),
                "{saved}"
            );
        }
    }

    /// Two first pieces of one movie at once: the one that finishes second is refused, and
    /// the state the first wrote stays.
    #[test]
    fn a_first_piece_does_not_replace_a_state_another_run_wrote_meanwhile() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.json");
        let state = |next_frame| ScreenState {
            format: FORMAT.into(),
            next_frame,
            ..ScreenState::default()
        };
        state(10).save(&path, false).unwrap();
        let refused = format!("{:#}", state(20).save(&path, false).unwrap_err());
        assert!(
            refused.contains("state.json") && refused.contains("another run wrote one meanwhile"),
            "{refused}"
        );
        let kept = std::fs::read_to_string(&path).unwrap();
        assert!(kept.contains("\"next_frame\":10"), "{kept}");
        // Nothing of the refused write is left beside it.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // A resumed piece replaces the state it started from.
        state(20).save(&path, true).unwrap();
        assert!(
            std::fs::read_to_string(&path)
                .unwrap()
                .contains("\"next_frame\":20")
        );
    }

    #[test]
    fn a_pipe_as_the_state_is_refused_not_waited_on() {
        let dir = tempfile::tempdir().unwrap();
        let pipe = dir.path().join("state.fifo");
        let made = std::process::Command::new("mkfifo").arg(&pipe).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo");
        // On a thread: opened, a pipe would block the test until a writer came.
        let (sender, receiver) = std::sync::mpsc::channel();
        let asked = pipe.clone();
        std::thread::spawn(move || sender.send(hold(&asked).map(|_| ())).unwrap());
        let held = receiver
            .recv_timeout(std::time::Duration::from_secs(20))
            .expect("hold returned");
        let message = format!("{:#}", held.unwrap_err());
        assert!(
            message.contains("state.fifo") && message.contains("not a regular file"),
            "{message}"
        );
        assert!(hold(&dir.path().join("none.json")).unwrap().is_none());
    }

    #[test]
    fn values_the_coating_cannot_have_are_named_with_their_field() {
        let material = PhcMaterial {
            r_max: [0.8; 3],
            r_min: [0.4; 3],
            sensitivity: 1.0,
            recovery_rate: 0.1,
        };
        let good = ScreenState {
            format: FORMAT.into(),
            patches: 2,
            patch_reflectance: [vec![0.8, 0.4], vec![0.6, 0.6], vec![0.5, 0.7]],
            coating: vec![[0.8, 0.6, 0.4]],
            drive: vec![0.0, 1.0],
            plan: vec![vec![0.5, 0.5]],
            radiosity: Some([vec![0.0, 2.0], vec![1.0, 1.0], vec![1.0, 1.0]]),
            source: Some(PathBuf::from("state.json")),
            ..ScreenState::default()
        };
        assert!(good.check_values(&material).is_ok());
        let refused = |edit: &dyn Fn(&mut ScreenState), needle: &str| {
            let mut state = good.clone();
            edit(&mut state);
            let message = format!("{:#}", state.check_values(&material).unwrap_err());
            assert!(
                message.contains("state.json") && message.contains(needle),
                "{message}"
            );
        };
        refused(
            &|s| s.patch_reflectance[2][1] = 5.0,
            "`patch_reflectance[2][1]`: 5 is outside",
        );
        refused(
            &|s| s.patch_reflectance[0][0] = 0.3,
            "`patch_reflectance[0][0]`: 0.3",
        );
        refused(&|s| s.coating[0][1] = f64::NAN, "`coating[0][1]`: NaN");
        refused(&|s| s.drive[1] = 1.5, "`drive[1]`: 1.5 is outside 0..=1");
        refused(&|s| s.plan[0][0] = -0.1, "`plan[0][0]`");
        refused(
            &|s| s.radiosity.as_mut().unwrap()[1][0] = f64::INFINITY,
            "`radiosity[1][0]`: inf",
        );
        refused(
            &|s| s.radiosity.as_mut().unwrap()[0].pop().map(drop).unwrap(),
            "`radiosity[0]` holds 1 values",
        );
        // Finite, but beyond what the screen can reach: refused before it starts a solve.
        assert!(good.check_radiosity_bound(2.0).is_ok());
        let mut huge = good.clone();
        huge.radiosity.as_mut().unwrap()[2][1] = 1e308;
        let message = format!("{:#}", huge.check_radiosity_bound(2.0).unwrap_err());
        assert!(
            message.contains("state.json")
                && message.contains("`radiosity[2][1]`: 1e308 is more than any patch"),
            "{message}"
        );
    }
}
