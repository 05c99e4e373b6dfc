//! The ECS simulation headless: what re-runs after which change, results in the
//! components, and agreement with the direct (non-ECS) path.

use bevy::prelude::*;
use std::time::Duration;

use interreflect::model::optimisation::{Method, MethodKind};
use interreflect::model::progress::Progress;
use interreflect::pipeline::SceneTransport;
use interreflect::scene;
use interreflect::sim::{PhcPatch, Projector, Screen, SimStatus, UvLed, headless};
use interreflect::simulate::{self, Simulator};

use crate::small_corner_text;

fn camera() -> simulate::TargetImage {
    simulate::load_target(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/targets/camera.png"),
    )
    .unwrap()
}

fn runs(app: &App) -> (u64, u64) {
    let status = app.world().resource::<SimStatus>();
    (status.form_factor_runs, status.solve_runs)
}

#[test]
fn changes_rerun_exactly_what_they_invalidate() {
    let file = scene::parse(&small_corner_text(), "small").unwrap();
    let mut app = headless::app();
    headless::load(
        &mut app,
        file,
        "small",
        camera(),
        Method::defaults(MethodKind::Proposed),
    );
    let (stage, first) = headless::run_until_solved(&mut app, Duration::from_secs(120)).unwrap();
    assert_eq!(runs(&app), (1, 1));

    // Results land in the components: one PhcPatch per patch, one UvLed per LED.
    let world = app.world_mut();
    let mut patches: Vec<PhcPatch> = world.query::<&PhcPatch>().iter(world).copied().collect();
    patches.sort_by_key(|p| p.index);
    assert_eq!(patches.len(), 96);
    for p in &patches {
        let expected = first.solution.radiosity[1][p.index] * 255.0 / stage.white;
        assert!((f64::from(p.radiosity[1]) - expected).abs() < 1e-3 * expected.max(1.0));
    }
    let world = app.world_mut();
    let leds = world.query::<&UvLed>().iter(world).count();
    assert_eq!(leds, 120);

    // A projector's black level: the optimisation runs again, the form factors do not.
    let world = app.world_mut();
    let mut projector = world.query::<&mut Projector>().single_mut(world).unwrap();
    projector.def.black_level = 0.02;
    let (_, second) = headless::run_until_solved(&mut app, Duration::from_secs(120)).unwrap();
    assert_eq!(runs(&app), (1, 2));
    assert_ne!(first.solution.mse, second.solution.mse);

    // Moving a screen: both.
    let world = app.world_mut();
    let mut screen = world.query::<&mut Screen>().single_mut(world).unwrap();
    screen.def.rotation_deg[0] += 10.0;
    headless::run_until_solved(&mut app, Duration::from_secs(120)).unwrap();
    assert_eq!(runs(&app), (2, 3));
}

#[test]
fn the_headless_app_and_the_direct_path_give_the_same_numbers() {
    let text = small_corner_text();
    let file = scene::parse(&text, "small").unwrap();
    let method = Method::defaults(MethodKind::Proposed);
    let (stage, via_ecs) = headless::simulate(file.clone(), "small", camera(), method).unwrap();
    let direct_stage = Simulator::new(
        SceneTransport::new(file.build("small").unwrap(), &Progress::new()).unwrap(),
    );
    let direct = direct_stage
        .simulate(&camera(), &method, &Progress::new())
        .unwrap();
    assert_eq!(stage.white, direct_stage.white);
    assert_eq!(via_ecs.solution.mse_history, direct.solution.mse_history);
    assert_eq!(via_ecs.solution.led_values, direct.solution.led_values);
    assert_eq!(via_ecs.ssim, direct.ssim);
    for c in 0..3 {
        assert_eq!(via_ecs.solution.radiosity[c], direct.solution.radiosity[c]);
    }
}

#[test]
fn a_changed_scene_file_is_picked_up_without_restarting() {
    use interreflect::sim::SceneFileWatch;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("live.ron");
    std::fs::write(&path, small_corner_text()).unwrap();
    let mut app = headless::app();
    app.insert_resource(SceneFileWatch::new(path.clone()));
    let file = scene::load(&path).unwrap();
    headless::load(
        &mut app,
        file,
        "live",
        camera(),
        Method::defaults(MethodKind::Projection),
    );
    headless::run_until_solved(&mut app, Duration::from_secs(60)).unwrap();

    // Edit the file on disk: a wider sheet.
    std::thread::sleep(Duration::from_millis(20));
    std::fs::write(
        &path,
        small_corner_text().replace("wall_width: 0.07", "wall_width: 0.08"),
    )
    .unwrap();
    headless::run_until_solved(&mut app, Duration::from_secs(60)).unwrap();
    let status = app.world().resource::<SimStatus>();
    let scene = status.scene.as_ref().unwrap();
    assert!(
        matches!(scene.screens[0].shape, scene::ShapeDef::Corner { wall_width, .. } if wall_width == 0.08)
    );
    assert_eq!(status.form_factor_runs, 2, "new geometry, new form factors");

    // A broken edit is reported and the last good scene stays.
    std::fs::write(&path, "Scene(name: ").unwrap();
    let start = std::time::Instant::now();
    while app.world().resource::<SimStatus>().error.is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the broken file was not noticed"
        );
        app.update();
        std::thread::sleep(Duration::from_millis(10));
    }
    let status = app.world().resource::<SimStatus>();
    assert!(
        status.error.as_ref().unwrap().contains("live.ron"),
        "{:?}",
        status.error
    );
    assert!(status.scene.is_some());
}

#[test]
fn the_design_panel_jobs_study_a_field_and_move_the_leds() {
    use interreflect::scene::LedLayoutDef;
    use interreflect::sim::design::{DesignJobs, DesignPlugin, RequestedStudy, StudyRequest};
    use interreflect::sim::{SimResults, Target, UvLedArray};
    let file = scene::parse(&small_corner_text(), "small").unwrap();
    let mut app = headless::app();
    app.add_plugins(DesignPlugin);
    let method = Method::defaults(MethodKind::Proposed);
    headless::load(&mut app, file.clone(), "small", camera(), method);
    headless::run_until_solved(&mut app, Duration::from_secs(120)).unwrap();

    // A bad path is refused naming it; a good one runs every point in the background.
    let scene = app.world().resource::<SimStatus>().scene.clone().unwrap();
    let world = app.world_mut();
    let target = world
        .query::<&Target>()
        .single(world)
        .unwrap()
        .image
        .clone();
    let request = |path: &str| StudyRequest {
        path: path.into(),
        from: 0.3,
        to: 0.5,
        steps: 3,
        method: MethodKind::Proposed,
    };
    let mut jobs = app.world_mut().resource_mut::<DesignJobs>();
    let error = jobs
        .start_study(&scene, target.clone(), request("material.r_mn"))
        .unwrap_err();
    assert!(error.contains("r_mn"), "{error}");
    // Values the scene cannot tell apart are one point, not three.
    let mut narrow = request("material.r_min");
    narrow.to = narrow.from;
    let error = jobs
        .start_study(&scene, target.clone(), narrow)
        .unwrap_err();
    assert!(
        error.contains(
            "point 1 (material.r_min = 0.3) builds the same scene as material.r_min = 0.3"
        ),
        "{error}"
    );
    // `view --design-study` asks for the study on the command line; it starts once the
    // scene is solved.
    let asked = StudyRequest::parse("material.r_min = 0.3..0.5:3", MethodKind::Proposed).unwrap();
    assert_eq!(asked, request("material.r_min"));
    app.insert_resource(RequestedStudy(Some(asked)));
    app.update();
    assert!(app.world().resource::<RequestedStudy>().0.is_none());
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while !app
        .world()
        .resource::<DesignJobs>()
        .study
        .as_ref()
        .unwrap()
        .done
    {
        assert!(
            std::time::Instant::now() < deadline,
            "the study did not finish"
        );
        app.update();
        std::thread::sleep(Duration::from_millis(20));
    }
    let study = app.world().resource::<DesignJobs>().study.as_ref().unwrap();
    assert!(study.error.is_none(), "{:?}", study.error);
    // Each point's MSE is what a plain simulation of its scene gives.
    for point in &study.points {
        let mut expected = file.clone();
        expected.material.r_min = [point.value; 3];
        let (_, simulation) = headless::simulate(expected, "small", camera(), method).unwrap();
        let mse = point.mse.unwrap();
        assert!(
            (mse - simulation.solution.mse).abs() < 1e-9 * mse.max(1.0),
            "{mse} vs {}",
            simulation.solution.mse
        );
    }

    // The placement moves the LED entities to every layout it keeps.
    let results = app.world().resource::<SimResults>();
    let (simulator, target) = (
        results.simulator.clone().unwrap(),
        results.simulation.as_ref().unwrap().target.clone(),
    );
    app.world_mut()
        .resource_mut::<DesignJobs>()
        .start_placement(simulator, target, method, 4);
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while !app
        .world()
        .resource::<DesignJobs>()
        .placement
        .as_ref()
        .unwrap()
        .done
    {
        assert!(
            std::time::Instant::now() < deadline,
            "the placement did not finish"
        );
        app.update();
        std::thread::sleep(Duration::from_millis(20));
    }
    let placement = app
        .world()
        .resource::<DesignJobs>()
        .placement
        .as_ref()
        .unwrap();
    assert!(placement.error.is_none(), "{:?}", placement.error);
    let (from, to) = placement.result.unwrap();
    assert!(to <= from);
    let kept = placement.rounds.iter().filter(|r| r.1).count();
    let world = app.world_mut();
    let explicit = world
        .query::<&UvLedArray>()
        .iter(world)
        .filter(|a| matches!(a.def.layout, LedLayoutDef::Explicit { .. }))
        .count();
    assert_eq!(explicit, if kept > 0 { 2 } else { 0 }, "{kept} rounds kept");
}
