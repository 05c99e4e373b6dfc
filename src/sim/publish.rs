//! Writing a finished solution into the entities: the [`PhcPatch`] children of each screen
//! and the [`UvLed`] children of each array.

use bevy::prelude::*;

use super::{PhcPatch, Screen, SimResults, SimStatus, SolutionReady, UvLed, UvLedArray};

/// Makes `parent`'s children of type `C` hold `values`, in order: updated in place when
/// their number is right, respawned otherwise.
fn sync_children<C: Component<Mutability = bevy::ecs::component::Mutable> + Copy>(
    commands: &mut Commands,
    parent: Entity,
    children: Option<&Children>,
    existing: &mut Query<&mut C>,
    values: Vec<C>,
) {
    let current: Vec<Entity> = children
        .map(|c| c.iter().filter(|e| existing.contains(*e)).collect())
        .unwrap_or_default();
    if current.len() == values.len() {
        for (child, value) in current.iter().zip(values) {
            if let Ok(mut component) = existing.get_mut(*child) {
                *component = value;
            }
        }
    } else {
        for child in current {
            commands.entity(child).despawn();
        }
        commands.entity(parent).with_children(|p| {
            for value in values {
                p.spawn(value);
            }
        });
    }
}

pub(super) fn publish_solution(
    mut commands: Commands,
    results: Res<SimResults>,
    mut status: ResMut<SimStatus>,
    mut ready: MessageWriter<SolutionReady>,
    screens: Query<(Entity, &Screen, Option<&Children>)>,
    arrays: Query<(Entity, &UvLedArray, Option<&Children>)>,
    mut patches: Query<&mut PhcPatch>,
    mut leds: Query<&mut UvLed>,
) {
    if !results.is_changed() {
        return;
    }
    let (Some(simulator), Some(simulation)) = (&results.simulator, &results.simulation) else {
        return;
    };
    let table = &simulator.transport.installation.patches;
    let solution = &simulation.solution;
    let scale = 255.0 / simulator.white;
    let weights = simulator.transport.blend.weights();
    // The projector that gives a patch most of its light: its input is the one shown.
    let main_projector = |x: usize| {
        (0..weights.len())
            .max_by(|&a, &b| weights[a][x].total_cmp(&weights[b][x]))
            .unwrap_or(0)
    };
    let patch_value = |x: usize| PhcPatch {
        index: x,
        reflectance: std::array::from_fn(|c| solution.reflectance[c][x] as f32),
        uv: solution.uv[x] as f32,
        radiosity: std::array::from_fn(|c| (solution.radiosity[c][x] * scale) as f32),
        target: std::array::from_fn(|c| (simulation.target[c][x] * scale) as f32),
        input: std::array::from_fn(|c| solution.projector_inputs[main_projector(x)][c][x] as f32),
    };
    for (entity, screen, children) in &screens {
        let values: Vec<PhcPatch> = table
            .surfaces
            .iter()
            .filter(|s| s.screen == screen.order)
            .flat_map(|s| s.patch_range())
            .map(patch_value)
            .collect();
        sync_children(&mut commands, entity, children, &mut patches, values);
    }
    let installation = &simulator.transport.installation;
    let mut first = 0;
    for (order, model) in installation.led_arrays.iter().enumerate() {
        let values: Vec<UvLed> = model
            .leds
            .iter()
            .enumerate()
            .map(|(k, led)| UvLed {
                index: first + k,
                position: led.position.as_vec3().to_array(),
                value: solution.led_values[first + k] as f32,
            })
            .collect();
        first += model.leds.len();
        if let Some((entity, _, children)) = arrays.iter().find(|(_, a, _)| a.order == order) {
            sync_children(&mut commands, entity, children, &mut leds, values);
        }
    }
    status.solutions += 1;
    ready.write(SolutionReady {
        serial: status.solutions,
    });
}
