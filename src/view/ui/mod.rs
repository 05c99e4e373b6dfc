//! The egui panels: a status bar that is always visible (scene, method, MSE, SSIM, time,
//! progress) and a side panel to edit the installation, choose what is shown and run the
//! methods. Edits go into the scene entities; the simulation re-runs what they invalidate.
//!
//! Each section of the side panel is its own function over the state it edits
//! ([`scene`], [`devices`], [`hardware`], and the view, method and target sections here);
//! edits are written back with `set_if_neq`, so an untouched widget triggers nothing.

mod design;
mod devices;
mod hardware;
mod scene;
mod widgets;

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_egui::{EguiContexts, egui};
use std::sync::Arc;

use super::{CameraMode, FrameTimes, Quantity, ViewSettings};
use crate::hardware::plugin::Hardware;
use crate::hardware::projector_output::ProjectorOutputs;
use crate::model::optimisation::{Method, MethodKind, Objective, UpdateRule};
use crate::sim::design::{DesignJobs, RequestedStudy};
use crate::sim::timeline::{LiveMovie, MovieTimeline};
use crate::sim::{
    LoadScene, MethodChoice, Projector, Rerun, SceneFileWatch, SceneSettings, Screen, SimResults,
    SimStatus, Target, UvLedArray,
};
use crate::simulate;
use widgets::{drag, drag_u32};

/// Text fields that are edited before they are applied.
#[derive(Default)]
pub struct UiState {
    scene_path: String,
    target_path: String,
    message: Option<String>,
    initialised: bool,
    port: String,
    ports: Vec<String>,
    design: design::DesignFields,
    /// A study was asked for on the command line: its section comes first, open.
    design_first: bool,
}

/// The simulation's state and the method controls.
#[derive(SystemParam)]
pub struct SimControls<'w> {
    status: Res<'w, SimStatus>,
    results: Res<'w, SimResults>,
    method: ResMut<'w, MethodChoice>,
    rerun: ResMut<'w, Rerun>,
}

/// The scene's entities and files, as the panels edit them.
#[derive(SystemParam)]
pub struct SceneEdits<'w, 's> {
    screens: Query<'w, 's, &'static mut Screen>,
    projectors: Query<'w, 's, &'static mut Projector>,
    arrays: Query<'w, 's, &'static mut UvLedArray>,
    settings: Option<ResMut<'w, SceneSettings>>,
    targets: Query<'w, 's, &'static mut Target>,
    loads: MessageWriter<'w, LoadScene>,
    watch: ResMut<'w, SceneFileWatch>,
}

/// The hardware, when the app drives it.
#[derive(SystemParam)]
pub struct Devices<'w> {
    hardware: Option<ResMut<'w, Hardware>>,
    output: Option<ResMut<'w, ProjectorOutputs>>,
}

/// Draws every panel.
pub fn panels(
    mut contexts: EguiContexts,
    mut settings: ResMut<ViewSettings>,
    mut simulation: SimControls,
    mut scene: SceneEdits,
    devices: Devices,
    times: Res<FrameTimes>,
    timeline: Option<ResMut<MovieTimeline>>,
    live: Option<Res<LiveMovie>>,
    (mut jobs, requested): (Option<ResMut<DesignJobs>>, Option<Res<RequestedStudy>>),
    mut state: Local<UiState>,
) -> Result {
    let ctx = contexts.ctx_mut()?;
    if !state.initialised {
        state.initialised = true;
        state.scene_path = scene
            .watch
            .path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        state.target_path = scene
            .targets
            .iter()
            .next()
            .map(|t| t.image.name.clone())
            .unwrap_or_default();
        if let Some(request) = requested.as_ref().and_then(|r| r.0.as_ref()) {
            state.design = design::DesignFields::from(request);
            state.design_first = true;
        }
    }
    if settings.camera == CameraMode::Compare && simulation.results.comparison.len() == 3 {
        compare_labels(ctx, &settings, &simulation.results);
    }
    if settings.hide_ui {
        return Ok(());
    }
    let mut root = egui::Ui::new(
        ctx.clone(),
        "interreflect".into(),
        egui::UiBuilder::new()
            .layer_id(egui::LayerId::background())
            .max_rect(ctx.viewport_rect()),
    );
    egui::Panel::top("status").show(&mut root, |ui| {
        status_bar(ui, &simulation, scene.settings.as_deref(), &times, &state);
    });
    egui::Panel::left("controls")
        .exact_size(320.0)
        .resizable(false)
        .show(&mut root, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                if let Some(mut timeline) = timeline {
                    egui::CollapsingHeader::new("Movie")
                        .default_open(true)
                        .show(ui, |ui| movie_section(ui, &mut timeline));
                } else if let Some(live) = live {
                    egui::CollapsingHeader::new("Live movie")
                        .default_open(true)
                        .show(ui, |ui| live_section(ui, &live));
                }
                let first = state.design_first;
                if let (true, Some(jobs)) = (first, jobs.as_mut()) {
                    design_header(ui, true, jobs, &simulation, &mut scene, &mut state);
                }
                side_panel(
                    ui,
                    &mut settings,
                    &mut simulation,
                    &mut scene,
                    devices,
                    &mut state,
                );
                if let (false, Some(jobs)) = (first, jobs.as_mut()) {
                    design_header(ui, false, jobs, &simulation, &mut scene, &mut state);
                }
            });
        });
    Ok(())
}

/// The Design section (open at first when `open`).
fn design_header(
    ui: &mut egui::Ui,
    open: bool,
    jobs: &mut DesignJobs,
    simulation: &SimControls,
    scene: &mut SceneEdits,
    state: &mut UiState,
) {
    egui::CollapsingHeader::new("Design")
        .default_open(open)
        .show(ui, |ui| {
            design::design_section(
                ui,
                &mut state.design,
                jobs,
                (&simulation.status, &simulation.results, &simulation.method),
                &scene.targets,
                &mut scene.loads,
            );
        });
}

/// The side panel's sections, top to bottom.
fn side_panel(
    ui: &mut egui::Ui,
    settings: &mut ResMut<ViewSettings>,
    simulation: &mut SimControls,
    scene: &mut SceneEdits,
    devices: Devices,
    state: &mut UiState,
) {
    egui::CollapsingHeader::new("View")
        .default_open(true)
        .show(ui, |ui| view_section(ui, settings));
    egui::CollapsingHeader::new("Method")
        .default_open(true)
        .show(ui, |ui| method_section(ui, simulation));
    egui::CollapsingHeader::new("Target").show(ui, |ui| target_section(ui, state, scene));
    egui::CollapsingHeader::new("Scene").show(ui, |ui| {
        scene::scene_section(
            ui,
            state,
            &simulation.status,
            &mut scene.loads,
            &mut scene.watch,
            &mut scene.screens,
        );
    });
    egui::CollapsingHeader::new("Projectors").show(ui, |ui| {
        devices::projector_section(
            ui,
            &mut scene.projectors,
            scene.settings.as_mut().map(|s| s.reborrow()),
            simulation.results.simulation.as_deref(),
        )
    });
    if let Some(material) = scene.settings.as_mut() {
        egui::CollapsingHeader::new("Photochromic coating")
            .show(ui, |ui| devices::coating_section(ui, material.reborrow()));
    }
    if let Some(hardware) = devices.hardware {
        egui::CollapsingHeader::new("Hardware").show(ui, |ui| {
            hardware::hardware_section(ui, hardware, devices.output, state);
        });
    }
    egui::CollapsingHeader::new("UV LEDs")
        .show(ui, |ui| devices::led_section(ui, &mut scene.arrays));
}

/// The movie's timeline: play or pause, the frame (a slider to scrub), its time and MSE.
fn movie_section(ui: &mut egui::Ui, timeline: &mut ResMut<MovieTimeline>) {
    let frames = timeline.frames();
    let frame = timeline.frame();
    ui.horizontal(|ui| {
        let label = if timeline.playing { "Pause" } else { "Play" };
        if ui.button(label).clicked() {
            timeline.playing = !timeline.playing;
        }
        let mut scrubbed = frame;
        let slider = egui::Slider::new(&mut scrubbed, frames.start..=frames.end - 1).text("frame");
        if ui.add(slider).changed() && scrubbed != frame {
            timeline.playing = false;
            timeline.seek(scrubbed);
        }
    });
    let mse = timeline
        .mse
        .get(frame - frames.start)
        .map_or(String::new(), |m| format!(", MSE {m:.2}"));
    ui.label(format!(
        "{:.2} s of {:.2} s at {} fps{mse}",
        frame as f64 / timeline.track.fps,
        frames.end as f64 / timeline.track.fps,
        timeline.track.fps
    ));
    ui.label("The screens show the frame's perceived light, reflectance or UV (View: colour by), at patch level.");
}

/// The live playback: play or pause, the frame, and whether the compensation keeps up.
fn live_section(ui: &mut egui::Ui, live: &LiveMovie) {
    let Some((_, player)) = &live.player else {
        ui.label("waiting for the scene to be lit");
        return;
    };
    let status = player.status();
    let label = if player.is_paused() { "Play" } else { "Pause" };
    if ui.button(label).clicked() {
        player.set_paused(!player.is_paused());
    }
    if let Some(error) = &status.error {
        ui.colored_label(egui::Color32::LIGHT_RED, error);
        return;
    }
    let budget = 1e3 / live.fps;
    match (status.shown.as_ref(), status.median_ms()) {
        (Some(frame), Some(median)) => {
            ui.label(format!(
                "frame {} of {} at {} fps, MSE {:.2}",
                frame.frame,
                live.frames.index.content.len(),
                live.fps,
                frame.mse
            ));
            let text = format!(
                "{median:.1} ms per frame (budget {budget:.1} ms); {} computed, {} dropped",
                status.computed, status.dropped
            );
            if median <= budget {
                ui.label(format!("keeping up: {text}"));
            } else {
                ui.colored_label(egui::Color32::LIGHT_RED, format!("not keeping up: {text}"));
            }
        }
        _ => {
            ui.label("solving the first frame's ideal");
        }
    }
}

/// Scene name, what is running, the last result's figures, the frame time, and errors.
fn status_bar(
    ui: &mut egui::Ui,
    simulation: &SimControls,
    scene: Option<&SceneSettings>,
    times: &FrameTimes,
    state: &UiState,
) {
    ui.horizontal(|ui| {
        if let Some(s) = scene {
            ui.strong(&s.name);
        }
        ui.separator();
        ui.label(status_line(
            &simulation.status,
            &simulation.results,
            &simulation.method,
        ));
        if let Some(last) = times.busy.last().or(times.idle.last()) {
            ui.separator();
            ui.label(format!("frame {:.1} ms", 1e3 * last));
        }
    });
    if let Some(error) = &simulation.status.error {
        ui.colored_label(egui::Color32::from_rgb(255, 110, 90), error);
    }
    for warning in &simulation.status.warnings {
        ui.colored_label(egui::Color32::from_rgb(240, 200, 80), warning);
    }
    if let Some(message) = &state.message {
        ui.label(message);
    }
}

fn status_line(status: &SimStatus, results: &SimResults, method: &MethodChoice) -> String {
    let mut line = String::new();
    if let Some(progress) = &status.form_factor_progress {
        line += &format!("form factors {:.0} %   ", 100.0 * progress.fraction());
    }
    if let Some(progress) = &status.solve_progress {
        line += &format!(
            "{} {:.0} %   ",
            method.0.name(),
            100.0 * progress.fraction()
        );
    }
    if let Some(simulation) = &results.simulation {
        let s = &simulation.solution;
        line += &format!(
            "{}: MSE {:.2}   SSIM {:.4}   image MSE {:.1}   image SSIM {:.3}   delivered MSE {:.2}   {} iteration(s)   {:.0} ms",
            s.method,
            s.mse,
            simulation.ssim,
            simulation.image_mse,
            simulation.image_ssim,
            simulation.delivered_mse,
            s.iterations,
            s.timings_ms.total
        );
    } else if line.is_empty() {
        line = "waiting for the scene".into();
    }
    line
}

/// What the screens are coloured by, the camera, overlays, walking speed.
fn view_section(ui: &mut egui::Ui, settings: &mut ResMut<ViewSettings>) {
    let mut edited = settings.clone();
    egui::ComboBox::from_label("colour by")
        .selected_text(edited.quantity.label())
        .show_ui(ui, |ui| {
            for q in Quantity::ALL {
                ui.selectable_value(&mut edited.quantity, q, q.label());
            }
        });
    egui::ComboBox::from_label("camera")
        .selected_text(edited.camera.label())
        .show_ui(ui, |ui| {
            for c in CameraMode::ALL {
                ui.selectable_value(&mut edited.camera, c, c.label());
            }
        });
    ui.checkbox(&mut edited.overlays, "projectors, LEDs, viewer");
    ui.add(
        egui::Slider::new(&mut edited.walk_speed, 0.01..=20.0)
            .logarithmic(true)
            .text("walk speed m/s"),
    );
    settings.set_if_neq(edited);
}

/// The method and its settings, run again, progress and cancel, the MSE plot.
fn method_section(ui: &mut egui::Ui, simulation: &mut SimControls) {
    let mut chosen = simulation.method.0;
    egui::ComboBox::from_label("method")
        .selected_text(chosen.name())
        .show_ui(ui, |ui| {
            for kind in MethodKind::ALL {
                let selected = chosen.kind() == kind;
                if ui.selectable_label(selected, kind.name()).clicked() && !selected {
                    chosen = Method::defaults(kind);
                }
            }
        });
    if let Method::Proposed(options) = &mut chosen {
        let mut iterations = options.max_iterations as u32;
        drag_u32(ui, "iterations M", &mut iterations, 1..=500);
        options.max_iterations = iterations as usize;
        drag(ui, "phi", &mut options.phi, 0.01, 0.01..=4.0);
        drag(ui, "epsilon", &mut options.epsilon, 0.01, 0.0..=100.0);
        ui.horizontal(|ui| {
            ui.radio_value(&mut options.rule, UpdateRule::Eq15, "Eq. 15");
            ui.radio_value(&mut options.rule, UpdateRule::Eq16, "Eq. 16");
        });
    }
    if let Method::Joint(options) | Method::ProjectionQp(options) = &mut chosen {
        let mut steps = options.max_iterations as u32;
        drag_u32(ui, "gradient steps", &mut steps, 1..=2000);
        options.max_iterations = steps as usize;
        ui.horizontal(|ui| {
            ui.label("minimise");
            ui.radio_value(
                &mut options.objective,
                Objective::Patches,
                "per-patch error",
            )
            .on_hover_text("The paper's measure: each patch's mean light");
            ui.radio_value(&mut options.objective, Objective::Image, "image error")
                .on_hover_text(
                    "Also the target's detail finer than the patches that a patch's light \
                     leaves no headroom for: a sharper image, a higher per-patch MSE",
                );
        });
    }
    simulation.method.set_if_neq(MethodChoice(chosen));
    ui.horizontal(|ui| {
        if ui.button("run again").clicked() {
            simulation.rerun.0 += 1;
        }
        if let Some(progress) = &simulation.status.solve_progress {
            ui.add(egui::ProgressBar::new(progress.fraction()).show_percentage());
            if ui.button("cancel").clicked() {
                progress.cancel();
            }
        }
    });
    if let Some(result) = &simulation.results.simulation {
        let points: Vec<[f64; 2]> = result
            .solution
            .mse_history
            .iter()
            .enumerate()
            .map(|(i, m)| [i as f64, *m])
            .collect();
        egui_plot::Plot::new("mse per iteration")
            .height(140.0)
            .width(290.0)
            .x_axis_label("iteration")
            .y_axis_label("MSE")
            .show(ui, |plot| plot.line(egui_plot::Line::new("MSE", points)));
    }
}

/// Load another target image.
fn target_section(ui: &mut egui::Ui, state: &mut UiState, scene: &mut SceneEdits) {
    ui.text_edit_singleline(&mut state.target_path);
    if ui.button("load image").clicked() {
        match simulate::load_target(std::path::Path::new(&state.target_path)) {
            Ok(image) => {
                for mut target in &mut scene.targets {
                    target.image = Arc::new(image.clone());
                }
                state.message = None;
            }
            Err(error) => state.message = Some(format!("{error:#}")),
        }
    }
}

/// Names and numbers over the three columns of the comparison view.
fn compare_labels(ctx: &egui::Context, settings: &ViewSettings, results: &SimResults) {
    let screen = ctx.viewport_rect();
    let scale = ctx.pixels_per_point();
    let left = if settings.hide_ui {
        0.0
    } else {
        super::cameras::COMPARE_PANEL_WIDTH as f32 / scale
    };
    let width = (screen.width() - left) / 3.0;
    for (slot, simulation) in results.comparison.iter().enumerate() {
        let s = &simulation.solution;
        egui::Area::new(egui::Id::new(("compare", slot)))
            .fixed_pos(egui::pos2(
                left + width * slot as f32 + 8.0,
                screen.top() + 36.0,
            ))
            .show(ctx, |ui| {
                ui.label(
                    egui::RichText::new(format!(
                        "{}\nMSE {:.1}  SSIM {:.3}",
                        s.method, s.mse, simulation.ssim
                    ))
                    .color(egui::Color32::WHITE)
                    .background_color(egui::Color32::from_black_alpha(160)),
                );
            });
    }
}
