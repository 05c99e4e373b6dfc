//! The scene section: open and save scene files, and edit each screen's shape, size,
//! patch counts and pose.

use bevy::prelude::*;
use bevy_egui::egui;

use super::UiState;
use super::widgets::{drag, drag_u32, drag3};
use crate::scene::ShapeDef;
use crate::sim::{LoadScene, SceneFileWatch, Screen, SimStatus};

/// Open and save, then one editor per screen.
pub fn scene_section(
    ui: &mut egui::Ui,
    state: &mut UiState,
    status: &SimStatus,
    loads: &mut MessageWriter<LoadScene>,
    watch: &mut SceneFileWatch,
    screens: &mut Query<&mut Screen>,
) {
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
            state.message = Some(match &status.scene {
                Some(scene) => {
                    let path = std::path::PathBuf::from(&state.scene_path);
                    match crate::scene::save(scene, &path) {
                        Ok(()) => format!("saved {}", path.display()),
                        Err(error) => error.to_string(),
                    }
                }
                None => "nothing valid to save yet".into(),
            });
        }
    });
    for mut screen in screens.iter_mut() {
        let mut edited = screen.clone();
        screen_editor(ui, &mut edited.def);
        screen.set_if_neq(edited);
    }
}

/// The editor of one screen: its kind, sizes, patch counts and pose.
fn screen_editor(ui: &mut egui::Ui, def: &mut crate::scene::ScreenDef) {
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
    shape_editor(ui, &mut def.shape);
    drag3(ui, "position", &mut def.position, 0.001);
    drag3(ui, "yaw pitch roll", &mut def.rotation_deg, 0.5);
}

fn shape_editor(ui: &mut egui::Ui, shape: &mut ShapeDef) {
    match shape {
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
