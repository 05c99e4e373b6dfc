//! Every refusal of a bad scene names the file, the place and what is wrong.

use interreflect::scene::{self, SceneError};

use crate::{corner_text, scene_file};

/// Loads and builds `text` from a file called `broken.ron`; returns the error message.
fn refusal(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = scene_file(&dir, "broken.ron", text);
    let error = scene::load(&path)
        .and_then(|s| s.build(&path.display().to_string()).map(|_| ()))
        .expect_err("the scene must be refused");
    let message = error.to_string();
    assert!(
        message.contains("broken.ron"),
        "the message names the file: {message}"
    );
    message
}

#[test]
fn the_shipped_scenes_are_accepted() {
    for name in [
        "corner",
        "corner-dense-leds",
        "cylinder",
        "dome",
        "cave",
        "cave-dense-leds",
    ] {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenes/{name}.ron"));
        let installation = scene::load(&path).unwrap().build(name).unwrap();
        assert!(installation.patches.len() > 1000, "{name}");
        assert!(installation.led_count() > 0, "{name}");
    }
    let corner = scene::default_scene().build("default").unwrap();
    assert_eq!(corner.patches.len(), 84 * 60);
    assert_eq!(
        corner.led_count(),
        120,
        "the paper's prototype: 60 LEDs per wall"
    );
}

#[test]
fn malformed_ron_names_line_and_column() {
    let text = corner_text().replace("wall_width: 0.07,", "wall_width: 0.07,,");
    let line = text.lines().position(|l| l.contains("0.07,,")).unwrap() + 1;
    let message = refusal(&text);
    assert!(
        message.contains(&format!(":{line}:")),
        "line {line} in: {message}"
    );
}

#[test]
fn unknown_fields_are_named() {
    let message = refusal(&corner_text().replace("rows: 60", "rows: 60, colums: 3"));
    assert!(message.contains("colums"), "{message}");
    let line = corner_text()
        .lines()
        .position(|l| l.contains("rows: 60"))
        .unwrap()
        + 1;
    assert!(message.contains(&format!(":{line}:")), "{message}");
    // In the variants that hold fields too: a misspelt one would fall back to its default.
    for (typo, field) in [
        ("blend: Optimal(misregistration: 40.0)", "misregistration"),
        (
            "solver: Solver(operator: Compressed(tolerence: 0.01))",
            "tolerence",
        ),
    ] {
        let message =
            refusal(&corner_text().replace("    leds: [", &format!("    {typo},\n    leds: [")));
        assert!(message.contains(&format!("`{field}`")), "{message}");
    }
}

#[test]
fn non_positive_sizes_are_refused() {
    let message = refusal(&corner_text().replace("wall_width: 0.07", "wall_width: -0.07"));
    assert!(message.contains("screens[0].shape.wall_width"), "{message}");
    assert!(message.contains("-0.07"), "{message}");
    let message = refusal(&corner_text().replace("height: 0.1, columns", "height: 0.0, columns"));
    assert!(message.contains("screens[0].shape.height"), "{message}");
    let message = refusal(&corner_text().replace("rows: 60", "rows: 0"));
    assert!(message.contains("screens[0].shape.rows"), "{message}");
}

#[test]
fn a_cave_without_a_positive_patch_density_is_refused() {
    let cave =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cave.ron")).unwrap();
    assert!(cave.contains("patches_per_metre: 34.0"));
    for bad in ["0.0", "-2.0", "inf"] {
        let message = refusal(&cave.replace(
            "patches_per_metre: 34.0",
            &format!("patches_per_metre: {bad}"),
        ));
        assert!(
            message.contains("screens[0].shape.patches_per_metre")
                && message.contains("must be positive"),
            "{bad}: {message}"
        );
    }
    // So large that a side's patch count would not fit: named as such, not as a count
    // that saturated.
    let message = refusal(&cave.replace("patches_per_metre: 34.0", "patches_per_metre: 1e300"));
    assert!(
        message.contains("screens[0].shape.patches_per_metre")
            && message.contains("1e300 patches per metre cut the"),
        "{message}"
    );
}

/// A curved patch of half a turn or more has no quad to see (`check` accepted a whole
/// cylinder in one column that `simulate` then found invisible).
#[test]
fn curved_patches_of_half_a_turn_are_refused() {
    let cylinder = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cylinder.ron"),
    )
    .unwrap();
    let around = |angle: &str, columns: u32| {
        cylinder.replace(
            "angle_deg: 120.0, columns: 84",
            &format!("angle_deg: {angle}, columns: {columns}"),
        )
    };
    let message = refusal(&around("360.0", 1));
    assert!(
        message.contains("screens[0].shape.columns")
            && message.contains("1 patch(es) across 360 degrees span 360 degrees each")
            && message.contains("at least 3"),
        "{message}"
    );
    assert!(refusal(&around("360.0", 2)).contains("at least 3"));
    let dir = tempfile::tempdir().unwrap();
    for (angle, columns) in [("360.0", 3), ("120.0", 1)] {
        let path = scene_file(&dir, "ok.ron", &around(angle, columns));
        let built = scene::load(&path).unwrap().build("ok");
        assert!(built.is_ok(), "{angle} in {columns}: {:?}", built.err());
    }
}

#[test]
fn reflectance_outside_the_unit_interval_is_refused() {
    let message =
        refusal(&corner_text().replace("r_max: (0.8, 0.8, 0.8)", "r_max: (0.8, 1.2, 0.8)"));
    assert!(message.contains("material.r_max[1]"), "{message}");
    assert!(
        message.contains("(0, 1)") && message.contains("1.2"),
        "{message}"
    );
    let message =
        refusal(&corner_text().replace("r_min: (0.4, 0.4, 0.4)", "r_min: (0.0, 0.4, 0.4)"));
    assert!(message.contains("material.r_min[0]"), "{message}");
}

#[test]
fn a_blend_without_a_usable_misregistration_is_refused() {
    let with_blend = |blend: &str| {
        corner_text().replace(
            "    viewer: Viewer(",
            &format!("    blend: {blend},\n    viewer: Viewer("),
        )
    };
    for bad in ["0.0", "-1.0", "1e9"] {
        let message = refusal(&with_blend(&format!("Optimal(misregistration_px: {bad})")));
        assert!(message.contains("blend.misregistration_px"), "{message}");
        assert!(message.contains("(0, 100]"), "{message}");
    }
    let message = refusal(&with_blend("Optimum"));
    assert!(message.contains("Optimum"), "{message}");
    let dir = tempfile::tempdir().unwrap();
    let path = scene_file(&dir, "good.ron", &with_blend("Optimal()"));
    let installation = scene::load(&path).unwrap().build("good").unwrap();
    assert_eq!(
        installation.blend,
        interreflect::model::devices::BlendMode::Optimal {
            misregistration_px: 1.0
        }
    );
}

#[test]
fn a_matrix_too_large_for_memory_says_how_much_it_needs() {
    let dense = |text: String| {
        text.replace(
            "    viewer: Viewer(",
            "    solver: Solver(operator: Dense),\n    viewer: Viewer(",
        )
    };
    // 2 million patches, dense: a 16 TB matrix, too big for any machine.
    let message = refusal(&dense(
        corner_text().replace("columns: 84, rows: 60", "columns: 2000, rows: 1000"),
    ));
    assert!(message.contains("2000000 patches"), "{message}");
    assert!(message.contains("dense form-factor matrix"), "{message}");
    assert!(message.contains("14901.2 GiB"), "{message}");
    // 100 million patches by default: even compressed, more than the machine has.
    let message =
        refusal(&corner_text().replace("columns: 84, rows: 60", "columns: 10000, rows: 10000"));
    assert!(message.contains("100000000 patches"), "{message}");
    assert!(
        message.contains("compressed form-factor operator"),
        "{message}"
    );
    // And against a given budget, deterministically.
    let scene = scene::parse(&dense(corner_text()), "budget.ron").unwrap();
    let error = scene.build_with_memory("budget.ron", 50 << 20).unwrap_err();
    assert!(matches!(error, SceneError::Invalid { .. }));
    assert!(error.to_string().contains("97 MiB"), "{error}");
}

#[test]
fn a_projector_image_too_large_for_memory_is_refused_by_its_resolution() {
    // 64 million pixels: their footprints, shares and the delivery's terms need about
    // 22 GiB (a run aborted at 15.5 GB when the estimate counted only their hits, 3.6 GiB).
    let text = corner_text().replace("resolution: (1024, 768)", "resolution: (8000, 8000)");
    let scene = scene::parse(&text, "large.ron").unwrap();
    let error = scene.build_with_memory("large.ron", 16 << 30).unwrap_err();
    let message = error.to_string();
    assert!(message.contains("projectors[0].resolution"), "{message}");
    assert!(message.contains("8000 x 8000 pixels"), "{message}");
    // The paper's 1024 x 768 fits in a quarter of that.
    let scene = scene::parse(&corner_text(), "corner.ron").unwrap();
    assert!(scene.build_with_memory("corner.ron", 4 << 30).is_ok());
}

#[test]
fn names_one_file_system_would_take_for_the_same_file_are_refused() {
    // A second projector beside `front`, called `second`.
    let two = |second: &str| {
        corner_text().replacen(
            "            intensity: Constant,\n        ),\n    ],",
            &format!(
                "            intensity: Constant,\n        ),\n        Projector(name: \"{second}\", position: (0.0, 0.05, 0.45), look_at: (0.0, 0.05, 0.0), fov_y_deg: 16.0, resolution: (1024, 768)),\n    ],"
            ),
            1,
        )
    };
    for (second, problem) in [
        ("FRONT", "differs from `front` only in upper and lower case"),
        ("front", "is used twice"),
        ("front ", "end with a space or '.'"),
        ("front.", "end with a space or '.'"),
        (" front", "begin with a space"),
        // A no-break space, which would read as the space that is allowed.
        ("front\u{a0}", "not '\\u{a0}'"),
    ] {
        let text = two(second);
        assert!(text.contains(&format!("name: \"{second}\"")), "{text}");
        let message = refusal(&text);
        assert!(
            message.contains("projectors[1].name") && message.contains(problem),
            "{second:?}: {message}"
        );
    }
}

#[test]
fn a_projector_that_sees_no_patch_is_refused() {
    let message = refusal(&corner_text().replace(
        "look_at: (0.0, 0.05, 0.0),\n            fov_y_deg",
        "look_at: (0.0, 0.05, 1.0),\n            fov_y_deg",
    ));
    assert!(message.contains("projectors[0]"), "{message}");
    assert!(message.contains("sees no patch"), "{message}");
}

/// The screens are opaque: a projector behind one wall of the corner, aimed through it at
/// the other wall's front, lights nothing (its pixels' rays stop at the first wall), and a
/// viewer behind the corner is told that it sees the screens' backs.
#[test]
fn screens_hide_what_lies_behind_them_from_projectors_and_viewers() {
    let behind_left_wall = corner_text().replace(
        "position: (0.0, 0.05, 0.45),\n            look_at: (0.0, 0.05, 0.0),\n            fov_y_deg: 16.0",
        "position: (-0.04, 0.05, 0.01),\n            look_at: (0.025, 0.05, 0.025),\n            fov_y_deg: 60.0",
    );
    assert_ne!(behind_left_wall, corner_text());
    let message = refusal(&behind_left_wall);
    assert!(
        message.contains("projectors[0]") && message.contains("sees no patch"),
        "{message}"
    );

    // The dome closed into a sphere, its audience outside it.
    let dome = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dome.ron"),
    )
    .unwrap();
    let closed = dome.replace("cap_angle_deg: 90.0", "cap_angle_deg: 180.0");
    assert_ne!(closed, dome);
    let installation = scene::parse(&closed, "closed")
        .unwrap()
        .build("closed")
        .unwrap();
    assert!(
        installation
            .warnings
            .iter()
            .any(|w| w.contains("viewer: 100 % of what it sees of the screens is their back")),
        "{:?}",
        installation.warnings
    );
    // A second corner hung in front of the first takes part of its light.
    let shadowing = with_second_corner("(0.0, 0.0, 0.2)", "(0.0, 0.0, 0.0)");
    let installation = scene::parse(&shadowing, "shadow")
        .unwrap()
        .build("shadow")
        .unwrap();
    assert!(
        installation
            .warnings
            .iter()
            .any(|w| w.contains("projectors[0]")
                && w.contains("lie behind another part of the screens")),
        "{:?}",
        installation.warnings
    );
    let original = installation.patches.surfaces[0].patch_range();
    let lit = original.filter(|&x| installation.gains[0][x] > 0.0).count();
    assert!(lit < 84 * 60 / 2, "{lit} of the first corner's patches lit");
    // It stands between the first corner's walls in the form factors too.
    assert!(
        installation
            .occlusion
            .as_ref()
            .is_some_and(|o| o.has_screen_shading())
    );
    // `check` counts the shadow's edges in the compressed operator's memory as an
    // occluder's (off to the side, shading nothing) are counted.
    let compressed = shadowing.replacen(
        "    viewer: Viewer(",
        "    solver: Solver(operator: Compressed(tolerance: 0.001)),\n    viewer: Viewer(",
        1,
    );
    let end = compressed.rfind(')').unwrap();
    let with_occluder = format!(
        "{}    occluders: [Mesh(vertices: [(5.0, 0.0, 0.0), (5.1, 0.0, 0.0), (5.0, 0.1, 0.0)], triangles: [(0, 1, 2)])],\n)",
        &compressed[..end]
    );
    let estimate = |text: &str| {
        scene::parse(text, "shadow")
            .unwrap()
            .estimated_memory("shadow", None)
            .unwrap()
    };
    assert_eq!(estimate(&compressed), estimate(&with_occluder));
    // A scene far too large for any machine is not laid out to find its shadows, and
    // says so.
    let enormous = compressed.replace("columns: 84, rows: 60", "columns: 84000, rows: 60000");
    assert_ne!(enormous, compressed);
    assert!(
        estimate(&enormous).contains("not counting the shadows"),
        "{}",
        estimate(&enormous)
    );
    // Nothing hides anything in the corner as shipped.
    let corner = scene::parse(&corner_text(), "corner")
        .unwrap()
        .build("corner")
        .unwrap();
    assert!(corner.warnings.is_empty(), "{:?}", corner.warnings);
    assert!(corner.occlusion.is_none());
}

#[test]
fn leds_must_be_behind_a_screen() {
    let message =
        refusal(&corner_text().replace("surface: \"corner/left\"", "surface: \"corner/middle\""));
    assert!(
        message.contains("leds[0].surface") && message.contains("corner/middle"),
        "{message}"
    );
    assert!(message.contains("corner/left, corner/right"), "{message}");
    let message = refusal(&corner_text().replacen(
        "layout: Honeycomb(pitch: 0.0115, columns: 6, rows: 10)",
        "layout: Explicit(positions: [(0.01, 0.02), (0.2, 0.05)])",
        1,
    ));
    assert!(message.contains("leds[0].layout.positions[1]"), "{message}");
    assert!(message.contains("not behind"), "{message}");
    let message =
        refusal(&corner_text().replacen("columns: 6, rows: 10", "columns: 9, rows: 10", 1));
    assert!(
        message.contains("leds[0].layout") && message.contains("fall outside"),
        "{message}"
    );
}

#[test]
fn an_unreadable_file_says_so() {
    let error = scene::load(std::path::Path::new("/nonexistent/scene.ron")).unwrap_err();
    let message = error.to_string();
    assert!(
        message.contains("/nonexistent/scene.ron") && message.contains("cannot read"),
        "{message}"
    );
}

#[test]
fn saving_and_loading_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("saved.ron");
    let original = scene::default_scene();
    scene::save(&original, &path).unwrap();
    assert_eq!(scene::load(&path).unwrap(), original);
}

#[test]
fn patches_too_small_to_compute_form_factors_between_are_refused() {
    let dome = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dome.ron"),
    )
    .unwrap();
    let message = refusal(&dome.replace("cap_angle_deg: 90.0", "cap_angle_deg: 1e-9"));
    assert!(
        message.contains("screens[0].shape") && message.contains("too small"),
        "{message}"
    );
    // A corner of 14 micrometre walls near the origin: the coordinates keep their digits,
    // but single-precision rays no longer meet it.
    let message = refusal(&corner_text().replace(
        "Corner(wall_width: 0.07, height: 0.1,",
        "Corner(wall_width: 0.000014, height: 0.00002,",
    ));
    assert!(
        message.contains("screens[0].shape") && message.contains("too small for the rays"),
        "{message}"
    );
}

/// The corner with a second corner screen, `copy`, at `position` turned by `rotation_deg`.
fn with_second_corner(position: &str, rotation_deg: &str) -> String {
    let text = corner_text();
    let end_of_screens = "        ),\n    ],\n    projectors";
    assert!(text.contains(end_of_screens));
    text.replace(
        end_of_screens,
        &format!(
            "        ),\n        Screen(\n            name: \"copy\",\n            position: {position},\n            rotation_deg: {rotation_deg},\n            shape: Corner(wall_width: 0.07, height: 0.1, columns: 84, rows: 60),\n        ),\n    ],\n    projectors"
        ),
    )
}

#[test]
fn a_screen_lying_on_or_passing_through_another_is_refused_with_both_named() {
    let message = refusal(&with_second_corner("(0.0, 0.0, 0.0)", "(0.0, 0.0, 0.0)"));
    assert!(
        message.contains("screens[1]") && message.contains("lies on screens[0] `corner`"),
        "{message}"
    );
    // Shifted sideways by 2 cm, each wall of the copy cuts through a wall of the original.
    let message = refusal(&with_second_corner("(0.02, 0.0, 0.0)", "(0.0, 0.0, 0.0)"));
    assert!(
        message.contains("screens[1]")
            && message.contains("and screens[0] `corner` pass through each other"),
        "{message}"
    );
    // A metre behind, it touches nothing: accepted (with the warnings below).
    let dir = tempfile::tempdir().unwrap();
    let path = scene_file(
        &dir,
        "behind.ron",
        &with_second_corner("(0.0, 0.0, -1.0)", "(180.0, 0.0, 0.0)"),
    );
    scene::load(&path).unwrap().build("behind").unwrap();
}

#[test]
fn a_lens_or_a_solver_tolerance_no_run_can_use_is_refused_by_its_field() {
    // A lens that reaches 90 degrees off its axis by itself: the lens is named, not the
    // shift it does not have.
    let message = refusal(&corner_text().replace("fov_y_deg: 16.0", "fov_y_deg: 179.0"));
    assert!(
        message.contains("projectors[0].fov_y_deg") && message.contains("aspect ratio"),
        "{message}"
    );
    // Tighter than double precision reaches: refused, not found out after the work.
    let message = refusal(&corner_text().replace(
        "    leds: [",
        "    solver: Solver(tolerance: 1e-300),\n    leds: [",
    ));
    assert!(
        message.contains("solver.tolerance") && message.contains("at least 1e-12"),
        "{message}"
    );
}

#[test]
fn an_unlit_or_back_facing_surface_and_leds_that_reach_no_patch_are_warned_about() {
    let build = |text: &str| {
        let dir = tempfile::tempdir().unwrap();
        let path = scene_file(&dir, "odd.ron", text);
        scene::load(&path).unwrap().build("odd").unwrap()
    };
    assert!(
        build(&corner_text()).warnings.is_empty(),
        "the paper's corner is as meant"
    );
    // A metre behind the corner, turned away from the projector and the viewer.
    let warnings = build(&with_second_corner("(0.0, 0.0, -1.0)", "(180.0, 0.0, 0.0)")).warnings;
    for surface in ["copy/left", "copy/right"] {
        assert!(
            warnings
                .iter()
                .any(|w| w.contains(&format!("surface `{surface}` is lit by no projector"))),
            "{warnings:?}"
        );
        assert!(
            warnings
                .iter()
                .any(|w| w.contains(&format!("surface `{surface}` faces away from the viewer"))),
            "{warnings:?}"
        );
    }
    assert!(
        !warnings.iter().any(|w| w.contains("`corner/")),
        "{warnings:?}"
    );
    // A forward solve stopped at a tenth of its residual.
    let loose = corner_text().replace(
        "    leds: [",
        "    solver: Solver(tolerance: 0.1),\n    leds: [",
    );
    let warnings = build(&loose).warnings;
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("solver.tolerance: 0.1 is loose")),
        "{warnings:?}"
    );
    // A spread of a hundredth of a patch: an LED reaches a centre only by landing on it.
    let warnings = build(&corner_text().replace("sigma: 0.006", "sigma: 0.00001")).warnings;
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("leds[0]:") && w.contains("reach no patch centre")),
        "{warnings:?}"
    );
    // Point sources so narrow (cos^1000000) that even the patch in front gets nothing.
    let warnings =
        build(&corner_text().replace("Gaussian(sigma: 0.006)", "PointSource(exponent: 1000000.0)"))
            .warnings;
    assert!(
        warnings.iter().any(
            |w| w.starts_with("leds[0]:") && w.contains("of its 60 LEDs reach no patch centre")
        ),
        "{warnings:?}"
    );
    // LEDs a kilometre behind the wall with 6 mm spots: the Gaussian ignores the depth.
    let warnings = build(&corner_text().replacen("depth: 0.01", "depth: 1000.0", 1)).warnings;
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("leds[0].depth: 1000 m") && w.contains("166667 times")),
        "{warnings:?}"
    );
    // A projector of 128 x 96 pixels: about one pixel a patch, where the patch solution
    // needs each patch's light set on its own (the delivered MSE is three times the
    // reported one on `camera`); 512 x 384 puts about 20 on each, which is enough.
    let coarse = |resolution: &str| {
        build(&corner_text().replace("resolution: (1024, 768)", resolution)).warnings
    };
    let warnings = coarse("resolution: (128, 96)");
    assert!(
        warnings.iter().any(
            |w| w.starts_with("projectors[0]: `front` puts fewer than 4")
                && w.contains("on 5040 of the 5040 patches it lights (100 % of their area")
        ),
        "{warnings:?}"
    );
    assert!(coarse("resolution: (512, 384)").is_empty());
    // Patches of 17.5 mm under 6 mm spots: the reflectance varies across each patch.
    let warnings =
        build(&corner_text().replace("columns: 84, rows: 60", "columns: 8, rows: 6")).warnings;
    assert!(
        warnings.iter().any(
            |w| w.starts_with("leds[1]: 60 of its 60 LEDs light spots narrower than the patch")
        ),
        "{warnings:?}"
    );
    // The same LEDs in two arrays behind one wall.
    let text = corner_text();
    let right = text
        .find("        LedArray(\n            surface: \"corner/right\"")
        .unwrap();
    let left_again = text[..right].to_string()
        + &text[text
            .find("        LedArray(\n            surface: \"corner/left\"")
            .unwrap()..right]
        + &text[right..];
    let warnings = build(&left_again).warnings;
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("leds[0]'s LED 0 and leds[1]'s LED 0 stand at the same place")),
        "{warnings:?}"
    );
    // Two LEDs where one is.
    let twice = corner_text().replacen(
        "layout: Honeycomb(pitch: 0.0115, columns: 6, rows: 10)",
        "layout: Explicit(positions: [(0.01, 0.02), (0.03, 0.04), (0.01, 0.02)])",
        1,
    );
    let warnings = build(&twice).warnings;
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("leds[0]: LEDs 0 and 2 stand at the same place")),
        "{warnings:?}"
    );
    // A box standing in the fold: the patches inside it are named, per wall; a box in
    // front of the walls cuts nothing.
    let with_box = |corners: &str| {
        let text = corner_text();
        let end = text.rfind(')').unwrap();
        build(&format!(
            "{}    occluders: [Box({corners})],\n)",
            &text[..end]
        ))
        .warnings
    };
    let warnings = with_box("min: (-0.02, 0.04, -0.02), max: (0.02, 0.06, 0.02)");
    for surface in ["corner/left", "corner/right"] {
        assert!(
            warnings.iter().any(|w| w.starts_with("occluders[0], a box")
                && w.contains(&format!("cuts through surface `{surface}`"))),
            "{warnings:?}"
        );
    }
    let warnings = with_box("min: (-0.005, 0.045, 0.2), max: (0.005, 0.055, 0.21)");
    assert!(
        !warnings.iter().any(|w| w.contains("cuts through")),
        "{warnings:?}"
    );
    // A response steeper than linear near black: 8-bit steps too coarse there.
    let warnings = build(&corner_text().replace("gamma: 2.2", "gamma: 0.1")).warnings;
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("projectors[0].gamma: 0.1 is below 1") && w.contains("58 %")),
        "{warnings:?}"
    );
}

#[test]
fn a_mesh_occluder_that_hides_nothing_is_refused() {
    let text = corner_text();
    let end = text.rfind(')').unwrap();
    for (mesh, problem) in [
        ("Mesh(vertices: [], triangles: [])", "is empty"),
        (
            "Mesh(vertices: [(0.0, 0.0, 0.1), (0.01, 0.0, 0.1), (0.02, 0.0, 0.1)], triangles: [(0, 1, 2)])",
            "its one triangle has no area",
        ),
    ] {
        let message = refusal(&format!("{}    occluders: [{mesh}],\n)", &text[..end]));
        assert!(
            message.contains("occluders[0].triangles") && message.contains(problem),
            "{message}"
        );
    }
}
