//! The sections of the devices: projectors, the photochromic coating, the UV LED arrays.

use bevy::prelude::*;
use bevy_egui::egui;

use super::widgets::{drag, drag_u32, drag3};
use crate::scene::{BlendDef, LedLayoutDef, LedSpreadDef};
use crate::sim::{Projector, SceneSettings, UvLedArray};
use crate::simulate::Simulation;
use crate::view::overlay::projector_colour;

/// How the projectors share the light, then one panel per projector in its frustum's
/// colour: what it does in the last solution, its pose, optics and response.
pub fn projector_section(
    ui: &mut egui::Ui,
    projectors: &mut Query<&mut Projector>,
    settings: Option<Mut<SceneSettings>>,
    simulation: Option<&Simulation>,
) {
    if let Some(settings) = settings {
        blend_editor(ui, settings, simulation);
    }
    let mut sorted: Vec<Mut<Projector>> = projectors.iter_mut().collect();
    sorted.sort_by_key(|p| p.order);
    for mut projector in sorted {
        let colour = egui_colour(projector_colour(projector.order));
        let title = egui::RichText::new(format!("projector {}", projector.def.name)).color(colour);
        let summary =
            simulation.and_then(|s| s.projectors.iter().find(|p| p.name == projector.def.name));
        egui::CollapsingHeader::new(title)
            .id_salt(("projector", projector.order))
            .default_open(true)
            .show(ui, |ui| {
                if let Some(summary) = summary {
                    ui.label(format!(
                        "reaches {} patches ({} shared with another projector)",
                        summary.patches_reached, summary.overlap_patches
                    ));
                    ui.label(format!(
                        "{:.1} % of the direct light, {:.1} % of its inputs clipped",
                        100.0 * summary.share_of_light,
                        100.0 * summary.clipped_fraction
                    ));
                }
                projector_editor(ui, &mut projector);
            });
    }
}

/// The blend: feathered or optimal, with the misregistration it is made for and how the
/// last split went.
fn blend_editor(
    ui: &mut egui::Ui,
    mut settings: Mut<SceneSettings>,
    simulation: Option<&Simulation>,
) {
    let mut blend = settings.blend;
    ui.horizontal(|ui| {
        ui.label("blend");
        let optimal = matches!(blend, BlendDef::Optimal { .. });
        if ui.selectable_label(!optimal, "feathered").clicked() {
            blend = BlendDef::Feathered;
        }
        if ui.selectable_label(optimal, "optimal").clicked() && !optimal {
            blend = BlendDef::Optimal {
                misregistration_px: 1.0,
            };
        }
    });
    if let BlendDef::Optimal { misregistration_px } = &mut blend {
        drag(
            ui,
            "misregistration px",
            misregistration_px,
            0.05,
            0.05..=100.0,
        );
    }
    if let Some(split) = simulation.and_then(|s| s.solution.split) {
        ui.label(format!(
            "misregistration error {:.3} of the feathered split's, {} sweeps{}",
            split.improvement(),
            split.sweeps,
            if split.converged {
                ""
            } else {
                " (not converged)"
            }
        ));
    }
    if blend != settings.blend {
        settings.blend = blend;
    }
}

/// A Bevy colour as egui draws it.
fn egui_colour(colour: Color) -> egui::Color32 {
    let [r, g, b, _] = colour.to_srgba().to_u8_array();
    egui::Color32::from_rgb(r, g, b)
}

/// Pose, optics and response of one projector.
fn projector_editor(ui: &mut egui::Ui, projector: &mut Mut<Projector>) {
    let mut edited = projector.clone();
    let def = &mut edited.def;
    drag3(ui, "position", &mut def.position, 0.001);
    drag3(ui, "look at", &mut def.look_at, 0.001);
    if let Some(fov) = def.fov_y_deg.as_mut() {
        drag(ui, "vertical FOV deg", fov, 0.1, 1.0..=170.0);
    } else if let Some(throw_ratio) = def.throw_ratio.as_mut() {
        drag(ui, "throw ratio", throw_ratio, 0.005, 0.05..=20.0);
    }
    drag(
        ui,
        "lens shift right",
        &mut def.lens_shift[0],
        0.005,
        -1.0..=1.0,
    );
    drag(
        ui,
        "lens shift up",
        &mut def.lens_shift[1],
        0.005,
        -1.0..=1.0,
    );
    drag(ui, "gamma", &mut def.gamma, 0.01, 0.1..=5.0);
    drag(ui, "black level", &mut def.black_level, 0.0005, 0.0..=0.5);
    if let Some(power) = def.power.as_mut() {
        drag(ui, "power W/sr", power, 0.01, 0.0001..=1e6);
    } else if let Some(lumens) = def.lumens.as_mut() {
        drag(ui, "ANSI lumens", lumens, 10.0, 1.0..=1e6);
    }
    projector.set_if_neq(edited);
}

/// Contrast and sensitivity of the coating.
pub fn coating_section(ui: &mut egui::Ui, mut settings: Mut<SceneSettings>) {
    let mut material = settings.material.clone();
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
    settings
        .reborrow()
        .map_unchanged(|s| &mut s.material)
        .set_if_neq(material);
}

/// Layout, spread and depth of every LED array.
pub fn led_section(ui: &mut egui::Ui, arrays: &mut Query<&mut UvLedArray>) {
    for mut array in arrays.iter_mut() {
        let mut edited = array.clone();
        let def = &mut edited.def;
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
        array.set_if_neq(edited);
    }
}
