//! The Design panel: a small study of one field of the current scene with a live plot
//! (clicking a point loads its scene), and `place-leds` on the current scene and target,
//! the LEDs moving as it keeps better layouts.

use bevy::prelude::*;
use bevy_egui::egui;

use crate::model::optimisation::MethodKind;
use crate::sim::design::{DesignJobs, StudyRequest};
use crate::sim::{LoadScene, MethodChoice, SimResults, SimStatus, Target};

/// What the panel's fields hold between frames.
pub struct DesignFields {
    path: String,
    from: f64,
    to: f64,
    steps: u32,
    rounds: u32,
    message: Option<String>,
}

impl Default for DesignFields {
    fn default() -> Self {
        Self {
            path: "material.r_min".into(),
            from: 0.2,
            to: 0.6,
            steps: 5,
            rounds: 20,
            message: None,
        }
    }
}

impl From<&StudyRequest> for DesignFields {
    /// The fields showing `request` (`view --design-study`).
    fn from(request: &StudyRequest) -> Self {
        Self {
            path: request.path.clone(),
            from: request.from,
            to: request.to,
            steps: request.steps,
            ..Self::default()
        }
    }
}

/// The panel.
pub fn design_section(
    ui: &mut egui::Ui,
    fields: &mut DesignFields,
    jobs: &mut DesignJobs,
    (status, results, method): (&SimStatus, &SimResults, &MethodChoice),
    targets: &Query<&mut Target>,
    loads: &mut MessageWriter<LoadScene>,
) {
    study_part(ui, fields, jobs, (status, method), targets, loads);
    ui.separator();
    placement_part(ui, fields, jobs, results, method);
}

/// The study: its fields, run and stop, the live plot, the points (click to load).
fn study_part(
    ui: &mut egui::Ui,
    fields: &mut DesignFields,
    jobs: &mut DesignJobs,
    (status, method): (&SimStatus, &MethodChoice),
    targets: &Query<&mut Target>,
    loads: &mut MessageWriter<LoadScene>,
) {
    ui.label("Study one field of this scene (current target and method):");
    ui.text_edit_singleline(&mut fields.path);
    ui.horizontal(|ui| {
        ui.label("from");
        ui.add(egui::DragValue::new(&mut fields.from).speed(0.001));
        ui.label("to");
        ui.add(egui::DragValue::new(&mut fields.to).speed(0.001));
    });
    ui.add(egui::Slider::new(&mut fields.steps, 2..=20).text("values"));
    let running = jobs.study.as_ref().is_some_and(|j| !j.done);
    ui.horizontal(|ui| {
        if ui
            .add_enabled(!running, egui::Button::new("run study"))
            .clicked()
        {
            fields.message = match (status.scene.as_ref(), targets.iter().next()) {
                (Some(scene), Some(target)) => jobs
                    .start_study(
                        scene,
                        target.image.clone(),
                        StudyRequest {
                            path: fields.path.clone(),
                            from: fields.from,
                            to: fields.to,
                            steps: fields.steps,
                            method: method.0.kind(),
                        },
                    )
                    .err(),
                _ => Some("no valid scene and target yet".into()),
            };
        }
        if running && ui.button("stop").clicked() {
            jobs.cancel_study();
        }
    });
    if let Some(message) = &fields.message {
        ui.colored_label(egui::Color32::LIGHT_RED, message);
    }
    if let Some(job) = &jobs.study {
        let done: Vec<[f64; 2]> = job
            .points
            .iter()
            .filter_map(|p| p.mse.map(|m| [p.value, m]))
            .collect();
        ui.label(format!(
            "{} = {:.4} .. {:.4}: {} of {} points ({})",
            job.request.path,
            job.request.from,
            job.request.to,
            done.len(),
            job.points.len(),
            job.request.method.name()
        ));
        if let Some(error) = &job.error {
            ui.colored_label(egui::Color32::LIGHT_RED, error);
        }
        egui_plot::Plot::new("design study")
            .height(140.0)
            .width(290.0)
            .x_axis_label(job.request.path.as_str())
            .y_axis_label("MSE")
            .show(ui, |plot| {
                plot.line(egui_plot::Line::new("MSE", done.clone()));
                plot.points(egui_plot::Points::new("points", done).radius(3.0));
            });
        let best = job
            .points
            .iter()
            .enumerate()
            .filter_map(|(k, p)| p.mse.map(|m| (k, m)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k);
        for (k, point) in job.points.iter().enumerate() {
            let text = match point.mse {
                Some(mse) => format!("{k}: {:.4} -> MSE {mse:.3}", point.value),
                None => format!("{k}: {:.4}", point.value),
            };
            let label = if Some(k) == best {
                format!("{text} (best)")
            } else {
                text
            };
            if ui
                .selectable_label(false, label)
                .on_hover_text("load this point's scene")
                .clicked()
            {
                loads.write(LoadScene {
                    scene: point.scene.clone(),
                    origin: format!(
                        "design study point {k} ({} = {})",
                        job.request.path, point.value
                    ),
                });
            }
        }
    }
}

/// The placement: rounds, start and stop, its progress and the MSE it kept.
fn placement_part(
    ui: &mut egui::Ui,
    fields: &mut DesignFields,
    jobs: &mut DesignJobs,
    results: &SimResults,
    method: &MethodChoice,
) {
    ui.label("Place the LEDs for the current target:");
    ui.add(egui::Slider::new(&mut fields.rounds, 1..=100).text("rounds"));
    let placing = jobs.placement.as_ref().is_some_and(|j| !j.done);
    let uses_leds = matches!(method.0.kind(), MethodKind::Proposed | MethodKind::Joint);
    ui.horizontal(|ui| {
        let ready = !placing && uses_leds;
        let clicked = ui
            .add_enabled(ready, egui::Button::new("place LEDs"))
            .clicked();
        if let (true, Some(simulator), Some(simulation)) =
            (clicked, &results.simulator, &results.simulation)
        {
            jobs.start_placement(
                simulator.clone(),
                simulation.target.clone(),
                method.0,
                fields.rounds as usize,
            );
        }
        if placing && ui.button("stop").clicked() {
            jobs.cancel_placement();
        }
    });
    if !uses_leds {
        ui.label("(choose proposed or joint: the methods that use the LEDs)");
    }
    if let Some(job) = &jobs.placement {
        let kept: Vec<[f64; 2]> = job
            .rounds
            .iter()
            .enumerate()
            .filter(|(_, r)| r.1)
            .map(|(k, r)| [k as f64 + 1.0, r.0])
            .collect();
        ui.label(match (job.result, &job.error) {
            (_, Some(error)) => format!("stopped: {error}"),
            (Some((from, to)), _) => format!(
                "done: MSE {from:.3} -> {to:.3} in {} rounds ({} kept)",
                job.rounds.len(),
                kept.len()
            ),
            _ => format!("round {}, {} kept", job.rounds.len(), kept.len()),
        });
        egui_plot::Plot::new("placement")
            .height(120.0)
            .width(290.0)
            .x_axis_label("round")
            .y_axis_label("MSE kept")
            .show(ui, |plot| plot.line(egui_plot::Line::new("MSE", kept)));
    }
}
