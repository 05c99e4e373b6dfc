//! Which LED drive each frame of a movie gets.
//!
//! Every distinct content of the movie has an [`Ideal`]: the steady-state solution a
//! method finds for it (its reflectance, the LED drive that displays it, and how much a
//! reflectance error costs on each patch). The screen cannot jump to it: its reflectance
//! relaxes at the rate `b (1 + s l)`.
//!
//! * `greedy` drives the LEDs at the current frame's ideal drive;
//! * `lookahead` plans the drive over a receding horizon: piecewise constant over control
//!   intervals, it minimises the summed MSE of the coming frames by projected, diagonally
//!   scaled gradient steps, the gradient by back-propagation through the closed-form
//!   kinetics and each step's length from the Gauss–Newton curvature along it (a forward
//!   tangent pass). Then it applies the first interval and plans again. It starts switching
//!   before a cut, and it may over-drive (full UV darkens faster than the drive that holds
//!   the target).
//!
//! A frame's MSE as a function of the reflectance `r` on the screen is modelled to second
//! order around its content's ideal `rho`:
//! `MSE(r) ~ MSE(rho) + g . (r - rho) + 1/2 (r - rho)' diag(h) (r - rho)`, with the exact
//! gradient `g` of the compensated frame's MSE (by the adjoint,
//! [`reflectance_sensitivity`](crate::optimisation::reflectance_sensitivity)) and a
//! Gauss–Newton curvature `h`. The gradient matters: a heuristic's ideal is not the best
//! reflectance for its content, and the planner may keep the screen where the frames come
//! out better. The curvature is piecewise: over the reflectances at which the projector
//! alone still gives a patch its light (the compensated range of
//! [`reflectance_model`](crate::optimisation::reflectance_model)) it is the small one of
//! what the compensation leaves (at least a tenth of the full one, so that the plan's end
//! does not depend on where the screen came from), beyond them the full one of light that
//! no longer follows.

mod lookahead;

use std::ops::Range;
use std::time::Instant;

use lookahead::{optimise, samples};

use crate::devices::{LedWeights, PhcMaterial};
use crate::field::RgbField;
use crate::optimisation::CompensatedRange;

/// The steady-state solution for one content of the movie.
#[derive(Clone, Debug)]
pub struct Ideal {
    /// The reflectance it wants.
    pub reflectance: RgbField,
    /// The LED drive that displays that reflectance at steady state, in [0, 1].
    pub led_values: Vec<f64>,
    /// `dMSE/dr` per patch and channel at `reflectance`.
    pub gradient: RgbField,
    /// The curvature `d2 MSE / dr2` per patch and channel (Gauss–Newton, non-negative),
    /// where the projector no longer compensates.
    pub curvature: RgbField,
    /// The reflectances per patch and channel at which the projector alone still gives the
    /// patch its light, and the smaller curvature there
    /// ([`reflectance_model`](crate::optimisation::reflectance_model)).
    pub compensated: CompensatedRange,
}

impl Ideal {
    /// The frame's MSE model on patch `x`, channel `c`. Inside the compensated range the
    /// curvature is at least [`COMPENSATED_CURVATURE_FLOOR`] of the full one.
    fn at(&self, c: usize, x: usize) -> PatchModel {
        let full = self.curvature[c][x];
        let inside = self.compensated.curvature[c][x].max(COMPENSATED_CURVATURE_FLOOR * full);
        PatchModel {
            reflectance: self.reflectance[c][x],
            gradient: self.gradient[c][x],
            low: self.compensated.low[c][x],
            high: self.compensated.high[c][x],
            inside,
            clipped: (full - inside).max(0.0),
        }
    }
}

/// The least curvature inside a compensated range, as a fraction of the full one: with
/// none, reflectances the frame is indifferent to leave the plan's end to its history.
const COMPENSATED_CURVATURE_FLOOR: f64 = 0.1;

/// An ideal's second-order model of a frame's MSE on one patch and channel.
#[derive(Clone, Copy)]
struct PatchModel {
    reflectance: f64,
    gradient: f64,
    /// The compensated range: the reflectances at which the projector alone still gives
    /// the patch its light.
    low: f64,
    high: f64,
    /// The curvature inside the compensated range.
    inside: f64,
    /// What is added to it beyond the range, where the light clips.
    clipped: f64,
}

impl PatchModel {
    /// How far `r` lies outside the compensated range (negative below it).
    fn beyond(self, r: f64) -> f64 {
        if r < self.low {
            r - self.low
        } else if r > self.high {
            r - self.high
        } else {
            0.0
        }
    }

    /// The change of the frame's MSE when the screen has `r` instead of the ideal's
    /// reflectance, and its derivative in `r`: quadratic with the compensated curvature,
    /// and steeper beyond the range where the light clips.
    fn excess(self, r: f64) -> (f64, f64) {
        let (e, d) = (r - self.reflectance, self.beyond(r));
        let (g, inside, clipped) = (self.gradient, self.inside, self.clipped);
        (
            g * e + 0.5 * inside * e * e + 0.5 * clipped * d * d,
            g + inside * e + clipped * d,
        )
    }

    /// The Gauss–Newton curvature at `r`.
    fn curvature_at(self, r: f64) -> f64 {
        if self.beyond(r) == 0.0 {
            self.inside
        } else {
            self.inside + self.clipped
        }
    }
}

/// A movie's planning problem.
#[derive(Clone, Copy)]
pub struct Schedule<'a> {
    /// The coating.
    pub material: &'a PhcMaterial,
    /// The LEDs' influence `w_kx`.
    pub led_weights: &'a LedWeights,
    /// Frames per second.
    pub fps: f64,
    /// Where the planner finds the ideal of each frame it reads.
    pub ideals: &'a dyn Ideals,
    /// One past the last frame the planner may look at: the movie's end, or the end of the
    /// frames a piece of it holds.
    pub end: usize,
}

impl Schedule<'_> {
    fn ideal(&self, frame: usize) -> &Ideal {
        self.ideals.ideal(frame)
    }
}

/// The ideals of a movie's frames, as a planner reads them. A movie run solves them as the
/// planner comes to need them ([`PlannerState::frames_read`]) and lets them go once their
/// frames are past, so that a long movie never holds them all.
pub trait Ideals: Sync {
    /// The ideal of movie frame `frame`. Asked only for the frames
    /// [`PlannerState::frames_read`] names for the frame being driven.
    fn ideal(&self, frame: usize) -> &Ideal;
}

/// Every frame's ideal from a table: frame `first + i` shows content `content[i]`.
pub struct IdealTable<'a> {
    /// The ideal of every content.
    pub ideals: &'a [Ideal],
    /// The frame `content[0]` is.
    pub first: usize,
    /// Per frame from `first` on, its content's index into `ideals`.
    pub content: &'a [usize],
}

impl IdealTable<'_> {
    /// One past the last frame the table holds.
    pub fn end(&self) -> usize {
        self.first + self.content.len()
    }
}

impl Ideals for IdealTable<'_> {
    fn ideal(&self, frame: usize) -> &Ideal {
        &self.ideals[self.content[frame - self.first]]
    }
}

/// Settings of the `lookahead` planner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LookaheadOptions {
    /// How far ahead it plans, seconds.
    pub horizon_s: f64,
    /// How long each planned drive is held (and how often it plans again), seconds; at
    /// least one frame.
    pub control_interval_s: f64,
    /// Gradient steps per plan.
    pub max_iterations: usize,
}

impl LookaheadOptions {
    /// The defaults for `material`: a horizon of two switching times (or `horizon_s`), a
    /// control interval of an eighth of a switching time.
    pub fn for_material(material: &PhcMaterial, horizon_s: Option<f64>) -> Self {
        let switching = switching_time(material);
        Self {
            horizon_s: horizon_s.unwrap_or(2.0 * switching),
            control_interval_s: switching / 8.0,
            max_iterations: 30,
        }
    }
}

/// The time the coating takes to switch most of the way without UV: three recovery time
/// constants (95 %), `3 / b` (how a scene's `switching_time_s` sets `b`).
pub fn switching_time(material: &PhcMaterial) -> f64 {
    3.0 / material.recovery_rate
}

/// How the LED drive of each frame is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Planner {
    /// Each frame's own ideal drive.
    Greedy,
    /// A receding horizon over the coming frames.
    Lookahead(LookaheadOptions),
}

impl Planner {
    /// The name used on the command line and in reports.
    pub fn name(&self) -> &'static str {
        match self {
            Planner::Greedy => "greedy",
            Planner::Lookahead(_) => "lookahead",
        }
    }

    /// How many frames from the one it drives the planner looks at (that one included):
    /// the frames whose ideals a movie, or a piece of one, must have solved.
    pub fn frames_ahead(&self, fps: f64) -> usize {
        match self {
            Planner::Greedy => 1,
            Planner::Lookahead(options) => options.frames_ahead(fps),
        }
    }
}

/// A planner at work: the drive of each frame in turn, and the plan it keeps between
/// frames.
#[derive(Clone, Debug)]
pub struct PlannerState {
    planner: Planner,
    /// The planned drive per control interval, the first beginning at `plan_start`.
    plan: Vec<Vec<f64>>,
    plan_start: usize,
    /// Milliseconds spent planning so far.
    pub planning_ms: f64,
    /// Plans made so far.
    pub plans: usize,
}

impl PlannerState {
    /// A planner with no plan yet.
    pub fn new(planner: Planner) -> Self {
        Self {
            planner,
            plan: Vec::new(),
            plan_start: 0,
            planning_ms: 0.0,
            plans: 0,
        }
    }

    /// The plan kept between frames (drive per interval) and the frame it starts at: what
    /// a saved state must carry for a resumed run to repeat the same frames.
    pub fn plan(&self) -> (&[Vec<f64>], usize) {
        (&self.plan, self.plan_start)
    }

    /// Restores a plan saved by [`plan`](Self::plan).
    pub fn restore(&mut self, plan: Vec<Vec<f64>>, plan_start: usize) {
        self.plan = plan;
        self.plan_start = plan_start;
    }

    /// The LED drive for `frame`, given the reflectance on the screen before it.
    pub fn drive(&mut self, schedule: &Schedule, frame: usize, reflectance: &RgbField) -> Vec<f64> {
        let Planner::Lookahead(options) = self.planner else {
            return schedule.ideal(frame).led_values.clone();
        };
        let interval = interval_frames(&options, schedule.fps);
        if self.plans_at(frame, interval) {
            let started = Instant::now();
            let initial = self.initial_plan(schedule, &options, frame, interval);
            self.plan = optimise(schedule, &options, frame, interval, reflectance, initial);
            self.plan_start = frame;
            self.planning_ms += started.elapsed().as_secs_f64() * 1e3;
            self.plans += 1;
        }
        self.plan[0].clone()
    }

    /// The frames whose ideals [`drive`](Self::drive) reads to drive `frame` of a movie at
    /// `fps` whose schedule ends at `end`: the frame itself for `greedy`; for `lookahead`
    /// none while its plan holds, else the middle of every control interval of the new
    /// horizon and the frames its cost is sampled at. Ascending, without repeats.
    pub fn frames_read(&self, frame: usize, end: usize, fps: f64) -> Vec<usize> {
        let Planner::Lookahead(options) = self.planner else {
            return vec![frame];
        };
        let interval = interval_frames(&options, fps);
        if !self.plans_at(frame, interval) {
            return Vec::new();
        }
        let mut frames: Vec<usize> = horizon_intervals(&options, fps, end, frame, interval)
            .iter()
            .flat_map(|frames| {
                let middle = (frames.start + frames.end) / 2;
                samples(frames).into_iter().map(|(k, _)| k).chain([middle])
            })
            .collect();
        frames.sort_unstable();
        frames.dedup();
        frames
    }

    /// Whether driving `frame` makes a new plan: there is none, or the one kept has run out.
    fn plans_at(&self, frame: usize, interval: usize) -> bool {
        self.plan.is_empty()
            || !(self.plan_start..self.plan_start.saturating_add(interval)).contains(&frame)
    }

    /// The starting guess of a plan from `frame`: the previous plan moved on where it
    /// reaches, each interval's ideal drive beyond it.
    fn initial_plan(
        &self,
        schedule: &Schedule,
        options: &LookaheadOptions,
        frame: usize,
        interval: usize,
    ) -> Vec<Vec<f64>> {
        let intervals = horizon_intervals(options, schedule.fps, schedule.end, frame, interval);
        let elapsed = (frame.saturating_sub(self.plan_start) / interval.max(1)).max(1);
        intervals
            .iter()
            .enumerate()
            .map(|(j, frames)| {
                let previous = (!self.plan.is_empty() && frame > self.plan_start)
                    .then(|| self.plan.get(j + elapsed))
                    .flatten();
                previous.cloned().unwrap_or_else(|| {
                    let middle = (frames.start + frames.end) / 2;
                    schedule.ideal(middle).led_values.clone()
                })
            })
            .collect()
    }
}

impl LookaheadOptions {
    /// How many frames a plan made at one frame covers, that frame included: its horizon,
    /// and at least one control interval.
    pub fn frames_ahead(&self, fps: f64) -> usize {
        let horizon = ((self.horizon_s * fps).ceil() as usize).max(1);
        horizon.max(interval_frames(self, fps))
    }
}

/// Frames per control interval (at least one).
fn interval_frames(options: &LookaheadOptions, fps: f64) -> usize {
    ((options.control_interval_s * fps).round() as usize).max(1)
}

/// The control intervals of a plan from `frame` at `fps`: consecutive frame ranges of
/// `interval` frames covering the horizon (at least one interval), cut at the schedule's
/// `end`.
fn horizon_intervals(
    options: &LookaheadOptions,
    fps: f64,
    end: usize,
    frame: usize,
    interval: usize,
) -> Vec<Range<usize>> {
    let end = frame.saturating_add(options.frames_ahead(fps)).min(end);
    (frame..end)
        .step_by(interval)
        .map(|start| start..(start + interval).min(end))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::temporal::evolve_patches;

    /// Two patches, one LED each; content A wants patch 0 dark, content B patch 1.
    pub(super) fn setup() -> (PhcMaterial, LedWeights, Vec<Ideal>) {
        let material = PhcMaterial {
            r_max: [0.8; 3],
            r_min: [0.4; 3],
            sensitivity: 4.0,
            recovery_rate: 3.0 / 4.0,
        };
        let weights = LedWeights::new(2, 2, vec![1.0, 0.0, 0.0, 1.0]);
        let ideal = |dark: usize| {
            let drive: Vec<f64> = (0..2).map(|k| if k == dark { 0.5 } else { 0.0 }).collect();
            let l = weights.illuminance(&drive);
            let reflectance = RgbField::from_fn(2, |c, x| material.reflectance(c, l[x]));
            Ideal {
                compensated: CompensatedRange {
                    low: reflectance.clone(),
                    high: reflectance.clone(),
                    curvature: RgbField::zeros(2),
                },
                reflectance,
                led_values: drive,
                gradient: RgbField::zeros(2),
                curvature: RgbField::filled(2, [2.0; 3]),
            }
        };
        let ideals = vec![ideal(0), ideal(1)];
        (material, weights, ideals)
    }

    /// The schedule of `table` at `fps` over the material and LEDs of [`setup`].
    pub(super) fn schedule_of<'a>(
        material: &'a PhcMaterial,
        led_weights: &'a LedWeights,
        table: &'a IdealTable<'a>,
        fps: f64,
    ) -> Schedule<'a> {
        Schedule {
            material,
            led_weights,
            fps,
            ideals: table,
            end: table.end(),
        }
    }

    /// Every frame's content from frame 0 on.
    pub(super) fn table<'a>(ideals: &'a [Ideal], content: &'a [usize]) -> IdealTable<'a> {
        IdealTable {
            ideals,
            first: 0,
            content,
        }
    }

    /// The summed weighted reflectance error of a run under `planner`.
    fn run(planner: Planner, schedule: &Schedule) -> f64 {
        let mut state = PlannerState::new(planner);
        let mut r = RgbField::filled(2, schedule.material.r_max);
        let mut cost = 0.0;
        for k in 0..schedule.end {
            let drive = state.drive(schedule, k, &r);
            let l = schedule.led_weights.illuminance(&drive);
            evolve_patches(schedule.material, &mut r, &l, 1.0 / schedule.fps);
            let ideal = schedule.ideal(k);
            for c in 0..3 {
                for x in 0..2 {
                    cost += (r[c][x] - ideal.reflectance[c][x]).powi(2);
                }
            }
        }
        cost
    }

    #[test]
    fn lookahead_switches_before_the_cut_and_costs_less_than_greedy() {
        let (material, weights, ideals) = setup();
        // A for two switching times (8 s), then B for two, at 10 fps.
        let content: Vec<usize> = (0..160).map(|k| usize::from(k >= 80)).collect();
        let frames = table(&ideals, &content);
        let schedule = schedule_of(&material, &weights, &frames, 10.0);
        let greedy = run(Planner::Greedy, &schedule);
        let lookahead = run(
            Planner::Lookahead(LookaheadOptions::for_material(&material, None)),
            &schedule,
        );
        assert!(
            lookahead < 0.9 * greedy,
            "lookahead {lookahead} greedy {greedy}"
        );
        // Before the cut it already drives patch 1's LED (greedy leaves it off till then).
        let mut state = PlannerState::new(Planner::Lookahead(LookaheadOptions::for_material(
            &material, None,
        )));
        let mut r = RgbField::filled(2, material.r_max);
        let mut early = 0.0f64;
        for k in 0..80 {
            let drive = state.drive(&schedule, k, &r);
            if k >= 70 {
                early = early.max(drive[1]);
            }
            let l = weights.illuminance(&drive);
            evolve_patches(&material, &mut r, &l, 0.1);
        }
        assert!(early > 0.05, "drive of LED 1 before the cut: {early}");
    }

    /// Content A wants patch 0 dark; content B, after the cut, is compensated by the
    /// projector at any reflectance between `r_min` and `r_max`. The lookahead keeps much
    /// more of A's drive up to the cut (B loses little by it) than where B wanted its own
    /// reflectance exactly and patch 0 had to recover beforehand.
    #[test]
    fn lookahead_spends_little_on_a_content_the_projector_compensates_anyway() {
        let (material, weights, mut ideals) = setup();
        let content: Vec<usize> = (0..160).map(|k| usize::from(k >= 80)).collect();
        let lookahead = Planner::Lookahead(LookaheadOptions::for_material(&material, None));
        let drive_before_cut = |ideals: &[Ideal]| {
            let frames = table(ideals, &content);
            let schedule = schedule_of(&material, &weights, &frames, 10.0);
            let mut state = PlannerState::new(lookahead);
            let mut r = RgbField::filled(2, material.r_max);
            // The mean drive of the last two seconds before the cut.
            let mut held = 0.0;
            for k in 0..80 {
                let drive = state.drive(&schedule, k, &r);
                if k >= 60 {
                    held += drive[0] / 20.0;
                }
                let l = weights.illuminance(&drive);
                evolve_patches(&material, &mut r, &l, 0.1);
            }
            held
        };
        ideals[1].reflectance = RgbField::filled(2, material.r_max);
        ideals[1].led_values = vec![0.0, 0.0];
        let wanting = drive_before_cut(&ideals);
        assert!(
            wanting < 0.4,
            "drive of LED 0 before a demanding cut: {wanting}"
        );
        ideals[1].compensated = CompensatedRange {
            low: RgbField::filled(2, material.r_min),
            high: RgbField::filled(2, material.r_max),
            curvature: RgbField::zeros(2),
        };
        let indifferent = drive_before_cut(&ideals);
        assert!(
            indifferent > wanting + 0.1,
            "drive of LED 0 before a cut to content compensated anyway: {indifferent}, to one that wants its reflectance: {wanting}"
        );
    }

    /// The ideals of a table, noting every frame a planner asks for.
    struct Recording<'a> {
        table: IdealTable<'a>,
        asked: std::sync::Mutex<Vec<usize>>,
    }

    impl Ideals for Recording<'_> {
        fn ideal(&self, frame: usize) -> &Ideal {
            self.asked.lock().unwrap().push(frame);
            self.table.ideal(frame)
        }
    }

    #[test]
    fn a_planner_reads_only_the_ideals_it_names_beforehand() {
        let (material, weights, ideals) = setup();
        // 30 fps, a 4 s horizon of 0.5 s intervals: each plan samples 8 of every 15 frames.
        let content: Vec<usize> = (0..400).map(|k| usize::from((k / 90) % 2 == 1)).collect();
        let options = LookaheadOptions {
            horizon_s: 4.0,
            control_interval_s: 0.5,
            max_iterations: 30,
        };
        for planner in [Planner::Greedy, Planner::Lookahead(options)] {
            let ideals = Recording {
                table: table(&ideals, &content),
                asked: Default::default(),
            };
            let schedule = Schedule {
                material: &material,
                led_weights: &weights,
                fps: 30.0,
                ideals: &ideals,
                end: content.len(),
            };
            let mut state = PlannerState::new(planner);
            let mut r = RgbField::filled(2, material.r_max);
            let mut named_in_all = std::collections::BTreeSet::new();
            for k in 0..content.len() {
                let named = state.frames_read(k, schedule.end, schedule.fps);
                assert!(named.windows(2).all(|w| w[0] < w[1]), "{named:?}");
                assert!(named.iter().all(|&f| f >= k && f < schedule.end));
                named_in_all.extend(named.iter().copied());
                let drive = state.drive(&schedule, k, &r);
                let mut asked = std::mem::take(&mut *ideals.asked.lock().unwrap());
                asked.sort_unstable();
                asked.dedup();
                assert!(
                    asked.iter().all(|f| named.binary_search(f).is_ok()),
                    "{}: frame {k} read {asked:?}, named {named:?}",
                    planner.name()
                );
                let l = weights.illuminance(&drive);
                evolve_patches(&material, &mut r, &l, 1.0 / 30.0);
            }
            match planner {
                Planner::Greedy => assert_eq!(named_in_all.len(), content.len()),
                // Plans every 15 frames on the same grid of intervals: each interval's 8
                // sampled frames and its middle, not all 15 of its frames.
                Planner::Lookahead(_) => {
                    let intervals = content.len().div_ceil(15);
                    assert!(
                        named_in_all.len() <= 9 * intervals,
                        "{}",
                        named_in_all.len()
                    );
                }
            }
        }
    }

    #[test]
    fn greedy_is_the_ideal_drive_of_each_frame() {
        let (material, weights, ideals) = setup();
        let content = vec![0, 0, 1, 0];
        let frames = table(&ideals, &content);
        let schedule = schedule_of(&material, &weights, &frames, 30.0);
        let mut state = PlannerState::new(Planner::Greedy);
        let r = RgbField::filled(2, material.r_max);
        for (k, &c) in content.iter().enumerate() {
            assert_eq!(state.drive(&schedule, k, &r), ideals[c].led_values);
        }
    }
}
