//! `interreflect bench`: medians of the pipeline's hot steps on a scene, in a form that can
//! be compared across runs and machines (`--json`): form factors, a forward and a reverse
//! RGB step, one iteration and a whole run of the `proposed` method.

use anyhow::{Context, Result};
use serde::Serialize;
use std::time::Instant;

use crate::model::RgbField;
use crate::model::devices::BlendMode;
use crate::model::imaging::metrics::ssim_rgb;
use crate::model::optimisation::{
    self, FrameCompensation, Method, MethodKind, Problem, compensate_frame, reflectance_model,
};
use crate::model::progress::Progress;
use crate::model::temporal::{
    Ideal, IdealTable, LookaheadOptions, Planner, PlannerState, Schedule, evolve_patches,
};
use crate::model::transport::{OperatorInfo, radiosity};
use crate::pipeline::SceneTransport;
use crate::reproduce;
use crate::scene::{SceneFile, ShapeDef};
use crate::simulate::Simulator;

/// Medians in milliseconds.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// Scene name.
    pub scene: String,
    /// Number of patches.
    pub patches: usize,
    /// Repetitions each median is taken over.
    pub repeats: usize,
    /// All form factors.
    pub form_factors_ms: f64,
    /// One forward solve, three channels, from a cold start.
    pub forward_rgb_ms: f64,
    /// Iterations of that solve (green channel).
    pub forward_iterations: usize,
    /// One reverse step, three channels.
    pub reverse_rgb_ms: f64,
    /// Median of the `proposed` method's iterations (a reverse step, a forward solve and an
    /// LED fit each) on the embedded `camera` target.
    pub proposed_iteration_ms: f64,
    /// A whole `proposed` run (to the paper's stopping rule) on that target.
    pub proposed_run_ms: f64,
    /// Iterations of that run.
    pub proposed_iterations: usize,
    /// Composing the projector images for that run's solution and measuring what they
    /// deliver (footprints excluded: they are computed once per geometry).
    pub delivery_ms: f64,
    /// The image SSIM of that run's perceived image against the target at the viewer's
    /// resolution (what `simulate` reports and `movie` measures on every frame).
    pub image_ssim_ms: f64,
    /// One movie frame's compensation for the reflectance on the screen (the kinetics step,
    /// the reverse step, the clip and the per-projector inputs: what a live show computes
    /// per frame), alternating between two targets.
    pub movie_frame_ms: f64,
    /// The same with the forward solve that measures the frame (what `movie` adds per frame
    /// before its images).
    pub movie_frame_evaluated_ms: f64,
    /// One `lookahead` plan (two switching times ahead at 30 fps, a cut in the middle).
    pub movie_plan_ms: f64,
    /// The optimal blend's split (`--blend optimal`, 1 pixel) of that run's light, on
    /// scenes with several projectors.
    pub optimal_split_ms: Option<f64>,
    /// Its block sweeps.
    pub optimal_split_sweeps: Option<usize>,
    /// Worker threads used.
    pub threads: usize,
    /// The light-transport operator the figures are for.
    pub operator: OperatorInfo,
}

fn median(mut samples: Vec<f64>) -> f64 {
    samples.sort_by(f64::total_cmp);
    let m = samples.len() / 2;
    if samples.len() % 2 == 1 {
        samples[m]
    } else {
        0.5 * (samples[m - 1] + samples[m])
    }
}

fn time_ms(f: impl FnOnce()) -> f64 {
    let start = Instant::now();
    f();
    start.elapsed().as_secs_f64() * 1e3
}

/// Multiplies every patch count of a scene by `factor` (2 turns 84 x 60 into 168 x 120);
/// refuses a factor that makes a count overflow (the scene's own validation then refuses
/// what does not fit in memory).
pub fn scale_patches(scene: &mut SceneFile, factor: u32) -> Result<()> {
    anyhow::ensure!(factor >= 1, "--scale must be at least 1");
    for (i, screen) in scene.screens.iter_mut().enumerate() {
        match &mut screen.shape {
            ShapeDef::Corner { columns, rows, .. }
            | ShapeDef::Cylinder { columns, rows, .. }
            | ShapeDef::Dome { columns, rows, .. }
            | ShapeDef::Sphere { columns, rows, .. } => {
                for (name, count) in [("columns", columns), ("rows", rows)] {
                    *count = count.checked_mul(factor).with_context(|| {
                        format!(
                            "--scale {factor}: screens[{i}].shape.{name} = {count} x {factor} is more patches than can be counted"
                        )
                    })?;
                }
            }
            ShapeDef::Cave {
                patches_per_metre, ..
            } => *patches_per_metre *= f64::from(factor),
        }
    }
    Ok(())
}

/// Times form factors, a forward RGB solve and a reverse RGB step, `repeats` times each.
pub fn run(scene: &SceneFile, origin: &str, repeats: usize) -> Result<BenchResult> {
    let repeats = repeats.max(1);
    // Each stage of a large scene takes minutes: a line as each starts says where it is.
    let stage = |what: &str| eprintln!("bench: {what}");
    let installation = scene.build(origin)?;
    stage(&format!(
        "form factors of {} patches",
        installation.patches.len()
    ));
    let mut ff_times = Vec::new();
    for _ in 0..repeats.saturating_sub(1) {
        ff_times.push(time_ms(|| {
            let _ = installation.form_factors(&Progress::new());
        }));
    }
    let transport = SceneTransport::new(installation, &Progress::new())?;
    ff_times.push(transport.form_factor_time.as_secs_f64() * 1e3);
    let operator_info = transport.form_factors.info();

    // A realistic right-hand side: the emission that would show a smooth gradient target.
    let n = transport.installation.patches.len();
    let reflectance = transport.uncoated_reflectance();
    let gain = transport.total_gain();
    let target = RgbField::from_fn(n, |c, x| {
        gain[x] * reflectance[c][x] * (0.2 + 0.6 * ((x * (c + 1)) % 97) as f64 / 97.0)
    });
    let solver = transport.installation.solver;
    stage("reverse and forward radiosity solves");
    let mut reverse_times = Vec::new();
    let mut emission = None;
    for _ in 0..repeats {
        reverse_times.push(time_ms(|| {
            emission = Some(radiosity::reverse(
                transport.form_factors.as_ref(),
                &reflectance,
                &target,
            ));
        }));
    }
    let emission = emission.expect("at least one repeat")?;
    let mut forward_times = Vec::new();
    let mut iterations = 0;
    for _ in 0..repeats {
        let mut outcome = None;
        forward_times.push(time_ms(|| {
            outcome = Some(radiosity::forward(
                transport.form_factors.as_ref(),
                &reflectance,
                &emission,
                None,
                &solver,
            ));
        }));
        iterations = outcome.expect("ran")?.1.iterations[1];
    }
    // The paper's protocol, so that the figures compare with earlier runs.
    let simulator = Simulator::new(transport).with_sampling(crate::simulate::TargetSampling::Point);
    let target = reproduce::embedded_target("camera")?;
    let method = Method::defaults(MethodKind::Proposed);
    let mut run_times = Vec::new();
    let mut delivery_times = Vec::new();
    let mut ssim_times = Vec::new();
    let mut iteration_times = Vec::new();
    let mut proposed_iterations = 0;
    let mut light = None;
    for k in 0..repeats {
        stage(&format!("proposed on camera, {} of {repeats}", k + 1));
        let simulation = simulator.simulate(&target, &method, &Progress::new())?;
        let timings = &simulation.solution.timings_ms;
        run_times.push(timings.total);
        delivery_times.push(simulation.delivery_ms);
        let (w, h) = simulator.viewer().resolution;
        ssim_times.push(time_ms(|| {
            std::hint::black_box(ssim_rgb(
                &simulation.perceived,
                &simulation.seen_target,
                w as usize,
                h as usize,
            ));
        }));
        iteration_times.extend(timings.per_iteration.iter().skip(1).copied());
        proposed_iterations = simulation.solution.iterations;
        light = Some(simulation.solution.light.clone());
    }
    let split = match light {
        Some(light) if simulator.transport.installation.projectors.len() > 1 => {
            stage("the optimal blend's split");
            Some(optimal_split_figures(&simulator, &light, repeats))
        }
        _ => None,
    };
    stage("movie frames and a lookahead plan");
    let movie = movie_figures(&simulator, &target, repeats)?;
    Ok(BenchResult {
        optimal_split_ms: split.map(|s| s.0),
        optimal_split_sweeps: split.map(|s| s.1),
        movie_frame_ms: movie.0,
        movie_frame_evaluated_ms: movie.1,
        movie_plan_ms: movie.2,
        proposed_iteration_ms: if iteration_times.is_empty() {
            0.0
        } else {
            median(iteration_times)
        },
        proposed_run_ms: median(run_times),
        delivery_ms: median(delivery_times),
        image_ssim_ms: median(ssim_times),
        proposed_iterations,
        scene: scene.name.clone(),
        patches: n,
        repeats,
        form_factors_ms: median(ff_times),
        forward_rgb_ms: median(forward_times),
        forward_iterations: iterations,
        reverse_rgb_ms: median(reverse_times),
        threads: rayon::current_num_threads(),
        operator: operator_info,
    })
}

/// The median time of the optimal blend's split of `light` (1 pixel misregistration) and
/// its sweeps.
fn optimal_split_figures(simulator: &Simulator, light: &RgbField, repeats: usize) -> (f64, usize) {
    let installation = &simulator.transport.installation;
    let blend = simulator.transport.blend.clone().with_mode(
        BlendMode::Optimal {
            misregistration_px: 1.0,
        },
        &installation.projectors,
        &installation.patches,
    );
    let mut sweeps = 0;
    let times = (0..repeats)
        .map(|_| {
            time_ms(|| {
                let split = blend.split_light(light);
                sweeps = split.report.map_or(0, |r| r.sweeps);
            })
        })
        .collect();
    (median(times), sweeps)
}

/// Medians of a movie frame's compensation (alone and with its forward solve) and of one
/// lookahead plan, on a screen half way between `r_max` and `proposed`'s reflectance.
fn movie_figures(
    simulator: &Simulator,
    target: &crate::simulate::TargetImage,
    repeats: usize,
) -> Result<(f64, f64, f64)> {
    let proposed = simulator.simulate(
        target,
        &Method::defaults(MethodKind::Proposed),
        &Progress::new(),
    )?;
    let material = &simulator.transport.installation.material;
    let weights = &simulator.transport.led_weights;
    let targets = [proposed.target.clone(), proposed.target.scaled(0.6)];
    let problems: Vec<Problem> = targets.iter().map(|t| simulator.problem(t)).collect();
    let drive = &proposed.solution.led_values;
    let uv = weights.illuminance(drive);
    let start = proposed
        .solution
        .reflectance
        .map(|c, _, r| 0.5 * (r + material.r_max[c]));
    let dt = 1.0 / 30.0;
    let (mut live, mut evaluated) = (Vec::new(), Vec::new());
    let mut warm: Option<RgbField> = None;
    for k in 0..2 * repeats.max(3) {
        let problem = &problems[k % 2];
        let mut reflectance = start.clone();
        live.push(time_ms(|| {
            evolve_patches(material, &mut reflectance, &uv, dt);
            if let Ok(wanted) = radiosity::reverse(problem.transport, &reflectance, problem.target)
            {
                let light = problem.light_for(&reflectance, &wanted);
                std::hint::black_box(problem.blend.inputs(&light));
            }
        }));
        let began = Instant::now();
        evolve_patches(material, &mut reflectance, &uv, dt);
        let frame = compensate_frame(
            problem,
            &reflectance,
            drive,
            &uv,
            &FrameCompensation::Projection,
            warm.as_ref(),
        )?;
        evaluated.push(began.elapsed().as_secs_f64() * 1e3);
        warm = Some(frame.radiosity);
    }
    let ideals = problems
        .iter()
        .map(|problem| -> Result<Ideal> {
            let solution = optimisation::solve(
                problem,
                &Method::defaults(MethodKind::Proposed),
                &Progress::new(),
            )?;
            let instant = compensate_frame(
                problem,
                &solution.reflectance,
                &solution.led_values,
                &solution.uv,
                &FrameCompensation::Projection,
                None,
            )?;
            let model = reflectance_model(problem, &instant, &FrameCompensation::Projection)?;
            Ok(Ideal {
                compensated: model.compensated,
                reflectance: solution.reflectance,
                led_values: solution.led_values,
                gradient: model.gradient,
                curvature: model.curvature,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let options = LookaheadOptions::for_material(material, None);
    // Two horizons, and at least a few frames: a coating that switches within a frame has
    // a horizon shorter than one.
    let frames = ((2.0 * options.horizon_s * 30.0) as usize).max(8);
    let content: Vec<usize> = (0..frames).map(|k| usize::from(2 * k >= frames)).collect();
    let table = IdealTable {
        ideals: &ideals,
        first: 0,
        content: &content,
    };
    let schedule = Schedule {
        material,
        led_weights: weights,
        fps: 30.0,
        ideals: &table,
        end: table.end(),
    };
    let mut plans = Vec::new();
    for _ in 0..repeats {
        let mut planner = PlannerState::new(Planner::Lookahead(options));
        plans.push(time_ms(|| {
            std::hint::black_box(planner.drive(&schedule, frames / 4, &start));
        }));
    }
    Ok((median(live), median(evaluated), median(plans)))
}
