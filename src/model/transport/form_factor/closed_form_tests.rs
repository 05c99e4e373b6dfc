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

#[test]
fn a_closed_cave_with_its_open_side_shut_is_an_enclosure() {
    // A CAVE is open toward the audience; a second, mirrored CAVE shuts it into a closed
    // box, whose rows must then sum to 1 (every ray leaving a face lands on a face).
    let cave = |name: &str, pose| PlacedScreen {
        name: name.into(),
        shape: ScreenShape::Cave {
            width: 2.0,
            height: 2.0,
            depth: 1.0,
            faces: CaveFaces::ALL,
            patches_per_metre: 6.0,
        },
        pose,
    };
    // Rotating by pi about X and lifting by the height puts the second CAVE at z in [0, 1].
    let mirrored = Pose {
        position: DVec3::new(0.0, 2.0, 0.0),
        rotation: glam::DQuat::from_rotation_x(PI),
    };
    let table = PatchTable::build(&[cave("a", Pose::IDENTITY), cave("b", mirrored)]);
    let ff = compute(&table, None, &Progress::new()).unwrap();
    for (x, sum) in ff.row_sums().iter().enumerate() {
        assert!(
            (sum - 1.0).abs() < 2e-3,
            "row {x} of the closed box sums to {sum}"
        );
    }
}
