//! The paper's simulation study, rerun: the orderings and ratios issue #3 promises.

use interreflect::model::optimisation::{Method, MethodKind};
use interreflect::model::progress::Progress;
use interreflect::pipeline::SceneTransport;
use interreflect::reproduce;
use interreflect::scene;
use interreflect::simulate::Simulator;

#[test]
fn the_study_orders_the_methods_on_every_screen_and_image() {
    let dir = tempfile::tempdir().unwrap();
    let study = reproduce::run(dir.path(), false).unwrap();
    assert_eq!(
        study.runs.len(),
        reproduce::SCREENS.len() * reproduce::IMAGES.len() * 3
    );
    for chunk in study.runs.chunks(3) {
        let [direct, projection, proposed] = chunk else {
            unreachable!()
        };
        assert_eq!(
            (
                direct.method.as_str(),
                projection.method.as_str(),
                proposed.method.as_str()
            ),
            ("direct", "projection", "proposed")
        );
        let case = format!("{} / {}", direct.screen, direct.image);
        assert!(
            projection.mse < direct.mse,
            "{case}: projection {} vs direct {}",
            projection.mse,
            direct.mse
        );
        assert!(
            proposed.mse <= projection.mse,
            "{case}: proposed {} vs projection {}",
            proposed.mse,
            projection.mse
        );
        if projection.mse > 1.0 {
            assert!(
                proposed.mse < projection.mse,
                "{case}: proposed {} not below projection {}",
                proposed.mse,
                projection.mse
            );
        }
        // The history starts at uniform r_max, i.e. at projection only.
        assert!((proposed.mse_history[0] - projection.mse).abs() < 1e-9 * projection.mse.max(1.0));
    }
    let ratio = |screen: &str| {
        study
            .summary
            .iter()
            .find(|s| s.screen == screen)
            .unwrap()
            .ratio
    };
    assert!(
        ratio("corner") <= 0.6,
        "corner, 2:1 PhC: proposed / projection = {}",
        ratio("corner")
    );
    assert!(
        ratio("corner-30to1") < ratio("corner"),
        "30:1 {} vs 2:1 {}",
        ratio("corner-30to1"),
        ratio("corner")
    );
    for file in [
        "reproduce.json",
        "fig6_corner.png",
        "fig8_corner.png",
        "fig6_dome.png",
        "fig8_cylinder.png",
    ] {
        assert!(
            dir.path().join(file).metadata().unwrap().len() > 1000,
            "{file}"
        );
    }
    let table = reproduce::table(&study);
    assert!(
        table.contains("1272.6") && table.contains("corner-30to1"),
        "{table}"
    );
}

/// The paper's motivating case: a black left wall beside a white right wall. Projection
/// alone cannot take the white wall's light off the black one; lowering the black wall's
/// reflectance can.
#[test]
fn a_black_wall_beside_a_white_wall_needs_reflectance_modulation() {
    for (text, limit) in [
        (include_str!("../../scenes/corner.ron"), 0.5),
        (include_str!("../../scenes/corner-30to1.ron"), 0.2),
    ] {
        let installation = scene::parse(text, "corner")
            .unwrap()
            .build("corner")
            .unwrap();
        let stage = Simulator::new(SceneTransport::new(installation, &Progress::new()).unwrap());
        let patches = &stage.transport.installation.patches;
        let right = patches
            .surfaces
            .iter()
            .position(|s| s.name == "corner/right")
            .unwrap();
        let target = interreflect::model::RgbField::from_fn(patches.len(), |_, x| {
            if patches.surface_of[x] as usize == right {
                stage.white
            } else {
                0.0
            }
        });
        let run = |name| {
            stage
                .simulate_radiosity(
                    "black|white",
                    target.clone(),
                    &Method::defaults(name),
                    &Progress::new(),
                )
                .unwrap()
                .solution
                .mse
        };
        let (projection, proposed) = (run(MethodKind::Projection), run(MethodKind::Proposed));
        assert!(
            projection > 100.0,
            "inter-reflection must lift the black wall: {projection}"
        );
        assert!(
            proposed <= limit * projection,
            "proposed {proposed} vs projection {projection} (limit {limit})"
        );
    }
}
