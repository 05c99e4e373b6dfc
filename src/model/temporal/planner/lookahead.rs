//! One plan of the `lookahead` planner: the drive of every control interval of the horizon
//! that lowers the summed model MSE of the coming frames most.
//!
//! * [`Horizon`]: the plan's intervals and the frames its cost is sampled at (every frame of
//!   a short interval, eight block middles of a long one), with each patch's decays;
//! * [`evaluate`]: the cost through the closed-form kinetics, patch by patch, and its
//!   gradient by back-propagation;
//! * [`curvature_along`]: the Gauss–Newton curvature along a direction (a forward tangent
//!   pass), which sets each step's length;
//! * [`optimise`]: projected, diagonally scaled descent from a starting plan.

use rayon::prelude::*;
use std::ops::Range;

use super::{Ideal, LookaheadOptions, Schedule, horizon_intervals};
use crate::devices::PhcMaterial;
use crate::field::RgbField;

/// The frames of an interval at which the cost is evaluated, with the number of frames
/// each stands for: every frame of a short interval, eight block middles of a long one.
pub(super) fn samples(frames: &Range<usize>) -> Vec<(usize, f64)> {
    const MOST: usize = 8;
    let n = frames.len();
    if n <= MOST {
        return frames.clone().map(|k| (k, 1.0)).collect();
    }
    (0..MOST)
        .map(|i| {
            let (a, b) = (i * n / MOST, (i + 1) * n / MOST);
            (frames.start + (a + b) / 2, (b - a) as f64)
        })
        .collect()
}

/// A plan's control intervals with the frames at which the cost is sampled: what every
/// evaluation of the plans from one frame shares.
struct Horizon {
    intervals: Vec<Range<usize>>,
    /// Per interval, its sampled frames: the frame, the frames it stands for, and the
    /// time from the interval's start to the end of that frame, seconds.
    sampled: Vec<Vec<(usize, f64, f64)>>,
    /// Per interval, its length, seconds.
    durations: Vec<f64>,
    /// Where each interval's decays begin in a patch's table (its samples', then its end's).
    offsets: Vec<usize>,
}

/// Per interval of a horizon, its samples in runs that show one content, with the
/// content's ideal: each ideal is looked up once per plan, not once per sample, patch and
/// channel, and its model once per run on a patch.
struct SampledIdeals<'a> {
    runs: Vec<Vec<(&'a Ideal, Range<usize>)>>,
}

impl<'a> SampledIdeals<'a> {
    fn new(schedule: &Schedule<'a>, horizon: &Horizon) -> Self {
        let ideals = schedule.ideals;
        let runs = horizon
            .sampled
            .iter()
            .map(|samples| {
                let mut runs: Vec<(&'a Ideal, Range<usize>)> = Vec::new();
                for (s, &(k, _, _)) in samples.iter().enumerate() {
                    let ideal = ideals.ideal(k);
                    match runs.last_mut() {
                        Some((last, range)) if std::ptr::eq(*last, ideal) => range.end = s + 1,
                        _ => runs.push((ideal, s..s + 1)),
                    }
                }
                runs
            })
            .collect();
        Self { runs }
    }
}

impl Horizon {
    fn new(intervals: Vec<Range<usize>>, fps: f64) -> Self {
        let dt = 1.0 / fps;
        let sampled: Vec<Vec<(usize, f64, f64)>> = intervals
            .iter()
            .map(|frames| {
                samples(frames)
                    .into_iter()
                    .map(|(k, weight)| (k, weight, (k - frames.start + 1) as f64 * dt))
                    .collect()
            })
            .collect();
        let durations = intervals.iter().map(|f| f.len() as f64 * dt).collect();
        let offsets = sampled
            .iter()
            .scan(0, |next, samples| {
                let at = *next;
                *next += samples.len() + 1;
                Some(at)
            })
            .collect();
        Self {
            intervals,
            sampled,
            durations,
            offsets,
        }
    }

    fn len(&self) -> usize {
        self.intervals.len()
    }

    /// Fills `table` with patch `x`'s decays [`PhcMaterial::remaining`] under the UV
    /// `uvs[j][x]` of each interval: at every sample, then at the interval's end. They are
    /// the same for the three channels and for the forward and backward passes, and they
    /// are most of the arithmetic, so each is computed once per evaluation.
    fn decays(&self, material: &PhcMaterial, uvs: &[Vec<f64>], x: usize, table: &mut Vec<f64>) {
        table.clear();
        for (j, samples) in self.sampled.iter().enumerate() {
            let l = uvs[j][x];
            table.extend(samples.iter().map(|&(_, _, t)| material.remaining(l, t)));
            table.push(material.remaining(l, self.durations[j]));
        }
    }

    /// Interval `j`'s part of a patch's decay table: its samples' decays and its end's.
    fn interval<'t>(&self, table: &'t [f64], j: usize) -> (&'t [f64], f64) {
        let at = self.offsets[j];
        let n = self.sampled[j].len();
        (&table[at..at + n], table[at + n])
    }
}

/// The planned cost with its gradient and Gauss–Newton diagonal per interval, and the UV
/// of each interval's drive per patch.
struct Evaluated {
    cost: f64,
    gradient: Vec<Vec<f64>>,
    diagonal: Vec<Vec<f64>>,
    uvs: Vec<Vec<f64>>,
}

/// One patch's share of the cost, and per interval its derivative with respect to the
/// patch's UV and the Gauss–Newton term.
type PatchTerms = (f64, Vec<f64>, Vec<f64>);

/// `d r(t) / d l` for a patch that starts the interval at `r0` under UV `l` with steady
/// state `f = f(l)` and slope `f'(l)`, at time `t` where the decay is `e`:
/// `f'(l) (1 - e) - (r0 - f) t b s e`.
fn by_uv(material: &PhcMaterial, (r0, f, slope): (f64, f64, f64), t: f64, e: f64) -> f64 {
    let (b, s) = (material.recovery_rate, material.sensitivity);
    slope * (1.0 - e) - (r0 - f) * t * b * s * e
}

/// The cost of holding `plan[j]` over the horizon's interval `j` from reflectance `start`;
/// with `derivatives`, also its gradient. Patches evolve independently given their UV, so
/// the forward pass and the back-propagation run patch by patch, in parallel.
fn evaluate(
    schedule: &Schedule,
    (horizon, ideals): (&Horizon, &SampledIdeals),
    start: &RgbField,
    plan: &[Vec<f64>],
    derivatives: bool,
) -> Evaluated {
    let material = schedule.material;
    let uvs: Vec<Vec<f64>> = plan
        .par_iter()
        .map(|drive| schedule.led_weights.illuminance(drive))
        .collect();
    let m = horizon.len();
    let per_patch: Vec<PatchTerms> = (0..start.len())
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::with_capacity(m)),
            |(table, starts), x| {
                horizon.decays(material, &uvs, x, table);
                let mut cost = 0.0;
                let mut dl = vec![0.0; if derivatives { m } else { 0 }];
                let mut gauss_newton = dl.clone();
                for c in 0..3 {
                    starts.clear();
                    let mut r = start[c][x];
                    for j in 0..m {
                        let f = material.reflectance(c, uvs[j][x]);
                        let (decays, end) = horizon.interval(table, j);
                        for (ideal, samples) in &ideals.runs[j] {
                            let model = ideal.at(c, x);
                            for s in samples.clone() {
                                let (_, weight, _) = horizon.sampled[j][s];
                                cost += weight * model.excess(f + (r - f) * decays[s]).0;
                            }
                        }
                        starts.push(r);
                        r = f + (r - f) * end;
                    }
                    if !derivatives {
                        continue;
                    }
                    // `adjoint` is dcost / d r at an interval's end; d r(t) / d r0 = e.
                    let mut adjoint = 0.0;
                    for j in (0..m).rev() {
                        let l = uvs[j][x];
                        let f = material.reflectance(c, l);
                        let at = (starts[j], f, material.slope(c, l));
                        let (decays, end) = horizon.interval(table, j);
                        dl[j] += adjoint * by_uv(material, at, horizon.durations[j], end);
                        let mut before = adjoint * end;
                        for (ideal, samples) in &ideals.runs[j] {
                            let model = ideal.at(c, x);
                            for s in samples.clone() {
                                let (_, weight, t) = horizon.sampled[j][s];
                                let e = decays[s];
                                let r = f + (starts[j] - f) * e;
                                let g = weight * model.excess(r).1;
                                let by_l = by_uv(material, at, t, e);
                                before += g * e;
                                dl[j] += g * by_l;
                                gauss_newton[j] += weight * model.curvature_at(r) * by_l * by_l;
                            }
                        }
                        adjoint = before;
                    }
                }
                (cost, dl, gauss_newton)
            },
        )
        .collect();
    let cost = per_patch.iter().map(|p| p.0).sum();
    if !derivatives {
        return Evaluated {
            cost,
            gradient: Vec::new(),
            diagonal: Vec::new(),
            uvs,
        };
    }
    let column = |j: usize, which: fn(&PatchTerms) -> &Vec<f64>| -> Vec<f64> {
        per_patch.iter().map(|p| which(p)[j]).collect()
    };
    let gradient = (0..m)
        .map(|j| schedule.led_weights.weighted_sums(&column(j, |p| &p.1)))
        .collect();
    let diagonal = (0..m)
        .map(|j| {
            schedule
                .led_weights
                .squared_weighted_sums(&column(j, |p| &p.2))
                .into_iter()
                .map(|h| h + 1e-30)
                .collect()
        })
        .collect();
    Evaluated {
        cost,
        gradient,
        diagonal,
        uvs,
    }
}

/// The Gauss–Newton curvature of the cost along `direction` (a change of every interval's
/// drive) at the plan whose UV is `uvs`: `sum weight h (dr/d step)^2` over the sampled
/// frames, the reflectance's first-order change carried from interval to interval.
fn curvature_along(
    schedule: &Schedule,
    (horizon, ideals): (&Horizon, &SampledIdeals),
    start: &RgbField,
    uvs: &[Vec<f64>],
    direction: &[Vec<f64>],
) -> f64 {
    let material = schedule.material;
    let changes: Vec<Vec<f64>> = direction
        .par_iter()
        .map(|drive| schedule.led_weights.illuminance(drive))
        .collect();
    // Summed in patch order after the parallel pass: a parallel sum's order depends on how
    // the threads split the work, and a resumed movie must repeat its plans bit for bit.
    let per_patch: Vec<f64> = (0..start.len())
        .into_par_iter()
        .map_init(Vec::new, |table, x| {
            horizon.decays(material, uvs, x, table);
            let mut sum = 0.0;
            for c in 0..3 {
                let (mut r, mut dr) = (start[c][x], 0.0);
                for j in 0..horizon.len() {
                    let (l, dl) = (uvs[j][x], changes[j][x]);
                    let f = material.reflectance(c, l);
                    let at = (r, f, material.slope(c, l));
                    let (decays, end) = horizon.interval(table, j);
                    for (ideal, samples) in &ideals.runs[j] {
                        let model = ideal.at(c, x);
                        for s in samples.clone() {
                            let (_, weight, t) = horizon.sampled[j][s];
                            let e = decays[s];
                            let curvature = model.curvature_at(f + (r - f) * e);
                            let change = e * dr + by_uv(material, at, t, e) * dl;
                            sum += weight * curvature * change * change;
                        }
                    }
                    dr = end * dr + by_uv(material, at, horizon.durations[j], end) * dl;
                    r = f + (r - f) * end;
                }
            }
            sum
        })
        .collect();
    per_patch.iter().sum()
}

/// The plan from `frame` that lowers the cost most, from `initial`, by projected descent
/// steps along the gradient scaled by its Gauss–Newton diagonal. The diagonal ignores how
/// overlapping LEDs add up, so its own step overshoots by about the number of LEDs that
/// light a patch; each step's length is instead the minimum of the Gauss–Newton model along
/// the direction (one more pass over the patches), then backtracked until the cost falls.
pub(super) fn optimise(
    schedule: &Schedule,
    options: &LookaheadOptions,
    frame: usize,
    interval: usize,
    reflectance: &RgbField,
    initial: Vec<Vec<f64>>,
) -> Vec<Vec<f64>> {
    let horizon = Horizon::new(
        horizon_intervals(options, schedule.fps, schedule.end, frame, interval),
        schedule.fps,
    );
    let mut plan = initial;
    if schedule.led_weights.leds() == 0 {
        return plan;
    }
    let ideals = SampledIdeals::new(schedule, &horizon);
    let sampled = (&horizon, &ideals);
    let mut current = evaluate(schedule, sampled, reflectance, &plan, true);
    for _ in 0..options.max_iterations {
        // Drives held at a bound the gradient pushes against do not move.
        let direction: Vec<Vec<f64>> = plan
            .iter()
            .zip(current.gradient.iter().zip(&current.diagonal))
            .map(|(drive, (g, h))| {
                drive
                    .iter()
                    .zip(g.iter().zip(h))
                    .map(|(&v, (&g, &h))| {
                        let d = -g / h;
                        if (v <= 0.0 && d < 0.0) || (v >= 1.0 && d > 0.0) {
                            0.0
                        } else {
                            d
                        }
                    })
                    .collect()
            })
            .collect();
        let slope: f64 = direction
            .iter()
            .flatten()
            .zip(current.gradient.iter().flatten())
            .map(|(d, g)| d * g)
            .sum();
        let longest = direction
            .iter()
            .flatten()
            .fold(0.0f64, |a, d| a.max(d.abs()));
        if slope >= 0.0 || longest == 0.0 {
            break;
        }
        let curvature = curvature_along(schedule, sampled, reflectance, &current.uvs, &direction);
        // No step longer than moving some drive across its whole range.
        let mut step = if curvature > 0.0 {
            (-slope / curvature).min(1.0 / longest)
        } else {
            1.0 / longest
        };
        let mut accepted = None;
        for _ in 0..12 {
            let trial: Vec<Vec<f64>> = plan
                .iter()
                .zip(&direction)
                .map(|(drive, d)| {
                    drive
                        .iter()
                        .zip(d)
                        .map(|(v, d)| (v + step * d).clamp(0.0, 1.0))
                        .collect()
                })
                .collect();
            let cost = evaluate(schedule, sampled, reflectance, &trial, false).cost;
            if cost < current.cost {
                accepted = Some((trial, cost));
                break;
            }
            step *= 0.5;
        }
        let Some((trial, cost)) = accepted else {
            break;
        };
        let decrease = (current.cost - cost) / current.cost.abs().max(1e-12);
        plan = trial;
        current = evaluate(schedule, sampled, reflectance, &plan, true);
        if decrease < 1e-4 {
            break;
        }
    }
    plan
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::temporal::planner::tests::{schedule_of, setup, table};

    /// Where the derivative tests probe: a horizon of 4 s in intervals of 5 frames, a start
    /// and a plan that touch no bound.
    fn probe(schedule: &Schedule) -> (Horizon, RgbField, Vec<Vec<f64>>) {
        let options = LookaheadOptions::for_material(schedule.material, Some(4.0));
        let intervals = horizon_intervals(&options, schedule.fps, schedule.end, 0, 5);
        let horizon = Horizon::new(intervals, schedule.fps);
        let start = RgbField::from_fn(2, |c, x| 0.5 + 0.05 * (c + x) as f64);
        let plan = (0..horizon.len())
            .map(|j| vec![0.1 + 0.1 * j as f64, 0.7 - 0.05 * j as f64])
            .collect();
        (horizon, start, plan)
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let (material, weights, ideals) = setup();
        let content: Vec<usize> = (0..40).map(|k| usize::from(k >= 17)).collect();
        let frames = table(&ideals, &content);
        let schedule = schedule_of(&material, &weights, &frames, 10.0);
        let (horizon, start, plan) = probe(&schedule);
        assert_eq!(horizon.len(), 8);
        // The cut at frame 17 falls inside interval 3: its samples are two runs.
        let ideals = SampledIdeals::new(&schedule, &horizon);
        assert_eq!(ideals.runs[3].len(), 2);
        let sampled = (&horizon, &ideals);
        let at = evaluate(&schedule, sampled, &start, &plan, true);
        let h = 1e-6;
        for j in [0, 3, 7] {
            for k in 0..2 {
                let mut plus = plan.clone();
                plus[j][k] += h;
                let mut minus = plan.clone();
                minus[j][k] -= h;
                let numeric = (evaluate(&schedule, sampled, &start, &plus, false).cost
                    - evaluate(&schedule, sampled, &start, &minus, false).cost)
                    / (2.0 * h);
                let analytic = at.gradient[j][k];
                assert!(
                    (numeric - analytic).abs() <= 1e-6 * numeric.abs().max(1e-3),
                    "interval {j} LED {k}: {analytic} vs {numeric}"
                );
            }
        }
    }

    #[test]
    fn the_curvature_along_a_direction_is_the_gauss_newton_one() {
        let (material, weights, ideals) = setup();
        let content: Vec<usize> = (0..40).map(|k| usize::from(k >= 17)).collect();
        let frames = table(&ideals, &content);
        let schedule = schedule_of(&material, &weights, &frames, 10.0);
        let (horizon, start, plan) = probe(&schedule);
        let direction: Vec<Vec<f64>> = (0..horizon.len())
            .map(|j| vec![0.3 - 0.05 * j as f64, 0.1 + 0.02 * j as f64])
            .collect();
        // Every sampled frame's reflectance, the kinetics stepped one frame at a time.
        let sampled = |plan: &[Vec<f64>]| -> Vec<(f64, usize, usize, usize, f64)> {
            let mut out = Vec::new();
            for x in 0..2 {
                for c in 0..3 {
                    let mut r = start[c][x];
                    for (j, frames) in horizon.intervals.iter().enumerate() {
                        let l = weights.illuminance(&plan[j])[x];
                        for k in frames.clone() {
                            r = material.evolve(c, r, l, 1.0 / schedule.fps);
                            if let Some(&(_, weight, _)) =
                                horizon.sampled[j].iter().find(|s| s.0 == k)
                            {
                                out.push((weight, k, c, x, r));
                            }
                        }
                    }
                }
            }
            out
        };
        let h = 1e-6;
        let moved = |sign: f64| -> Vec<Vec<f64>> {
            plan.iter()
                .zip(&direction)
                .map(|(v, d)| v.iter().zip(d).map(|(v, d)| v + sign * h * d).collect())
                .collect()
        };
        let numeric: f64 = sampled(&moved(1.0))
            .iter()
            .zip(sampled(&moved(-1.0)))
            .map(|(&(weight, k, c, x, plus), (.., minus))| {
                let change = (plus - minus) / (2.0 * h);
                weight * schedule.ideal(k).curvature[c][x] * change * change
            })
            .sum();
        let uvs: Vec<Vec<f64>> = plan.iter().map(|d| weights.illuminance(d)).collect();
        let ideals = SampledIdeals::new(&schedule, &horizon);
        let analytic = curvature_along(&schedule, (&horizon, &ideals), &start, &uvs, &direction);
        assert!(
            (numeric - analytic).abs() <= 1e-6 * numeric,
            "{analytic} vs {numeric}"
        );
    }
}
