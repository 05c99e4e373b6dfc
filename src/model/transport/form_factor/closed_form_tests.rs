//! Form factors against references that do not come from this code: closed-form
//! configuration factors, the sphere's uniform factor, reciprocity and enclosure.

use super::*;
use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};
use crate::transport::{LightTransport, Operator, OperatorChoice};

/// Perpendicular rectangles sharing an edge of length `l`: factor from the rectangle of
/// width `w` to the one of height `h` (Howell's catalogue, C-14).
fn perpendicular_common_edge(w: f64, h: f64, l: f64) -> f64 {
    let (w, h) = (w / l, h / l);
    let (w2, h2) = (w * w, h * h);
    let s = (w2 + h2).sqrt();
    let a = (1.0 + w2) * (1.0 + h2) / (1.0 + w2 + h2);
    let b = (w2 * (1.0 + w2 + h2) / ((1.0 + w2) * (w2 + h2))).powf(w2);
    let c = (h2 * (1.0 + h2 + w2) / ((1.0 + h2) * (h2 + w2))).powf(h2);
    (w * (1.0 / w).atan() + h * (1.0 / h).atan() - s * (1.0 / s).atan() + 0.25 * (a * b * c).ln())
        / (PI * w)
}

fn corner(width: f64, height: f64, per_wall: u32, rows: u32) -> PatchTable {
    PatchTable::build(&[PlacedScreen {
        name: "c".into(),
        shape: ScreenShape::Corner {
            wall_width: width,
            height,
            columns: 2 * per_wall,
            rows,
        },
        pose: Pose::from_position_ypr_deg(DVec3::new(0.3, -0.2, 1.0), DVec3::new(25.0, 0.0, 10.0)),
    }])
}

/// `sum_{x in from} A_x sum_{y in to} F_xy / sum_{x in from} A_x`, through the operator's
/// product (so that it holds for any storage).
fn aggregate(table: &PatchTable, ff: &dyn LightTransport, from: &[usize], to: &[usize]) -> f64 {
    let mut indicator = vec![0.0; table.len()];
    to.iter().for_each(|&y| indicator[y] = 1.0);
    let into_to = ff.product(&crate::field::RgbField::from_fn(table.len(), |_, y| {
        indicator[y]
    }));
    let exchange: f64 = from.iter().map(|&x| table.areas[x] * into_to[0][x]).sum();
    exchange / from.iter().map(|&x| table.areas[x]).sum::<f64>()
}

fn check_corner(width: f64, height: f64) {
    check_corner_with(width, height, 20, OperatorChoice::Dense);
}

fn check_corner_with(width: f64, height: f64, n: u32, choice: OperatorChoice) {
    let table = corner(width, height, n, n);
    let ff = Operator::build(&table, None, choice, &Progress::new()).unwrap();
    let left: Vec<usize> = table.surfaces[0].patch_range().collect();
    let right: Vec<usize> = table.surfaces[1].patch_range().collect();

    let exact = perpendicular_common_edge(width, width, height);
    let got = aggregate(&table, &ff, &left, &right);
    let error = (got - exact).abs() / exact;
    assert!(
        error < 1e-3,
        "{width} x {height} m walls: wall-to-wall {got} vs closed form {exact} ({:.3} %)",
        100.0 * error
    );

    // The left wall's column next to the edge is itself a rectangle sharing the edge.
    let column: Vec<usize> = left
        .iter()
        .copied()
        .filter(|&x| table.grid[x].0 == n - 1)
        .collect();
    let exact = perpendicular_common_edge(width / f64::from(n), width, height);
    let got = aggregate(&table, &ff, &column, &right);
    let error = (got - exact).abs() / exact;
    assert!(
        error < 5e-3,
        "{width} x {height} m walls: edge column {got} vs closed form {exact} ({:.3} %)",
        100.0 * error
    );
}

#[test]
fn closed_form_reference_is_the_published_value() {
    assert!((perpendicular_common_edge(1.0, 1.0, 1.0) - 0.2000438).abs() < 5e-8);
}

#[test]
fn perpendicular_unit_walls_match_the_closed_form() {
    check_corner(1.0, 1.0);
}

#[test]
fn perpendicular_one_by_two_walls_match_the_closed_form() {
    check_corner(1.0, 2.0);
    check_corner(2.0, 1.0);
}

#[test]
fn compressed_walls_match_the_closed_form_as_the_dense_matrix_does() {
    // 40 x 40 patches per wall: large enough that most of the exchange is low-rank.
    let choice = OperatorChoice::Compressed {
        tolerance: crate::transport::compressed::DEFAULT_TOLERANCE,
    };
    check_corner_with(1.0, 1.0, 40, choice);
    check_corner_with(1.0, 2.0, 40, choice);
}

#[test]
fn inside_a_sphere_every_factor_is_the_area_fraction() {
    let radius = 1.7;
    let table = PatchTable::build(&[PlacedScreen {
        name: "s".into(),
        shape: ScreenShape::Sphere {
            radius,
            columns: 24,
            rows: 12,
        },
        pose: Pose::from_position_ypr_deg(DVec3::new(0.5, 1.0, -2.0), DVec3::new(30.0, 40.0, 0.0)),
    }]);
    let ff = compute(&table, None, &Progress::new()).unwrap();
    let sphere_area = 4.0 * PI * radius * radius;
    for x in 0..table.len() {
        for y in 0..table.len() {
            let exact = table.areas[y] / sphere_area;
            let got = f64::from(ff.get(x, y));
            assert!(
                (got - exact).abs() <= 0.01 * exact,
                "F[{x}][{y}] = {got}, expected {exact}"
            );
        }
    }
    for (x, sum) in ff.row_sums().iter().enumerate() {
        assert!((sum - 1.0).abs() < 5e-3, "row {x} sums to {sum}");
    }
}

fn screens_for_invariants() -> Vec<Vec<PlacedScreen>> {
    let pose = Pose::IDENTITY;
    vec![
        vec![PlacedScreen::paper_corner(28, 20)],
        vec![PlacedScreen {
            name: "cylinder".into(),
            shape: ScreenShape::Cylinder {
                radius: 1.0,
                height: 0.8,
                angle: 0.75 * PI,
                columns: 24,
                rows: 12,
            },
            pose,
        }],
        vec![PlacedScreen {
            name: "dome".into(),
            shape: ScreenShape::Dome {
                radius: 1.0,
                cap_angle: 0.5 * PI,
                columns: 24,
                rows: 12,
            },
            pose,
        }],
        vec![PlacedScreen {
            name: "cave".into(),
            shape: ScreenShape::Cave {
                width: 3.0,
                height: 2.4,
                depth: 2.0,
                faces: CaveFaces::ALL,
                patches_per_metre: 4.0,
            },
            pose,
        }],
    ]
}

#[test]
fn reciprocity_enclosure_and_positivity_hold_on_every_shape() {
    let compressed = OperatorChoice::Compressed {
        tolerance: crate::transport::compressed::DEFAULT_TOLERANCE,
    };
    for screens in screens_for_invariants() {
        let table = PatchTable::build(&screens);
        // Dense entries are never negative; a low-rank block may dip below zero by its
        // tolerance.
        for (choice, negative) in [(OperatorChoice::Dense, 0.0), (compressed, 1e-4)] {
            let ff = Operator::build(&table, None, choice, &Progress::new()).unwrap();
            check_invariants(&screens[0].name, &table, &ff, negative);
        }
    }
}

fn check_invariants(name: &str, table: &PatchTable, ff: &Operator, negative: f64) {
    let n = table.len();
    let f = ff.to_dense();
    let mut largest = 0.0f64;
    for x in 0..n {
        for y in 0..n {
            largest = largest.max(table.areas[x] * f64::from(f[x * n + y]));
        }
    }
    for x in 0..n {
        for y in 0..n {
            let exchange = table.areas[x] * f64::from(f[x * n + y]);
            assert!(
                exchange >= -negative * largest,
                "{name} ({}): F[{x}][{y}] = {}",
                ff.info().kind,
                f[x * n + y]
            );
            let asymmetry = (exchange - table.areas[y] * f64::from(f[y * n + x])).abs();
            assert!(
                asymmetry <= 1e-3 * largest,
                "{name}: reciprocity off by {asymmetry} at ({x}, {y})"
            );
        }
    }
    for (x, sum) in ff.row_sums().iter().enumerate() {
        assert!(*sum <= 1.0 + 1e-4, "{name}: row {x} sums to {sum}");
    }
}

/// A closed 2 m box, x in [-1, 1], y in [0, 2], z in [-1, 1]: a CAVE and a second one
/// rotated by pi about X and lifted by the height, which shuts it.
fn closed_box(per_metre: f64) -> [PlacedScreen; 2] {
    let cave = |name: &str, pose| PlacedScreen {
        name: name.into(),
        shape: ScreenShape::Cave {
            width: 2.0,
            height: 2.0,
            depth: 1.0,
            faces: CaveFaces::ALL,
            patches_per_metre: per_metre,
        },
        pose,
    };
    let mirrored = Pose {
        position: DVec3::new(0.0, 2.0, 0.0),
        rotation: glam::DQuat::from_rotation_x(PI),
    };
    [cave("a", Pose::IDENTITY), cave("b", mirrored)]
}

#[test]
fn a_closed_cave_with_its_open_side_shut_is_an_enclosure() {
    // A CAVE is open toward the audience; a second, mirrored CAVE shuts it into a closed
    // box, whose rows must then sum to 1 (every ray leaving a face lands on a face).
    let table = PatchTable::build(&closed_box(6.0));
    assert!(OcclusionScene::for_installation(&[], &table).is_none());
    let ff = compute(&table, None, &Progress::new()).unwrap();
    for (x, sum) in ff.row_sums().iter().enumerate() {
        assert!(
            (sum - 1.0).abs() < 2e-3,
            "row {x} of the closed box sums to {sum}"
        );
    }
}

/// Coaxial parallel rectangles `a` x `b` at distance `c`: factor from one to the other
/// (Howell's catalogue, C-11).
fn parallel_coaxial(a: f64, b: f64, c: f64) -> f64 {
    let (x, y) = (a / c, b / c);
    let (x1, y1) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    2.0 / (PI * x * y)
        * (((1.0 + x * x) * (1.0 + y * y) / (1.0 + x * x + y * y))
            .sqrt()
            .ln()
            + x * y1 * (x / y1).atan()
            + y * x1 * (y / x1).atan()
            - x * x.atan()
            - y * y.atan())
}

#[test]
fn the_parallel_closed_form_is_the_published_value() {
    // Unit squares a unit apart: 0.1998 (Howell, C-11).
    assert!((parallel_coaxial(1.0, 1.0, 1.0) - 0.19982).abs() < 1e-5);
}

/// Two facing unit squares a metre apart, and a third screen halfway between them over
/// the half-space x > 0. A segment from `(x1, .., 0)` to `(x2, .., 1)` crosses the middle
/// plane at `(x1 + x2) / 2`, so the screen blocks it where `x1 + x2 > 0`: by the squares'
/// mirror symmetry, exactly half of their exchange. The grids differ (24 and 25 patches
/// across) so that no pair of centres aims at the screen's edge.
#[test]
fn a_screen_halfway_between_two_others_blocks_half_their_exchange() {
    let facing_back = |z: f64| Pose {
        position: DVec3::new(0.0, 0.0, z),
        rotation: glam::DQuat::from_rotation_y(PI),
    };
    let near = PlacedScreen::panel("near", (1.0, 1.0), 24.0, Pose::IDENTITY);
    // Its face at z = 0: one metre in front of the near square (z = -1), facing it.
    let far = PlacedScreen::panel("far", (1.0, 1.0), 25.0, facing_back(-1.0));
    let half_screen = |z: f64| {
        PlacedScreen::panel(
            "half",
            (2.0, 3.0),
            2.0,
            Pose::from_position_ypr_deg(DVec3::new(1.0, -1.0, z), DVec3::ZERO),
        )
    };
    let exact = parallel_coaxial(1.0, 1.0, 1.0);
    // Halfway (its face at z = -0.5), and then set aside behind the far square.
    for (z, expected, tolerance) in [(0.5, 0.5 * exact, 0.01), (3.0, exact, 1e-3)] {
        let table = PatchTable::build(&[near.clone(), far.clone(), half_screen(z)]);
        // Set aside, it is still shaded from the near square by the far one.
        let occlusion = OcclusionScene::for_installation(&[], &table);
        assert!(occlusion.is_some(), "screen at z = {z}");
        let ff = compute(&table, occlusion.as_ref(), &Progress::new()).unwrap();
        let from: Vec<usize> = table.surfaces[0].patch_range().collect();
        let to: Vec<usize> = table.surfaces[1].patch_range().collect();
        let got = aggregate(&table, &ff, &from, &to);
        let error = (got - expected).abs() / expected;
        assert!(
            error < tolerance,
            "screen at z = {z}: {got} against {expected} ({:.3} %)",
            100.0 * error
        );
    }
}

/// The rows of a closed box (two mirrored CAVEs, `per_metre` patches) with a partition in
/// the middle (two screens back to back, a centimetre apart, twice as fine): the largest
/// and mean `|sum - 1|` with the screens shading each other, and the largest sum without.
fn partitioned_box_rows(per_metre: f64) -> (f64, f64, f64) {
    let [a, b] = closed_box(per_metre);
    let partition = |name: &str, pose| PlacedScreen::panel(name, (1.2, 1.2), 2.0 * per_metre, pose);
    let table = PatchTable::build(&[
        a,
        b,
        partition(
            "partition-front",
            Pose::from_position_ypr_deg(DVec3::new(0.0, 0.4, 1.005), DVec3::ZERO),
        ),
        partition(
            "partition-back",
            Pose {
                position: DVec3::new(0.0, 0.4, -1.005),
                rotation: glam::DQuat::from_rotation_y(PI),
            },
        ),
    ]);
    let occlusion = OcclusionScene::for_installation(&[], &table);
    assert!(occlusion.as_ref().is_some_and(|o| o.has_screen_shading()));
    let shaded = compute(&table, occlusion.as_ref(), &Progress::new()).unwrap();
    let open = compute(&table, None, &Progress::new()).unwrap();
    let (worst, sum) = shaded
        .row_sums()
        .iter()
        .map(|s| (s - 1.0).abs())
        .fold((0.0f64, 0.0), |(w, t), e| (w.max(e), t + e));
    let overcounted = open.row_sums().iter().fold(0.0f64, |m, s| m.max(*s));
    (worst, sum / table.len() as f64, overcounted)
}

/// A closed box with a partition in it is still an enclosure, whose rows sum to 1, only
/// when the partition takes the light it stands in the way of: without it, the box's
/// faces count the light to the partition and to the faces behind it both. The rest is
/// the visibility of each pair taken at the patch centres (a patch half in the
/// partition's shadow is in it or out of it whole), which halves with the patch size.
#[test]
fn a_partition_in_a_closed_box_keeps_it_an_enclosure() {
    let (worst, mean, overcounted) = partitioned_box_rows(6.0);
    assert!(
        worst < 0.025 && mean < 0.006,
        "rows of the partitioned box: worst |sum - 1| {worst}, mean {mean}"
    );
    assert!(
        overcounted > 1.1,
        "without the shading a row sums to {overcounted}"
    );
    let (finer_worst, finer_mean, _) = partitioned_box_rows(12.0);
    assert!(
        finer_mean < 0.6 * mean && finer_worst < worst,
        "patches half the size: worst {finer_worst} (was {worst}), mean {finer_mean} (was {mean})"
    );
}

/// A room of separate screens (a CAVE's faces, each its own screen) shades nothing: every
/// face has the others on one side of its plane. Its patches are the one CAVE's. Tiles of
/// one cylinder have each other inside it.
#[test]
fn separate_walls_of_a_room_shade_nothing() {
    let face = |faces: CaveFaces| PlacedScreen {
        name: "face".into(),
        shape: ScreenShape::Cave {
            width: 3.0,
            height: 2.5,
            depth: 2.0,
            faces,
            patches_per_metre: 4.0,
        },
        pose: Pose::IDENTITY,
    };
    let none = CaveFaces {
        front: false,
        left: false,
        right: false,
        floor: false,
        ceiling: false,
    };
    let walls: Vec<PlacedScreen> = [
        CaveFaces {
            front: true,
            ..none
        },
        CaveFaces { left: true, ..none },
        CaveFaces {
            right: true,
            ..none
        },
        CaveFaces {
            floor: true,
            ..none
        },
        CaveFaces {
            ceiling: true,
            ..none
        },
    ]
    .into_iter()
    .map(face)
    .collect();
    let table = PatchTable::build(&walls);
    assert!(OcclusionScene::for_installation(&[], &table).is_none());
    let one = PatchTable::build(&[face(CaveFaces::ALL)]);
    assert_eq!(table.centres, one.centres);

    // Nor does a cylinder of six separate tiles, or those tiles with a floor inside them
    // (a floor reaching outside the cylinder would see some tiles through others).
    let tile = |k: u32| PlacedScreen {
        name: format!("tile-{k}"),
        shape: ScreenShape::Cylinder {
            radius: 2.0,
            height: 2.0,
            angle: 40f64.to_radians(),
            columns: 8,
            rows: 10,
        },
        pose: Pose::from_position_ypr_deg(DVec3::ZERO, DVec3::new(40.0 * f64::from(k), 0.0, 0.0)),
    };
    let mut tiles: Vec<PlacedScreen> = (0..6).map(tile).collect();
    let table = PatchTable::build(&tiles);
    assert!(OcclusionScene::for_installation(&[], &table).is_none());
    tiles.push(PlacedScreen {
        name: "floor".into(),
        shape: ScreenShape::Cave {
            width: 2.8,
            height: 1.0,
            depth: 2.8,
            faces: CaveFaces {
                floor: true,
                ..none
            },
            patches_per_metre: 3.0,
        },
        pose: Pose::from_position_ypr_deg(DVec3::new(0.0, 0.0, 1.4), DVec3::ZERO),
    });
    let table = PatchTable::build(&tiles);
    assert!(OcclusionScene::for_installation(&[], &table).is_none());
}

/// A closed sphere's shell hides a panel outside it from the inside: the panel's light
/// reaches the shell's back only (which faces away), and the shell's far side is behind
/// its near side. So the sphere stays an enclosure, its rows summing to 1, and the panel
/// exchanges nothing with it; without the shell's own shadow the far side's rows count the
/// panel too.
#[test]
fn a_closed_sphere_hides_what_stands_outside_it() {
    let sphere = PlacedScreen {
        name: "sphere".into(),
        shape: ScreenShape::Sphere {
            radius: 1.0,
            columns: 24,
            rows: 12,
        },
        pose: Pose::IDENTITY,
    };
    // Its face at z = 1.5, facing the sphere (-Z), 1.2 m square.
    let outside = PlacedScreen::panel(
        "outside",
        (1.2, 1.2),
        8.0,
        Pose {
            position: DVec3::new(0.0, -0.6, 0.5),
            rotation: glam::DQuat::from_rotation_y(PI),
        },
    );
    let table = PatchTable::build(&[sphere, outside]);
    let occlusion = OcclusionScene::for_installation(&[], &table);
    assert!(occlusion.as_ref().is_some_and(|o| o.has_screen_shading()));
    let shaded = compute(&table, occlusion.as_ref(), &Progress::new()).unwrap();
    let open = compute(&table, None, &Progress::new()).unwrap();
    let on_sphere: Vec<usize> = table.surfaces[0].patch_range().collect();
    let on_panel: Vec<usize> = table.surfaces[1].patch_range().collect();
    let through_the_shell = aggregate(&table, &open, &on_panel, &on_sphere);
    assert!(
        through_the_shell > 0.2,
        "unshaded, the panel sends {through_the_shell} to the sphere"
    );
    let leaked = aggregate(&table, &shaded, &on_panel, &on_sphere);
    assert_eq!(leaked, 0.0, "the panel sends {leaked} into the sphere");
    let rows = shaded.row_sums();
    let open_rows = open.row_sums();
    let worst = on_sphere
        .iter()
        .map(|&x| (rows[x] - 1.0).abs())
        .fold(0.0, f64::max);
    let open_worst = on_sphere.iter().map(|&x| open_rows[x]).fold(0.0, f64::max);
    assert!(worst < 1e-5, "a row of the sphere is {worst} from 1");
    assert!(
        open_worst > 1.02,
        "unshaded, a row of the sphere sums to {open_worst}"
    );
}

/// A panel above a hemispherical dome's opening, facing into it, sees the dome's inside
/// through the opening: the ball's upper half, which its rays cross, is no part of the
/// screen and shades nothing. What it sends into the dome is what it sends through the
/// opening disk, whose factor from a coaxial element at height `h` is `R^2 / (R^2 + h^2)`
/// (Howell, B-13).
#[test]
fn a_dome_shades_nothing_seen_through_its_opening() {
    let (radius, height) = (1.0, 1.5);
    let dome = PlacedScreen {
        name: "dome".into(),
        shape: ScreenShape::Dome {
            radius,
            cap_angle: PI / 2.0,
            columns: 48,
            rows: 16,
        },
        pose: Pose::IDENTITY,
    };
    let side = 0.04;
    let above = PlacedScreen::panel(
        "above",
        (side, side),
        100.0,
        Pose {
            position: DVec3::new(0.0, -side / 2.0, height - 1.0),
            rotation: glam::DQuat::from_rotation_y(PI),
        },
    );
    let table = PatchTable::build(&[dome, above]);
    let occlusion = OcclusionScene::for_installation(&[], &table);
    assert!(occlusion.as_ref().is_some_and(|o| o.has_screen_shading()));
    let shaded = compute(&table, occlusion.as_ref(), &Progress::new()).unwrap();
    let open = compute(&table, None, &Progress::new()).unwrap();
    let on_dome: Vec<usize> = table.surfaces[0].patch_range().collect();
    let on_panel: Vec<usize> = table.surfaces[1].patch_range().collect();
    let got = aggregate(&table, &shaded, &on_panel, &on_dome);
    assert_eq!(got, aggregate(&table, &open, &on_panel, &on_dome));
    let exact = radius * radius / (radius * radius + height * height);
    let error = (got - exact).abs() / exact;
    assert!(
        error < 1e-3,
        "{got} against {exact} ({:.3} %)",
        100.0 * error
    );
}

/// A panel mounted a little in front of a wall, and larger than it, hides the wall wholly
/// from a screen facing both: every segment from the wall to that screen crosses the
/// panel's plane inside the panel. Nothing leaks between the panel's patches, and a gap
/// far smaller than the wall's patches still puts the panel in the way.
#[test]
fn a_panel_mounted_in_front_of_a_wall_hides_it_wholly() {
    // (gap, wall's patches per metre): fine, then coarser than the gap by far.
    for (gap, wall_per_metre) in [(0.02, 10.0), (0.005, 1.0)] {
        // Faces at z = 0 and z = gap, facing +Z; the facing screen's at z = 1.5.
        let wall = PlacedScreen::panel(
            "wall",
            (2.0, 2.0),
            wall_per_metre,
            Pose::from_position_ypr_deg(DVec3::new(0.0, 0.0, 1.0), DVec3::ZERO),
        );
        let mounted = PlacedScreen::panel(
            "mounted",
            (2.4, 2.4),
            13.0,
            Pose::from_position_ypr_deg(DVec3::new(0.0, -0.2, 1.0 + gap), DVec3::ZERO),
        );
        let facing = PlacedScreen::panel(
            "facing",
            (2.0, 2.0),
            6.0,
            Pose {
                position: DVec3::new(0.0, 0.0, 0.5),
                rotation: glam::DQuat::from_rotation_y(PI),
            },
        );
        let table = PatchTable::build(&[wall, mounted, facing]);
        let occlusion = OcclusionScene::for_installation(&[], &table);
        assert!(occlusion.as_ref().is_some_and(|o| o.has_screen_shading()));
        let shaded = compute(&table, occlusion.as_ref(), &Progress::new()).unwrap();
        let open = compute(&table, None, &Progress::new()).unwrap();
        let on_wall: Vec<usize> = table.surfaces[0].patch_range().collect();
        let on_facing: Vec<usize> = table.surfaces[2].patch_range().collect();
        let unshaded = aggregate(&table, &open, &on_wall, &on_facing);
        assert!(unshaded > 0.1, "gap {gap}: unshaded exchange {unshaded}");
        let leaked = aggregate(&table, &shaded, &on_wall, &on_facing);
        assert_eq!(leaked, 0.0, "gap {gap}: the wall still sends {leaked}");
    }
}
