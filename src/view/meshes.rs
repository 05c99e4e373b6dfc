//! Screen meshes coloured by a per-patch quantity.
//!
//! Each surface becomes a grid mesh with two vertices per patch along each direction; a
//! vertex's colour is the per-patch field interpolated at its surface point exactly as
//! `simulate`'s renderer does (bilinear between patch centres), and the GPU interpolates
//! between vertices, so shading is smooth across patches.

use bevy::asset::RenderAssetUsages;
use bevy::camera::visibility::RenderLayers;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use std::sync::Arc;

use crate::model::RgbField;
use crate::model::geometry::SurfaceGrid;
use crate::model::imaging::render::{self, Hit};
use crate::model::transport::visibility::Occluder;
use crate::sim::SimResults;
use crate::simulate::{self, Simulation, Simulator};

use super::ViewSettings;
use super::cameras::CameraMode;

/// Vertices per patch edge, minus one.
const SUBDIVISION: u32 = 2;

/// What the screens are coloured by.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Quantity {
    /// The radiosity the viewer perceives (0–255 as in `perceived.png`).
    #[default]
    Perceived,
    /// The target radiosity.
    Target,
    /// Photochromic reflectance.
    Reflectance,
    /// UV illuminance from the LEDs (normalised to its maximum).
    Uv,
    /// Projector input.
    ProjectorInput,
    /// Red where brighter than the target, green where darker.
    Difference,
    /// Pseudo-colour (viridis) of the perceived luminance.
    PseudoColour,
}

impl Quantity {
    /// Every quantity, in menu order.
    pub const ALL: [Quantity; 7] = [
        Quantity::Perceived,
        Quantity::Target,
        Quantity::Reflectance,
        Quantity::Uv,
        Quantity::ProjectorInput,
        Quantity::Difference,
        Quantity::PseudoColour,
    ];

    /// Menu label.
    pub fn label(self) -> &'static str {
        match self {
            Quantity::Perceived => "perceived radiosity",
            Quantity::Target => "target",
            Quantity::Reflectance => "reflectance",
            Quantity::Uv => "UV illuminance",
            Quantity::ProjectorInput => "projector input",
            Quantity::Difference => "difference to target",
            Quantity::PseudoColour => "pseudo-colour",
        }
    }
}

/// A mesh showing one surface; `slot` is the comparison column (`None`: the main view).
#[derive(Component, Clone, Copy, Debug)]
pub struct ScreenMesh {
    surface: usize,
    slot: Option<usize>,
    /// Shown in the projector window (coloured by the projector input).
    projector: bool,
}

/// An occluder drawn in the main view.
#[derive(Component)]
pub struct OccluderMesh;

#[derive(Default)]
pub struct BuiltFor {
    simulator: Option<Arc<Simulator>>,
    compare: bool,
    projector: bool,
}

pub fn rebuild_meshes(
    mut commands: Commands,
    results: Res<SimResults>,
    settings: Res<ViewSettings>,
    existing: Query<Entity, Or<(With<ScreenMesh>, With<OccluderMesh>)>>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    output: Option<Res<crate::hardware::projector_output::ProjectorOutput>>,
    mut built: Local<BuiltFor>,
) {
    let Some(simulator) = &results.simulator else {
        return;
    };
    let compare = settings.camera == CameraMode::Compare;
    let projector = output.is_some();
    if built
        .simulator
        .as_ref()
        .is_some_and(|s| Arc::ptr_eq(s, simulator))
        && built.compare == compare
        && built.projector == projector
    {
        return;
    }
    for entity in &existing {
        commands.entity(entity).despawn();
    }
    let material = materials.add(StandardMaterial {
        base_color: Color::WHITE,
        unlit: true,
        cull_mode: None,
        ..default()
    });
    let mut roles: Vec<(Option<usize>, bool)> = if compare {
        vec![(Some(0), false), (Some(1), false), (Some(2), false)]
    } else {
        vec![(None, false)]
    };
    if projector {
        roles.push((None, true));
    }
    let installation = &simulator.transport.installation;
    for (slot, for_projector) in roles {
        for (surface, grid) in installation.patches.surfaces.iter().enumerate() {
            let layer = if for_projector {
                crate::hardware::projector_output::PROJECTOR_LAYER
            } else {
                slot.map_or(0, |s| s + 1)
            };
            commands.spawn((
                Name::new(format!("mesh of {}", grid.name)),
                Mesh3d(meshes.add(surface_mesh(grid))),
                MeshMaterial3d(material.clone()),
                Transform::IDENTITY,
                RenderLayers::layer(layer),
                ScreenMesh {
                    surface,
                    slot,
                    projector: for_projector,
                },
            ));
        }
    }
    // Occluders (a visitor, furniture) as grey solids in the main view.
    let grey = materials.add(StandardMaterial {
        base_color: Color::srgb(0.35, 0.35, 0.38),
        unlit: true,
        ..default()
    });
    for occluder in &installation.occluders {
        commands.spawn((
            Name::new("occluder"),
            Mesh3d(meshes.add(occluder_mesh(occluder))),
            MeshMaterial3d(grey.clone()),
            Transform::IDENTITY,
            OccluderMesh,
        ));
    }
    built.simulator = Some(simulator.clone());
    built.compare = compare;
    built.projector = projector;
}

/// A grid mesh over one surface, [`SUBDIVISION`] vertices per patch edge, coloured black
/// until [`recolour_meshes`] fills it.
fn surface_mesh(grid: &SurfaceGrid) -> Mesh {
    let (nu, nv) = (grid.columns * SUBDIVISION, grid.rows * SUBDIVISION);
    let mut positions = Vec::with_capacity(((nu + 1) * (nv + 1)) as usize);
    let mut normals = Vec::with_capacity(positions.capacity());
    for j in 0..=nv {
        for i in 0..=nu {
            let p = grid
                .surface
                .point(f64::from(i) / f64::from(nu), f64::from(j) / f64::from(nv));
            positions.push(p.position.as_vec3().to_array());
            normals.push(p.normal.as_vec3().to_array());
        }
    }
    let mut indices = Vec::with_capacity((6 * nu * nv) as usize);
    for j in 0..nv {
        for i in 0..nu {
            let a = j * (nu + 1) + i;
            let (b, c, d) = (a + 1, a + nu + 2, a + nu + 1);
            indices.extend_from_slice(&[a, b, c, a, c, d]);
        }
    }
    let colours = vec![[0.0f32, 0.0, 0.0, 1.0]; positions.len()];
    Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
    .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
    .with_inserted_attribute(Mesh::ATTRIBUTE_COLOR, colours)
    .with_inserted_indices(Indices::U32(indices))
}

/// An occluder as a flat-shaded triangle mesh.
fn occluder_mesh(occluder: &Occluder) -> Mesh {
    let positions: Vec<[f32; 3]> = occluder
        .triangles()
        .iter()
        .flat_map(|t| t.iter().map(|p| p.as_vec3().to_array()))
        .collect();
    Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
    .with_computed_flat_normals()
}

/// The display fields (0–255) of a quantity: the main one and, for the difference, the
/// target to compare with.
fn fields(
    simulator: &Simulator,
    simulation: &Simulation,
    quantity: Quantity,
) -> (RgbField, Option<RgbField>) {
    let solution = &simulation.solution;
    let scale = 255.0 / simulator.white;
    match quantity {
        Quantity::Perceived | Quantity::PseudoColour => (solution.radiosity.scaled(scale), None),
        Quantity::Target => (simulation.target.scaled(scale), None),
        Quantity::Reflectance => (solution.reflectance.scaled(255.0), None),
        Quantity::Uv => {
            let peak = solution.uv.iter().cloned().fold(0.0, f64::max).max(1e-12);
            (
                RgbField::grey(&solution.uv).map(|_, _, l| 255.0 * l / peak),
                None,
            )
        }
        Quantity::ProjectorInput => (solution.projector_input.scaled(255.0), None),
        Quantity::Difference => (
            solution.radiosity.scaled(scale),
            Some(simulation.target.scaled(scale)),
        ),
    }
}

pub fn recolour_meshes(
    results: Res<SimResults>,
    settings: Res<ViewSettings>,
    screen_meshes: Query<(&ScreenMesh, &Mesh3d)>,
    added: Query<(), Added<ScreenMesh>>,
    mut meshes: ResMut<Assets<Mesh>>,
) {
    if !(results.is_changed() || settings.is_changed() || !added.is_empty()) {
        return;
    }
    let (Some(simulator), Some(simulation)) = (&results.simulator, &results.simulation) else {
        return;
    };
    let patches = &simulator.transport.installation.patches;
    let main = fields(simulator, simulation, settings.quantity);
    let projector_input = fields(simulator, simulation, Quantity::ProjectorInput);
    let compared: Vec<(RgbField, Option<RgbField>)> = results
        .comparison
        .iter()
        .map(|s| fields(simulator, s, settings.quantity))
        .collect();
    for (screen_mesh, handle) in &screen_meshes {
        let quantity = if screen_mesh.projector {
            Quantity::ProjectorInput
        } else {
            settings.quantity
        };
        let (field, reference) = match screen_mesh.slot {
            None if screen_mesh.projector => &projector_input,
            None => &main,
            Some(slot) => match compared.get(slot) {
                Some(f) => f,
                None => &main,
            },
        };
        let grid = &patches.surfaces[screen_mesh.surface];
        let (nu, nv) = (grid.columns * SUBDIVISION, grid.rows * SUBDIVISION);
        let mut colours = Vec::with_capacity(((nu + 1) * (nv + 1)) as usize);
        for j in 0..=nv {
            for i in 0..=nu {
                let hit = Hit {
                    surface: screen_mesh.surface as u32,
                    u: f64::from(i) / f64::from(nu),
                    v: f64::from(j) / f64::from(nv),
                };
                let value = render::sample(patches, field, &hit);
                let shown = match (quantity, reference) {
                    (Quantity::Difference, Some(target)) => simulate::difference_image(
                        &[value],
                        &[render::sample(patches, target, &hit)],
                    )[0],
                    (Quantity::PseudoColour, _) => simulate::pseudo_colour(&[value])[0],
                    _ => value,
                };
                let c = Color::srgb(
                    (shown[0] / 255.0).clamp(0.0, 1.0) as f32,
                    (shown[1] / 255.0).clamp(0.0, 1.0) as f32,
                    (shown[2] / 255.0).clamp(0.0, 1.0) as f32,
                )
                .to_linear();
                colours.push([c.red, c.green, c.blue, 1.0]);
            }
        }
        if let Some(mut mesh) = meshes.get_mut(&handle.0) {
            mesh.insert_attribute(Mesh::ATTRIBUTE_COLOR, colours);
        }
    }
}
