//! The egui panels: a status bar that is always visible (scene, method, MSE, SSIM, time,
//! progress) and a side panel to edit the installation, choose what is shown and run the
//! methods. Edits go into the scene entities; the simulation re-runs what they invalidate.

use bevy::prelude::*;
use bevy_egui::{EguiContexts, egui};
use std::sync::Arc;

use crate::model::compensation::{Method, UpdateRule};
use crate::scene::{LedLayoutDef, LedSpreadDef, ShapeDef};
use crate::sim::Screen;
use crate::sim::{
    LoadScene, MethodChoice, Projector, Rerun, SceneSettings, SimResults, SimStatus, Target,
    UvLedArray,
};
use crate::simulate;

use super::{CameraMode, FrameTimes, Quantity, ViewSettings};
use crate::sim::SceneFileWatch;

/// Text fields that are edited before they are applied.
#[derive(Default)]
pub struct UiState {
    scene_path: String,
    target_path: String,
    message: Option<String>,
    initialised: bool,
    port: String,
    ports: Vec<String>,
}

fn hardware_panel(
    ui: &mut egui::Ui,
    hardware: &mut crate::hardware::plugin::Hardware,
    output: Option<ResMut<crate::hardware::projector_output::ProjectorOutput>>,
    state: &mut UiState,
) {
    use crate::hardware::link::{LinkConfig, ports};
    let link = hardware.snapshot();
    if state.port.is_empty()
        && let Some(port) = &link.port
    {
        state.port = port.clone();
    }
    ui.horizontal(|ui| {
        ui.label("port");
        ui.text_edit_singleline(&mut state.port);
    });
    ui.horizontal(|ui| {
        if ui.button("list ports").clicked() {
            state.ports = ports();
            if state.ports.is_empty() {
                state.message = Some("no serial ports found".into());
            }
        }
        if ui.button("connect").clicked() && !state.port.is_empty() {
            hardware.connect(LinkConfig::new(state.port.clone()));
        }
        if ui.button("disconnect").clicked() {
            hardware.disconnect();
        }
    });
    for port in state.ports.clone() {
        if ui.selectable_label(state.port == port, &port).clicked() {
            state.port = port;
        }
    }
    let mut auto = hardware.auto_send;
    ui.checkbox(&mut auto, "send every new solution");
    if auto != hardware.auto_send {
        hardware.auto_send = auto;
    }
    let stats = &link.stats;
    ui.label(match (&link.port, link.connected) {
        (Some(port), true) => format!("connected to {port}"),
        (Some(port), false) => format!("{port}: not connected, retrying every second"),
        (None, _) => "not connected".into(),
    });
    ui.label(format!(
        "{} frames sent, {} retries, {} NAKs, {} timeouts, {} failures",
        link.frames, stats.retries, stats.naks, stats.timeouts, stats.failures
    ));
    if let Some((sequence, when)) = stats.last_ack {
        ui.label(format!(
            "last ACK: frame {sequence}, {:.1} s ago",
            when.elapsed().as_secs_f32()
        ));
    }
    if let Some(error) = &stats.last_error {
        ui.colored_label(egui::Color32::from_rgb(255, 150, 90), error);
    }
    if let Some(mut output) = output {
        let mut pattern = output.pattern;
        egui::ComboBox::from_label("projector shows")
            .selected_text(pattern.label())
            .show_ui(ui, |ui| {
                for p in crate::hardware::projector_output::Pattern::ALL {
                    ui.selectable_value(&mut pattern, p, p.label());
                }
            });
        if pattern != output.pattern {
            output.pattern = pattern;
        }
    }
}

fn drag(
    ui: &mut egui::Ui,
    label: &str,
    value: &mut f64,
    speed: f64,
    range: std::ops::RangeInclusive<f64>,
) {
    ui.horizontal(|ui| {
        ui.label(label);
        ui.add(egui::DragValue::new(value).speed(speed).range(range));
    });
}

fn drag_u32(ui: &mut egui::Ui, label: &str, value: &mut u32, range: std::ops::RangeInclusive<u32>) {
    ui.horizontal(|ui| {
        ui.label(label);
        ui.add(egui::DragValue::new(value).speed(1.0).range(range));
    });
}

fn drag3(ui: &mut egui::Ui, label: &str, value: &mut [f64; 3], speed: f64) {
    ui.horizontal(|ui| {
        ui.label(label);
        for v in value.iter_mut() {
            ui.add(egui::DragValue::new(v).speed(speed));
        }
    });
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
            "{}: MSE {:.2}   SSIM {:.4}   {} iteration(s)   {:.0} ms",
            s.method, s.mse, simulation.ssim, s.iterations, s.timings_ms.total
        );
    } else if line.is_empty() {
        line = "waiting for the scene".into();
    }
    line
}

const SHAPE_KINDS: [&str; 5] = ["corner", "CAVE", "cylinder", "dome", "sphere"];

fn shape_kind(shape: &ShapeDef) -> &'static str {
    match shape {
        ShapeDef::Corner { .. } => "corner",
        ShapeDef::Cave { .. } => "CAVE",
        ShapeDef::Cylinder { .. } => "cylinder",
        ShapeDef::Dome { .. } => "dome",
        ShapeDef::Sphere { .. } => "sphere",
    }
}

/// A shape of another kind about the size of `shape`, with a similar number of patches.
fn reshaped(shape: &ShapeDef, kind: &str) -> ShapeDef {
    use crate::scene::CaveFace;
    let (size, columns, rows) = match *shape {
        ShapeDef::Corner {
            wall_width,
            height,
            columns,
            rows,
        } => (wall_width.max(height), columns, rows),
        ShapeDef::Cave {
            width,
            height,
            depth,
            patches_per_metre,
            ..
        } => {
            let size = width.max(height).max(depth);
            let n = (size * patches_per_metre).round().max(2.0) as u32;
            (size, 2 * n, n)
        }
        ShapeDef::Cylinder {
            radius,
            height,
            columns,
            rows,
            ..
        } => (radius.max(height), columns, rows),
        ShapeDef::Dome {
            radius,
            columns,
            rows,
            ..
        }
        | ShapeDef::Sphere {
            radius,
            columns,
            rows,
        } => (radius, columns, rows),
    };
    let columns = columns.max(2) + columns % 2;
    match kind {
        "corner" => ShapeDef::Corner {
            wall_width: size,
            height: size,
            columns,
            rows,
        },
        "CAVE" => ShapeDef::Cave {
            width: size,
            height: size,
            depth: size,
            faces: vec![
                CaveFace::Front,
                CaveFace::Left,
                CaveFace::Right,
                CaveFace::Floor,
            ],
            patches_per_metre: f64::from(rows) / size,
        },
        "cylinder" => ShapeDef::Cylinder {
            radius: size,
            height: size,
            angle_deg: 120.0,
            columns,
            rows,
        },
        "dome" => ShapeDef::Dome {
            radius: size,
            cap_angle_deg: 90.0,
            columns,
            rows,
        },
        _ => ShapeDef::Sphere {
            radius: size,
            columns,
            rows,
        },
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

/// Draws every panel.
pub fn panels(
    mut contexts: EguiContexts,
    mut settings: ResMut<ViewSettings>,
    status: Res<SimStatus>,
    results: Res<SimResults>,
    mut method: ResMut<MethodChoice>,
    mut rerun: ResMut<Rerun>,
    mut screens: Query<&mut Screen>,
    mut projectors: Query<&mut Projector>,
    mut arrays: Query<&mut UvLedArray>,
    scene_settings: Option<ResMut<SceneSettings>>,
    mut targets: Query<&mut Target>,
    mut loads: MessageWriter<LoadScene>,
    mut watch: ResMut<SceneFileWatch>,
    times: Res<FrameTimes>,
    (hardware, output): (
        Option<ResMut<crate::hardware::plugin::Hardware>>,
        Option<ResMut<crate::hardware::projector_output::ProjectorOutput>>,
    ),
    mut state: Local<UiState>,
) -> Result {
    let ctx = contexts.ctx_mut()?;
    if !state.initialised {
        state.initialised = true;
        state.scene_path = watch
            .path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        state.target_path = targets
            .iter()
            .next()
            .map(|t| t.image.name.clone())
            .unwrap_or_default();
    }
    if settings.camera == CameraMode::Compare && results.comparison.len() == 3 {
        compare_labels(ctx, &settings, &results);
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
        ui.horizontal(|ui| {
            if let Some(s) = &scene_settings {
                ui.strong(&s.name);
            }
            ui.separator();
            ui.label(status_line(&status, &results, &method));
            if let Some(last) = times.busy.last().or(times.idle.last()) {
                ui.separator();
                ui.label(format!("frame {:.1} ms", 1e3 * last));
            }
        });
        if let Some(error) = &status.error {
            ui.colored_label(egui::Color32::from_rgb(255, 110, 90), error);
        }
        if let Some(message) = &state.message {
            ui.label(message);
        }
    });
    egui::Panel::left("controls")
        .exact_size(320.0)
        .resizable(false)
        .show(&mut root, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                egui::CollapsingHeader::new("View")
                    .default_open(true)
                    .show(ui, |ui| {
                        let mut quantity = settings.quantity;
                        egui::ComboBox::from_label("colour by")
                            .selected_text(quantity.label())
                            .show_ui(ui, |ui| {
                                for q in Quantity::ALL {
                                    ui.selectable_value(&mut quantity, q, q.label());
                                }
                            });
                        let mut camera = settings.camera;
                        egui::ComboBox::from_label("camera")
                            .selected_text(camera.label())
                            .show_ui(ui, |ui| {
                                for c in CameraMode::ALL {
                                    ui.selectable_value(&mut camera, c, c.label());
                                }
                            });
                        let mut overlays = settings.overlays;
                        ui.checkbox(&mut overlays, "projectors, LEDs, viewer");
                        let mut speed = settings.walk_speed;
                        ui.add(
                            egui::Slider::new(&mut speed, 0.01..=20.0)
                                .logarithmic(true)
                                .text("walk speed m/s"),
                        );
                        if quantity != settings.quantity
                            || camera != settings.camera
                            || overlays != settings.overlays
                            || speed != settings.walk_speed
                        {
                            settings.quantity = quantity;
                            settings.camera = camera;
                            settings.overlays = overlays;
                            settings.walk_speed = speed;
                        }
                    });

                egui::CollapsingHeader::new("Method")
                    .default_open(true)
                    .show(ui, |ui| {
                        let mut chosen = method.0;
                        egui::ComboBox::from_label("method")
                            .selected_text(chosen.name())
                            .show_ui(ui, |ui| {
                                for name in Method::NAMES {
                                    let m = Method::from_name(name).expect("known");
                                    let selected = chosen.name() == name;
                                    if ui.selectable_label(selected, name).clicked() && !selected {
                                        chosen = m;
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
                        if chosen != method.0 {
                            method.0 = chosen;
                        }
                        ui.horizontal(|ui| {
                            if ui.button("run again").clicked() {
                                rerun.0 += 1;
                            }
                            if let Some(progress) = &status.solve_progress {
                                ui.add(
                                    egui::ProgressBar::new(progress.fraction()).show_percentage(),
                                );
                                if ui.button("cancel").clicked() {
                                    progress.cancel();
                                }
                            }
                        });
                        if let Some(simulation) = &results.simulation {
                            let history = &simulation.solution.mse_history;
                            let points: Vec<[f64; 2]> = history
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
                    });

                egui::CollapsingHeader::new("Target").show(ui, |ui| {
                    ui.text_edit_singleline(&mut state.target_path);
                    if ui.button("load image").clicked() {
                        match simulate::load_target(std::path::Path::new(&state.target_path)) {
                            Ok(image) => {
                                for mut target in &mut targets {
                                    target.image = Arc::new(image.clone());
                                }
                                state.message = None;
                            }
                            Err(error) => state.message = Some(format!("{error:#}")),
                        }
                    }
                });

                egui::CollapsingHeader::new("Scene").show(ui, |ui| {
                    ui.text_edit_singleline(&mut state.scene_path);
                    ui.horizontal(|ui| {
                        if ui.button("open").clicked() {
                            let path = std::path::PathBuf::from(&state.scene_path);
                            match crate::scene::load(&path) {
                                Ok(scene) => {
                                    loads.write(LoadScene {
                                        scene,
                                        origin: state.scene_path.clone(),
                                    });
                                    watch.path = Some(path);
                                    watch.modified = None;
                                    state.message = None;
                                }
                                Err(error) => state.message = Some(error.to_string()),
                            }
                        }
                        if ui.button("save").clicked() {
                            match &status.scene {
                                Some(scene) => {
                                    let path = std::path::PathBuf::from(&state.scene_path);
                                    state.message = Some(match crate::scene::save(scene, &path) {
                                        Ok(()) => format!("saved {}", path.display()),
                                        Err(error) => error.to_string(),
                                    });
                                }
                                None => state.message = Some("nothing valid to save yet".into()),
                            }
                        }
                    });
                    for mut screen in &mut screens {
                        let mut def = screen.def.clone();
                        ui.label(format!("screen {}", def.name));
                        let mut kind = shape_kind(&def.shape);
                        egui::ComboBox::from_label("shape")
                            .selected_text(kind)
                            .show_ui(ui, |ui| {
                                for k in SHAPE_KINDS {
                                    ui.selectable_value(&mut kind, k, k);
                                }
                            });
                        if kind != shape_kind(&def.shape) {
                            def.shape = reshaped(&def.shape, kind);
                        }
                        match &mut def.shape {
                            ShapeDef::Corner {
                                wall_width,
                                height,
                                columns,
                                rows,
                            } => {
                                drag(ui, "wall width m", wall_width, 0.001, 0.001..=100.0);
                                drag(ui, "height m", height, 0.001, 0.001..=100.0);
                                drag_u32(ui, "columns (both walls)", columns, 2..=1000);
                                *columns += *columns % 2;
                                drag_u32(ui, "rows", rows, 1..=1000);
                            }
                            ShapeDef::Cave {
                                width,
                                height,
                                depth,
                                patches_per_metre,
                                ..
                            } => {
                                drag(ui, "width m", width, 0.01, 0.01..=100.0);
                                drag(ui, "height m", height, 0.01, 0.01..=100.0);
                                drag(ui, "depth m", depth, 0.01, 0.01..=100.0);
                                drag(ui, "patches per metre", patches_per_metre, 0.1, 0.1..=200.0);
                            }
                            ShapeDef::Cylinder {
                                radius,
                                height,
                                angle_deg,
                                columns,
                                rows,
                            } => {
                                drag(ui, "radius m", radius, 0.001, 0.001..=100.0);
                                drag(ui, "height m", height, 0.001, 0.001..=100.0);
                                drag(ui, "angle deg", angle_deg, 1.0, 1.0..=360.0);
                                drag_u32(ui, "columns", columns, 1..=1000);
                                drag_u32(ui, "rows", rows, 1..=1000);
                            }
                            ShapeDef::Dome {
                                radius,
                                cap_angle_deg,
                                columns,
                                rows,
                            } => {
                                drag(ui, "radius m", radius, 0.001, 0.001..=100.0);
                                drag(ui, "cap angle deg", cap_angle_deg, 1.0, 1.0..=180.0);
                                drag_u32(ui, "columns", columns, 1..=1000);
                                drag_u32(ui, "rows", rows, 1..=1000);
                            }
                            ShapeDef::Sphere {
                                radius,
                                columns,
                                rows,
                            } => {
                                drag(ui, "radius m", radius, 0.001, 0.001..=100.0);
                                drag_u32(ui, "columns", columns, 1..=1000);
                                drag_u32(ui, "rows", rows, 1..=1000);
                            }
                        }
                        drag3(ui, "position", &mut def.position, 0.001);
                        drag3(ui, "yaw pitch roll", &mut def.rotation_deg, 0.5);
                        if def != screen.def {
                            screen.def = def;
                        }
                    }
                });

                egui::CollapsingHeader::new("Projector").show(ui, |ui| {
                    for mut projector in &mut projectors {
                        let mut def = projector.def.clone();
                        ui.label(format!("projector {}", def.name));
                        drag3(ui, "position", &mut def.position, 0.001);
                        drag3(ui, "look at", &mut def.look_at, 0.001);
                        drag(ui, "vertical FOV deg", &mut def.fov_y_deg, 0.1, 1.0..=170.0);
                        drag(ui, "gamma", &mut def.gamma, 0.01, 0.1..=5.0);
                        drag(ui, "black level", &mut def.black_level, 0.0005, 0.0..=0.5);
                        drag(ui, "power W/sr", &mut def.power, 0.01, 0.0001..=1e6);
                        if def != projector.def {
                            projector.def = def;
                        }
                    }
                });

                if let Some(mut scene_settings) = scene_settings {
                    egui::CollapsingHeader::new("Photochromic coating").show(ui, |ui| {
                        let mut material = scene_settings.material.clone();
                        let mut contrast = material.r_max[1] / material.r_min[1];
                        drag(
                            ui,
                            "contrast r_max / r_min",
                            &mut contrast,
                            0.05,
                            1.0..=100.0,
                        );
                        for c in 0..3 {
                            material.r_min[c] = material.r_max[c] / contrast;
                        }
                        drag(
                            ui,
                            "sensitivity",
                            &mut material.sensitivity,
                            0.05,
                            0.0..=1000.0,
                        );
                        if material != scene_settings.material {
                            scene_settings.material = material;
                        }
                    });
                }

                if let Some(mut hardware) = hardware {
                    egui::CollapsingHeader::new("Hardware").show(ui, |ui| {
                        hardware_panel(ui, &mut hardware, output, &mut state);
                    });
                }

                egui::CollapsingHeader::new("UV LEDs").show(ui, |ui| {
                    for mut array in &mut arrays {
                        let mut def = array.def.clone();
                        ui.label(format!("behind {}", def.surface));
                        if let LedLayoutDef::Honeycomb {
                            pitch,
                            columns,
                            rows,
                            offset,
                        } = &mut def.layout
                        {
                            drag(ui, "pitch m", pitch, 0.0005, 0.0005..=10.0);
                            drag_u32(ui, "columns", columns, 1..=200);
                            drag_u32(ui, "rows", rows, 1..=200);
                            ui.horizontal(|ui| {
                                ui.label("offset m");
                                ui.add(egui::DragValue::new(&mut offset.0).speed(0.0005));
                                ui.add(egui::DragValue::new(&mut offset.1).speed(0.0005));
                            });
                        }
                        match &mut def.spread {
                            LedSpreadDef::Gaussian { sigma } => {
                                drag(ui, "spread sigma m", sigma, 0.0002, 0.0001..=10.0)
                            }
                            LedSpreadDef::PointSource { exponent } => {
                                drag(ui, "angular exponent", exponent, 0.05, 0.0..=50.0)
                            }
                        }
                        drag(ui, "depth m", &mut def.depth, 0.0005, 0.0001..=10.0);
                        if def != array.def {
                            array.def = def;
                        }
                    }
                });
            });
        });
    Ok(())
}
