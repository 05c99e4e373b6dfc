//! The compressed operator against the dense reference built from the same pair integrator.

use glam::DVec3;

use super::*;
use crate::field::RgbField;
use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};
use crate::transport::radiosity::{SolverOptions, forward};
use crate::transport::visibility::Occluder;
use crate::transport::{FormFactors, form_factor};

fn dome(columns: u32, rows: u32) -> PlacedScreen {
    PlacedScreen {
        name: "dome".into(),
        shape: ScreenShape::Dome {
            radius: 1.0,
            cap_angle: 80f64.to_radians(),
            columns,
            rows,
        },
        pose: Pose::IDENTITY,
    }
}

fn cave(per_metre: f64) -> PlacedScreen {
    PlacedScreen {
        name: "cave".into(),
        shape: ScreenShape::Cave {
            width: 3.0,
            height: 2.5,
            depth: 3.0,
            faces: CaveFaces {
                front: true,
                left: true,
                right: true,
                floor: true,
                ceiling: false,
            },
            patches_per_metre: per_metre,
        },
        pose: Pose::IDENTITY,
    }
}

fn both(
    screen: PlacedScreen,
    occluders: &[Occluder],
) -> (PatchTable, FormFactors, CompressedTransport) {
    all_of(&[screen], occluders)
}

/// The dense and compressed operators of `screens`, shading each other, with `occluders`.
fn all_of(
    screens: &[PlacedScreen],
    occluders: &[Occluder],
) -> (PatchTable, FormFactors, CompressedTransport) {
    let patches = PatchTable::build(screens);
    let occlusion = OcclusionScene::for_installation(occluders, &patches);
    let dense = form_factor::compute(&patches, occlusion.as_ref(), &Progress::new()).unwrap();
    let compressed = CompressedTransport::build(
        &patches,
        occlusion.as_ref(),
        DEFAULT_TOLERANCE,
        &Progress::new(),
    )
    .unwrap();
    (patches, dense, compressed)
}

/// `max |F v - F~ v| / max |F v|` over a few vectors, constant and varying.
fn product_error(dense: &FormFactors, compressed: &CompressedTransport) -> f64 {
    let n = dense.n();
    let mut worst: f64 = 0.0;
    for seed in 0..3u64 {
        let v = RgbField::from_fn(n, |c, x| {
            if seed == 0 {
                1.0
            } else {
                let h = (x as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15 ^ (seed << 8 | c as u64));
                (h >> 40) as f64 / (1u64 << 24) as f64
            }
        });
        let (a, b) = (dense.product(&v), compressed.product(&v));
        for c in 0..3 {
            let scale = a[c].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let error = a[c]
                .iter()
                .zip(&b[c])
                .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
            worst = worst.max(error / scale);
        }
    }
    worst
}

fn radiosity_error(
    patches: &PatchTable,
    dense: &FormFactors,
    compressed: &CompressedTransport,
) -> f64 {
    let n = patches.len();
    let reflectance = RgbField::filled(n, [0.8, 0.6, 0.4]);
    let emission = RgbField::from_fn(n, |c, x| {
        let p = patches.centres[x];
        if (p.x * 7.0 + p.y * 3.0 + c as f64).sin() > 0.0 {
            1.0
        } else {
            0.05
        }
    });
    let options = SolverOptions::default();
    let (a, _) = forward(dense, &reflectance, &emission, None, &options).unwrap();
    let (b, _) = forward(compressed, &reflectance, &emission, None, &options).unwrap();
    let largest = (0..3)
        .flat_map(|c| a[c].iter().copied())
        .fold(0.0f64, f64::max);
    (0..3)
        .flat_map(|c| a[c].iter().zip(&b[c]).map(|(p, q)| (p - q).abs()))
        .fold(0.0f64, f64::max)
        / largest
}

#[test]
fn the_corner_matches_the_dense_matrix_and_stores_less() {
    let (patches, dense, compressed) = both(PlacedScreen::paper_corner(64, 40), &[]);
    let stats = compressed.stats();
    assert!(stats.far_blocks > 0 && stats.near_blocks > 0, "{stats:?}");
    assert!(
        compressed.stored_bytes() < dense.stored_bytes() / 2,
        "{} of {}",
        compressed.stored_bytes(),
        dense.stored_bytes()
    );
    let error = product_error(&dense, &compressed);
    assert!(error < 1e-4, "product error {error}");
    let error = radiosity_error(&patches, &dense, &compressed);
    assert!(error < 1e-4, "radiosity error {error}");
}

#[test]
fn a_dome_matches_the_dense_matrix_and_keeps_reciprocity() {
    let (patches, dense, compressed) = both(dome(48, 24), &[]);
    let error = product_error(&dense, &compressed);
    assert!(error < 1e-4, "product error {error}");
    let error = radiosity_error(&patches, &dense, &compressed);
    assert!(error < 1e-4, "radiosity error {error}");
    // Reciprocity: the exchange is symmetric by construction, A_x F_xy = A_y F_yx.
    let f = compressed.to_dense();
    let n = patches.len();
    for x in (0..n).step_by(37) {
        for y in (0..n).step_by(29) {
            let (a, b) = (
                patches.areas[x] * f64::from(f[x * n + y]),
                patches.areas[y] * f64::from(f[y * n + x]),
            );
            assert!(
                (a - b).abs() <= 1e-6 * a.abs().max(b.abs()) + 1e-300,
                "({x}, {y})"
            );
        }
    }
}

#[test]
fn an_occluder_changes_the_compressed_operator_as_it_changes_the_dense_one() {
    let visitor = Occluder::Box {
        min: DVec3::new(-0.25, 0.0, -1.7),
        max: DVec3::new(0.25, 1.75, -1.4),
    };
    let (patches, dense, compressed) = both(cave(8.0), std::slice::from_ref(&visitor));
    let (_, open, _) = both(cave(8.0), &[]);
    let error = product_error(&dense, &compressed);
    assert!(error < 1e-4, "product error {error}");
    assert!(
        product_error(&open, &compressed) > 1e-3,
        "the visitor casts a shadow the operator keeps"
    );
    let error = radiosity_error(&patches, &dense, &compressed);
    assert!(error < 1e-4, "radiosity error {error}");
}

#[test]
fn a_screen_in_the_room_changes_the_compressed_operator_as_it_changes_the_dense_one() {
    // A free-standing panel in the CAVE, facing the audience: it shades the walls, floor
    // and front from one another where it stands between them.
    let panel = PlacedScreen::panel(
        "panel",
        (1.0, 1.2),
        8.0,
        Pose::from_position_ypr_deg(DVec3::new(0.2, 0.5, -0.5), DVec3::new(20.0, 0.0, 0.0)),
    );
    let (patches, dense, compressed) = all_of(&[cave(8.0), panel.clone()], &[]);
    let unshaded = form_factor::compute(&patches, None, &Progress::new()).unwrap();
    let error = product_error(&dense, &compressed);
    assert!(error < 1e-4, "product error {error}");
    assert!(
        product_error(&unshaded, &compressed) > 1e-3,
        "the panel casts a shadow the operator keeps"
    );
    let error = radiosity_error(&patches, &dense, &compressed);
    assert!(error < 1e-4, "radiosity error {error}");
}

/// A dome over a floor twice its width, in its rim's plane: the floor outside the dome
/// sees the shell's back only. The compressed operator keeps the dense one's exchange,
/// and skips the floor outside without computing its blocks.
#[test]
fn a_dome_hides_the_floor_outside_it_as_the_dense_operator_does() {
    let screens = crate::transport::visibility::screens::dome_over_a_wide_floor(48, 16, 12.0);
    let (patches, dense, compressed) = all_of(&screens, &[]);
    let error = product_error(&dense, &compressed);
    assert!(error < 1e-4, "product error {error}");
    // What the floor outside gets from the dome: nothing, where the unshaded factors
    // count what the shell's back would pass.
    let on_dome = patches.surfaces[0].patch_range();
    let outside: Vec<usize> = patches.surfaces[1]
        .patch_range()
        .filter(|&x| patches.centres[x].length() > 1.05)
        .collect();
    let from_dome = RgbField::from_fn(patches.len(), |_, y| f64::from(on_dome.contains(&y)));
    let unshaded = form_factor::compute(&patches, None, &Progress::new()).unwrap();
    let received = |f: &dyn LightTransport| {
        let into = f.product(&from_dome);
        outside.iter().map(|&x| into[0][x]).fold(0.0, f64::max)
    };
    assert!(received(&unshaded) > 1e-3, "{}", received(&unshaded));
    assert_eq!(received(&dense), 0.0);
    assert_eq!(received(&compressed), 0.0);
    // The shell's shadow is known before any exact block is computed: none is found
    // empty.
    assert_eq!(compressed.stats().empty_blocks, 0);
}

#[test]
fn the_closed_sphere_passes_the_furnace_test() {
    let patches = PatchTable::build(&[PlacedScreen {
        name: "furnace".into(),
        shape: ScreenShape::Sphere {
            radius: 2.0,
            columns: 48,
            rows: 24,
        },
        pose: Pose::IDENTITY,
    }]);
    let compressed =
        CompressedTransport::build(&patches, None, DEFAULT_TOLERANCE, &Progress::new()).unwrap();
    assert!(compressed.stats().far_blocks > 0);
    let n = patches.len();
    let (r, e) = (0.9, 1.0);
    let (b, _) = forward(
        &compressed,
        &RgbField::filled(n, [r; 3]),
        &RgbField::filled(n, [e; 3]),
        None,
        &SolverOptions::default(),
    )
    .unwrap();
    let expected = e / (1.0 - r);
    for x in 0..n {
        assert!(
            (b[0][x] - expected).abs() <= 1e-3 * expected,
            "B = {}",
            b[0][x]
        );
    }
}

#[test]
fn a_cancelled_build_stops() {
    let patches = PatchTable::build(&[PlacedScreen::paper_corner(16, 8)]);
    let progress = Progress::new();
    progress.cancel();
    assert!(CompressedTransport::build(&patches, None, DEFAULT_TOLERANCE, &progress).is_err());
}

#[test]
fn the_memory_estimate_covers_the_operator_at_any_tolerance_the_scenes_allow() {
    // The paper's corner and the CAVE, at the default and at the tightest tolerance a
    // scene may ask for (f32's precision), where the far field's ranks are highest.
    for screen in [PlacedScreen::paper_corner(84, 60), cave(6.0), cave(20.0)] {
        let patches = PatchTable::build(&[screen]);
        for tolerance in [DEFAULT_TOLERANCE, 1e-7] {
            let operator =
                CompressedTransport::build(&patches, None, tolerance, &Progress::new()).unwrap();
            let estimate = estimated_bytes(patches.len() as u64, false, tolerance);
            assert!(
                operator.stored_bytes() as u128 <= estimate,
                "{} patches at {tolerance}: {} bytes stored, {estimate} estimated",
                patches.len(),
                operator.stored_bytes()
            );
        }
    }
}
