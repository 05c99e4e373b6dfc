//! `joint` (ours, DESIGN.md §2): the projector input and the LED drive values optimised
//! together against the forward model, instead of the paper's alternating heuristic.
//!
//! Objective `J = sum_c sum_x (B_cx - B~_cx)^2` with `B_c = K_c^-1 E_c`,
//! `E_cx = r_cx G_x (black + (1 - black) q_cx)` (`q = p^gamma`, the linear light fraction,
//! so the gradient does not vanish at black), `r_c = f_c(W^T v)`. Gradients by the adjoint
//! method: `lambda_c = K_c^-T 2 (B_c - B~_c)`, which with reciprocal form factors is one
//! more forward solve (see [`adjoint`]). Then
//! `dJ/dq = lambda r G (1 - black)`, `dJ/dr = lambda (F B + I)`, `dJ/dl = sum_c dJ/dr f'`,
//! `dJ/dv = W dJ/dl`. Steps are projected onto the box `[0, 1]`, scaled by a Gauss–Newton
//! diagonal, with backtracking; it starts from the `proposed` solution and keeps the best.

use crate::Rgb;
use crate::compensation::{MethodError, Problem, Solution};
use crate::led_fit;
use crate::metrics::patch_mse;
use crate::progress::Progress;
use crate::radiosity::{self, SolveError, SolveReport};

/// Settings of the joint optimiser.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointOptions {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when an iteration lowers the objective by less than this fraction.
    pub relative_tolerance: f64,
    /// Optimise the LED values too (`false`: only the projector input, with the LEDs as
    /// they are — the bound-constrained least squares of `projection-qp`).
    pub optimise_leds: bool,
}

impl Default for JointOptions {
    fn default() -> Self {
        Self {
            max_iterations: 40,
            relative_tolerance: 1e-4,
            optimise_leds: true,
        }
    }
}

impl JointOptions {
    /// Settings for `projection-qp`: projector input only, more iterations (the problem is
    /// a convex quadratic program, so more steps keep paying).
    pub fn projection_qp() -> Self {
        Self {
            max_iterations: 80,
            relative_tolerance: 1e-5,
            optimise_leds: false,
        }
    }
}

/// The state the objective is evaluated at.
#[derive(Clone)]
pub(crate) struct Point {
    /// Linear light fraction per patch and channel, in [0, 1].
    pub q: Rgb,
    /// LED drive values in [0, 1].
    pub v: Vec<f64>,
}

/// The forward model at a point.
pub(crate) struct Evaluated {
    pub uv: Vec<f64>,
    pub reflectance: Rgb,
    pub emission: Rgb,
    pub radiosity: Rgb,
    pub report: SolveReport,
    pub objective: f64,
}

fn irradiance(problem: &Problem, x: usize, q: f64) -> f64 {
    let black = problem.projector.black_level;
    problem.gain[x] * (black + (1.0 - black) * q)
}

pub(crate) fn evaluate(
    problem: &Problem,
    point: &Point,
    warm: Option<&Rgb>,
) -> Result<Evaluated, SolveError> {
    let n = problem.gain.len();
    let (uv, reflectance) = led_fit::display(problem.material, problem.led_weights, n, &point.v);
    let emission: Rgb = std::array::from_fn(|c| {
        (0..n)
            .map(|x| reflectance[c][x] * irradiance(problem, x, point.q[c][x]))
            .collect()
    });
    let (radiosity, report) = radiosity::forward(
        problem.form_factors,
        &reflectance,
        &emission,
        warm,
        &problem.solver,
    )?;
    let objective = (0..3)
        .map(|c| {
            radiosity[c]
                .iter()
                .zip(&problem.target[c])
                .map(|(b, t)| (b - t) * (b - t))
                .sum::<f64>()
        })
        .sum();
    Ok(Evaluated {
        uv,
        reflectance,
        emission,
        radiosity,
        report,
        objective,
    })
}

/// `lambda = K^-T g` for reciprocal form factors: with `D = diag(A)`, `F^T = D F D^-1`, so
/// `K^T lambda = g` becomes `(I - R F) w = R D^-1 g` (a forward solve) and
/// `lambda = D (D^-1 g + F w)`.
pub(crate) fn adjoint(problem: &Problem, reflectance: &Rgb, g: &Rgb) -> Result<Rgb, MethodError> {
    let ff = problem.form_factors;
    let areas = ff.areas().ok_or(MethodError::NotReciprocal)?;
    let n = ff.n();
    let h: Rgb = std::array::from_fn(|c| (0..n).map(|x| g[c][x] / areas[x]).collect());
    let rh: Rgb = std::array::from_fn(|c| (0..n).map(|x| reflectance[c][x] * h[c][x]).collect());
    let (w, _) = radiosity::forward(ff, reflectance, &rh, None, &problem.solver)?;
    let fw = product(problem, &w);
    Ok(std::array::from_fn(|c| {
        (0..n).map(|x| areas[x] * (h[c][x] + fw[c][x])).collect()
    }))
}

fn product(problem: &Problem, x: &Rgb) -> Rgb {
    let n = problem.gain.len();
    let mut out: Rgb = std::array::from_fn(|_| vec![0.0; n]);
    {
        let [a, b, c] = &mut out;
        problem
            .form_factors
            .apply_rgb([&x[0], &x[1], &x[2]], [a, b, c]);
    }
    out
}

/// Gradient of the objective at an evaluated point: `(dJ/dq, dJ/dv)`.
pub(crate) fn gradient(
    problem: &Problem,
    point: &Point,
    at: &Evaluated,
) -> Result<(Rgb, Vec<f64>), MethodError> {
    let n = problem.gain.len();
    let k = point.v.len();
    let g: Rgb = std::array::from_fn(|c| {
        (0..n)
            .map(|x| 2.0 * (at.radiosity[c][x] - problem.target[c][x]))
            .collect()
    });
    let lambda = adjoint(problem, &at.reflectance, &g)?;
    let fb = product(problem, &at.radiosity);
    let black = problem.projector.black_level;
    let dq: Rgb = std::array::from_fn(|c| {
        (0..n)
            .map(|x| lambda[c][x] * at.reflectance[c][x] * problem.gain[x] * (1.0 - black))
            .collect()
    });
    let dl: Vec<f64> = (0..n)
        .map(|x| {
            (0..3)
                .map(|c| {
                    let dr = lambda[c][x] * (fb[c][x] + irradiance(problem, x, point.q[c][x]));
                    dr * problem.material.slope(c, at.uv[x])
                })
                .sum()
        })
        .collect();
    let dv = (0..k)
        .map(|i| {
            problem.led_weights[i * n..(i + 1) * n]
                .iter()
                .zip(&dl)
                .map(|(w, d)| f64::from(*w) * d)
                .sum()
        })
        .collect();
    Ok((dq, dv))
}

/// Refines `start` (a `proposed` solution) by projected, diagonally scaled gradient steps.
pub fn refine(
    problem: &Problem,
    start: &Solution,
    options: &JointOptions,
    progress: &Progress,
) -> Result<Solution, MethodError> {
    let n = problem.gain.len();
    let gamma = problem.projector.gamma;
    let mut point = Point {
        q: std::array::from_fn(|c| {
            start.projector_input[c]
                .iter()
                .map(|p| p.clamp(0.0, 1.0).powf(gamma))
                .collect()
        }),
        v: start.led_values.clone(),
    };
    let mut current = evaluate(problem, &point, Some(&start.radiosity))?;
    let mut history = start.mse_history.clone();
    let mut reports = start.solver_reports.clone();
    let mut timings = start.timings_ms.clone();
    let began = std::time::Instant::now();
    let black = problem.projector.black_level;
    for _ in 0..options.max_iterations {
        if progress.is_cancelled() {
            return Err(MethodError::Cancelled);
        }
        let iteration_start = std::time::Instant::now();
        let (dq, dv) = gradient(problem, &point, &current)?;
        // Gauss–Newton diagonal: B responds to q mostly through the direct term r G (1 - b),
        // to v through the reflectance of the patches each LED lights.
        let hq: Rgb = std::array::from_fn(|c| {
            (0..n)
                .map(|x| {
                    2.0 * (current.reflectance[c][x] * problem.gain[x] * (1.0 - black)).powi(2)
                        + 1e-30
                })
                .collect()
        });
        let fb = product(problem, &current.radiosity);
        let dl_scale: Vec<f64> = (0..n)
            .map(|x| {
                (0..3)
                    .map(|c| {
                        ((fb[c][x] + irradiance(problem, x, point.q[c][x]))
                            * problem.material.slope(c, current.uv[x]))
                        .powi(2)
                    })
                    .sum()
            })
            .collect();
        let hv: Vec<f64> = (0..point.v.len())
            .map(|i| {
                2.0 * problem.led_weights[i * n..(i + 1) * n]
                    .iter()
                    .zip(&dl_scale)
                    .map(|(w, s)| f64::from(*w).powi(2) * s)
                    .sum::<f64>()
                    + 1e-30
            })
            .collect();
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..12 {
            let trial = Point {
                q: std::array::from_fn(|c| {
                    (0..n)
                        .map(|x| (point.q[c][x] - step * dq[c][x] / hq[c][x]).clamp(0.0, 1.0))
                        .collect()
                }),
                v: if options.optimise_leds {
                    (0..point.v.len())
                        .map(|i| (point.v[i] - step * dv[i] / hv[i]).clamp(0.0, 1.0))
                        .collect()
                } else {
                    point.v.clone()
                },
            };
            let evaluated = evaluate(problem, &trial, Some(&current.radiosity))?;
            if evaluated.objective < current.objective {
                accepted = Some((trial, evaluated));
                break;
            }
            step *= 0.5;
        }
        let Some((trial, evaluated)) = accepted else {
            break;
        };
        let decrease =
            (current.objective - evaluated.objective) / current.objective.max(f64::MIN_POSITIVE);
        point = trial;
        current = evaluated;
        history.push(patch_mse(&current.radiosity, problem.target, problem.white));
        reports.push(current.report.clone());
        timings
            .per_iteration
            .push(iteration_start.elapsed().as_secs_f64() * 1e3);
        if decrease < options.relative_tolerance {
            break;
        }
    }
    timings.total += began.elapsed().as_secs_f64() * 1e3;
    let mse = patch_mse(&current.radiosity, problem.target, problem.white);
    if mse > start.mse {
        return Ok(start.clone());
    }
    let best_iteration = history.len() - 1;
    Ok(Solution {
        method: if options.optimise_leds {
            "joint"
        } else {
            "projection-qp"
        },
        reflectance: current.reflectance,
        led_values: point.v,
        uv: current.uv,
        projector_input: std::array::from_fn(|c| {
            point.q[c].iter().map(|q| q.powf(1.0 / gamma)).collect()
        }),
        emission: current.emission,
        radiosity: current.radiosity,
        mse,
        iterations: history.len() - 1,
        mse_history: history,
        best_iteration,
        solver_reports: reports,
        timings_ms: timings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compensation::{Method, solve};
    use crate::form_factor;
    use crate::geometry::{PatchTable, Pose, Screen, ScreenShape};
    use crate::led::{self, LedArray, LedSpread};
    use crate::phc::PhcMaterial;
    use crate::projector::Projector;
    use crate::radiosity::SolverOptions;
    use glam::DVec3;

    struct Setup {
        ff: crate::form_factor::FormFactors,
        projector: Projector,
        gain: Vec<f64>,
        material: PhcMaterial,
        weights: Vec<f32>,
        target: Rgb,
    }

    fn setup() -> Setup {
        let patches = PatchTable::build(&[Screen {
            name: "corner".into(),
            shape: ScreenShape::Corner {
                wall_width: 0.07,
                height: 0.1,
                columns: 16,
                rows: 10,
            },
            pose: Pose::IDENTITY,
        }]);
        let ff = form_factor::compute(&patches, None, &Progress::new()).unwrap();
        let position = DVec3::new(0.0, 0.05, 0.45);
        let projector = Projector {
            name: "p".into(),
            position,
            rotation: Projector::look_rotation(position, DVec3::new(0.0, 0.05, 0.0), DVec3::Y),
            fov_y: 16f64.to_radians(),
            resolution: (1024, 768),
            gamma: 2.2,
            black_level: 0.002,
            power: 1.0,
        };
        let gain = projector.gains(&patches, None);
        let mut leds = led::honeycomb(&patches, 0, 0.0115, 6, 10, (0.0, 0.0), 0.01);
        leds.extend(led::honeycomb(&patches, 1, 0.0115, 6, 10, (0.0, 0.0), 0.01));
        let weights = led::influence(
            &patches,
            &LedArray {
                leds,
                spread: LedSpread::Gaussian { sigma: 0.006 },
                peak: 1.0,
            },
        );
        let material = PhcMaterial {
            r_max: [0.8; 3],
            r_min: [0.4; 3],
            sensitivity: 4.0,
            recovery_rate: 0.05,
        };
        let white = 0.8 * crate::compensation::median_positive(&gain);
        // Black left wall, white right wall, a gradient in green.
        let target = std::array::from_fn(|c| {
            (0..patches.len())
                .map(|x| {
                    let right = patches.surface_of[x] == 1;
                    let base = if right { white } else { 0.0 };
                    if c == 1 {
                        base * (0.5 + 0.5 * f64::from(patches.grid[x].1) / 10.0)
                    } else {
                        base
                    }
                })
                .collect()
        });
        Setup {
            ff,
            projector,
            gain,
            material,
            weights,
            target,
        }
    }

    fn problem(s: &Setup) -> Problem<'_> {
        Problem {
            form_factors: &s.ff,
            projector: &s.projector,
            gain: &s.gain,
            material: &s.material,
            led_weights: &s.weights,
            target: &s.target,
            white: 0.8 * crate::compensation::median_positive(&s.gain),
            solver: SolverOptions {
                tolerance: 1e-12,
                max_iterations: 2000,
            },
        }
    }

    #[test]
    fn adjoint_gradient_matches_finite_differences() {
        let s = setup();
        let p = problem(&s);
        let n = s.gain.len();
        let k = s.weights.len() / n;
        let point = Point {
            q: std::array::from_fn(|c| {
                (0..n)
                    .map(|x| 0.2 + 0.6 * ((x * 7 + c) % 11) as f64 / 11.0)
                    .collect()
            }),
            v: (0..k)
                .map(|i| 0.1 + 0.8 * ((i * 5) % 13) as f64 / 13.0)
                .collect(),
        };
        let at = evaluate(&p, &point, None).unwrap();
        let (dq, dv) = gradient(&p, &point, &at).unwrap();
        let h = 1e-6;
        for (c, x) in [(0, 3), (1, 40), (2, 150), (1, 90)] {
            let mut plus = point.clone();
            plus.q[c][x] += h;
            let mut minus = point.clone();
            minus.q[c][x] -= h;
            let numeric = (evaluate(&p, &plus, None).unwrap().objective
                - evaluate(&p, &minus, None).unwrap().objective)
                / (2.0 * h);
            assert!(
                (numeric - dq[c][x]).abs() <= 1e-4 * numeric.abs().max(1e-12 * at.objective),
                "dq[{c}][{x}]: {} vs {numeric}",
                dq[c][x]
            );
        }
        for i in [0, 17, 60, 119] {
            let mut plus = point.clone();
            plus.v[i] += h;
            let mut minus = point.clone();
            minus.v[i] -= h;
            let numeric = (evaluate(&p, &plus, None).unwrap().objective
                - evaluate(&p, &minus, None).unwrap().objective)
                / (2.0 * h);
            assert!(
                (numeric - dv[i]).abs() <= 1e-4 * numeric.abs().max(1e-12 * at.objective),
                "dv[{i}]: {} vs {numeric}",
                dv[i]
            );
        }
    }

    #[test]
    fn projection_qp_beats_clipped_reverse_radiosity_with_the_leds_off() {
        let s = setup();
        let p = problem(&s);
        let projection = solve(
            &p,
            &Method::from_name("projection").unwrap(),
            &Progress::new(),
        )
        .unwrap();
        let qp = solve(
            &p,
            &Method::from_name("projection-qp").unwrap(),
            &Progress::new(),
        )
        .unwrap();
        assert_eq!(qp.method, "projection-qp");
        assert!(qp.led_values.iter().all(|&v| v == 0.0), "the LEDs stay off");
        assert!(
            qp.mse < projection.mse,
            "qp {} vs projection {}",
            qp.mse,
            projection.mse
        );
    }

    #[test]
    fn joint_improves_on_proposed() {
        let s = setup();
        let p = problem(&s);
        let proposed = solve(
            &p,
            &Method::from_name("proposed").unwrap(),
            &Progress::new(),
        )
        .unwrap();
        let joint = solve(&p, &Method::from_name("joint").unwrap(), &Progress::new()).unwrap();
        assert_eq!(joint.method, "joint");
        assert!(
            joint.mse < proposed.mse,
            "joint {} vs proposed {}",
            joint.mse,
            proposed.mse
        );
        assert!(joint.led_values.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(
            joint
                .projector_input
                .iter()
                .flatten()
                .all(|p| (0.0..=1.0).contains(p))
        );
    }
}
