//! The screens as blockers of the light between patches: one screen standing between two
//! others, or between two parts of one, casts a shadow on the light they exchange.
//!
//! Two patches of one screen never shade each other's light: each shape is the inside of
//! a convex region (a plane, a corner's two walls, a box's faces, a cylinder's or ball's
//! inside), and a segment between two points of its boundary stays inside it. For a pair
//! of patches on surfaces `s` and `t`, the surfaces that may stand between them are those
//! of other screens; when `s` and `t` lie on different screens, those screens' other
//! surfaces; and a curved `s` itself, when `t` lies outside its ball or cylinder (the
//! segment leaves through `s`'s own shell). Which of them can reach between the two is
//! decided once per pair of surfaces: not a plane with both on one side of it, nor a ball
//! or cylinder with both inside it, nor a surface outside the shaft between them. The
//! segments between patch centres are then tested against those surfaces only, exactly
//! (the smooth surface, in double precision): no ray slips through the seam between two
//! triangles, and none grazes a floor under two walls.

use glam::DVec3;
use std::ops::Range;

use super::{Aabb, Shaft};
use crate::geometry::{PatchTable, Surface};

/// Patches per leaf of a surface's hull tree.
const HULL_LEAF: usize = 16;

/// Pairs of surfaces a cluster test looks at one by one; a pair of clusters spanning more
/// is taken to be shaded (it is split, and its parts are tested).
const PAIRS_TESTED: usize = 64;

/// A surface's patches as nested convex hulls, for the shaft test: every node's box, and
/// at the leaves points whose convex hull holds its patches (a flat patch's corners; a
/// curved patch's box, widened by a bound on how far it bulges past its corners).
#[derive(Debug)]
struct HullTree {
    nodes: Vec<HullNode>,
    points: Vec<DVec3>,
}

#[derive(Debug)]
struct HullNode {
    bounds: Aabb,
    points: Range<usize>,
    children: Option<[usize; 2]>,
}

impl HullTree {
    fn build(patches: &PatchTable, range: Range<usize>) -> Self {
        let mut tree = Self {
            nodes: Vec::new(),
            points: Vec::with_capacity(4 * range.len()),
        };
        let mut part: Vec<usize> = range.collect();
        tree.split(patches, &mut part);
        tree
    }

    fn split(&mut self, patches: &PatchTable, part: &mut [usize]) -> usize {
        let index = self.nodes.len();
        self.nodes.push(HullNode {
            bounds: Aabb::of(std::iter::empty()),
            points: 0..0,
            children: None,
        });
        if part.len() <= HULL_LEAF {
            let start = self.points.len();
            let corners = part.iter().flat_map(|&x| patches.corners(x));
            match curvature_radius(&patches.surface(part[0]).surface) {
                None => self.points.extend(corners),
                Some(radius) => {
                    // A patch of a ball or cylinder of radius R, of radius r about its
                    // centre, lies within r^2 / R of its corners' box (twice its sagitta).
                    let bulge = part
                        .iter()
                        .map(|&x| patches.radius(x).powi(2) / radius)
                        .fold(0.0, f64::max);
                    let corners = Aabb::of(corners);
                    let widened = Aabb {
                        min: corners.min - DVec3::splat(bulge * (1.0 + 1e-6)),
                        max: corners.max + DVec3::splat(bulge * (1.0 + 1e-6)),
                    };
                    self.points.extend(widened.corners());
                }
            }
            let points = start..self.points.len();
            self.nodes[index].bounds = Aabb::of(self.points[points.clone()].iter().copied());
            self.nodes[index].points = points;
            return index;
        }
        let centres = Aabb::of(part.iter().map(|&x| patches.centres[x]));
        let axis = (centres.max - centres.min).max_position();
        let middle = part.len() / 2;
        part.select_nth_unstable_by(middle, |&a, &b| {
            patches.centres[a][axis].total_cmp(&patches.centres[b][axis])
        });
        let (low, high) = part.split_at_mut(middle);
        let a = self.split(patches, low);
        let b = self.split(patches, high);
        let (ba, bb) = (self.nodes[a].bounds, self.nodes[b].bounds);
        self.nodes[index].bounds = Aabb {
            min: ba.min.min(bb.min),
            max: ba.max.max(bb.max),
        };
        self.nodes[index].children = Some([a, b]);
        index
    }

    /// Whether some of the surface may lie inside `shaft` (`false` guarantees none does).
    fn meets(&self, shaft: &Shaft) -> bool {
        let mut stack = vec![0];
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i];
            if shaft.excludes(&node.bounds.corners()) {
                continue;
            }
            match node.children {
                Some([a, b]) => stack.extend([a, b]),
                None if !shaft.excludes(&self.points[node.points.clone()]) => return true,
                None => {}
            }
        }
        false
    }
}

/// The radius of a curved surface's ball or cylinder; `None` for a flat one.
fn curvature_radius(surface: &Surface) -> Option<f64> {
    match *surface {
        Surface::Rectangle { .. } => None,
        Surface::Cylinder { radius, .. } | Surface::Sphere { radius, .. } => Some(radius),
    }
}

/// Whether `p` lies inside (or within `tolerance` of) the ball or the infinite cylinder
/// a curved surface is part of; `false` for a flat one.
fn inside_solid(surface: &Surface, p: DVec3, tolerance: f64) -> bool {
    match *surface {
        Surface::Rectangle { .. } => false,
        Surface::Cylinder {
            base, axis, radius, ..
        } => {
            let d = p - base;
            (d - axis * d.dot(axis)).length() <= radius + tolerance
        }
        Surface::Sphere { centre, radius, .. } => p.distance(centre) <= radius + tolerance,
    }
}

/// Whether the segment from `from` arrives at the point `on` of a curved surface from
/// outside its ball or cylinder; `false` for a flat one.
fn reached_from_outside(surface: &Surface, on: DVec3, from: DVec3) -> bool {
    match *surface {
        Surface::Rectangle { .. } => false,
        Surface::Cylinder { base, axis, .. } => {
            let flat = |v: DVec3| v - axis * v.dot(axis);
            flat(on - base).dot(flat(from - on)) > 0.0
        }
        Surface::Sphere { centre, .. } => (on - centre).dot(from - on) > 0.0,
    }
}

/// The ends of a segment left out of the crossing test, as fractions of its length: a
/// segment starts and ends on a patch, which must not block it.
const TRIM: f64 = 1e-4;

/// Whether the segment from `a` to `b` (less its trimmed ends) crosses `surface`: the
/// plane, ball or cylinder, solved in closed form, at a point inside the surface's
/// parameter square.
fn crosses(surface: &Surface, a: DVec3, b: DVec3) -> bool {
    let d = b - a;
    let on_surface = |t: f64| {
        if !(t > TRIM && t < 1.0 - TRIM) {
            return false;
        }
        let (u, v) = surface.nearest_coordinates(a + d * t, 0.5);
        (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v)
    };
    // Roots of `A t^2 + B t + C` in the stable form.
    let quadratic = |qa: f64, qb: f64, qc: f64| {
        let discriminant = qb * qb - 4.0 * qa * qc;
        if qa <= 0.0 || discriminant < 0.0 {
            return false;
        }
        let q = -0.5 * (qb + qb.signum() * discriminant.sqrt());
        let roots = [q / qa, if q != 0.0 { qc / q } else { q / qa }];
        roots.into_iter().any(on_surface)
    };
    match *surface {
        Surface::Rectangle {
            origin,
            edge_u,
            edge_v,
        } => {
            let normal = edge_u.cross(edge_v);
            let across = normal.dot(d);
            across != 0.0 && on_surface(normal.dot(origin - a) / across)
        }
        Surface::Cylinder {
            base, axis, radius, ..
        } => {
            let flat = |v: DVec3| v - axis * v.dot(axis);
            let (ap, dp) = (flat(a - base), flat(d));
            quadratic(dp.dot(dp), 2.0 * dp.dot(ap), ap.dot(ap) - radius * radius)
        }
        Surface::Sphere { centre, radius, .. } => {
            let ac = a - centre;
            quadratic(d.dot(d), 2.0 * d.dot(ac), ac.dot(ac) - radius * radius)
        }
    }
}

/// Where every surface's patch centres lie against every other surface:
/// `beside[s * count + u]`. A surface within a hundredth of its smallest patch, and at
/// most a millimetre, of another's plane lies on it (tiles of one wall placed to the
/// millimetre shade one another in slivers of that width at most); one on a ball or
/// cylinder is inside it.
fn beside(patches: &PatchTable, ranges: &[Range<usize>]) -> Vec<Beside> {
    let count = ranges.len();
    let scale = 1e-9 * Aabb::of(patches.centres.iter().copied()).diameter();
    let tolerances: Vec<f64> = ranges
        .iter()
        .map(|r| {
            let smallest = r
                .clone()
                .map(|x| patches.radius(x))
                .fold(f64::INFINITY, f64::min);
            scale + (1e-2 * smallest).min(1e-3)
        })
        .collect();
    (0..count * count)
        .map(|k| {
            let (s, u) = (k / count, k % count);
            let centres = &patches.centres[ranges[s].clone()];
            let tolerance = tolerances[s];
            match patches.surfaces[u].surface {
                Surface::Rectangle {
                    origin,
                    edge_u,
                    edge_v,
                } => {
                    let normal = edge_u.cross(edge_v).normalize();
                    let height = |c: &DVec3| normal.dot(*c - origin);
                    Beside {
                        front: centres.iter().all(|c| height(c) >= -tolerance),
                        behind: centres.iter().all(|c| height(c) <= tolerance),
                    }
                }
                ref curved => Beside {
                    front: centres.iter().all(|&c| inside_solid(curved, c, tolerance)),
                    behind: false,
                },
            }
        })
        .collect()
}

/// The screens that may shade the light between patches, with the surfaces that may
/// stand between each pair of surfaces.
pub struct ScreenShading {
    /// Every surface's geometry.
    surfaces: Vec<Surface>,
    /// `s * surfaces + t` (`s <= t`) of the pairs some surface may stand between,
    /// ascending, and where their surfaces lie in `standing`.
    pairs: Vec<(u64, Range<u32>)>,
    /// The surfaces that may stand between each pair, ascending within a pair.
    standing: Vec<u32>,
    /// The hull tree of every surface that stands between two others.
    hulls: Vec<Option<HullTree>>,
}

impl std::fmt::Debug for ScreenShading {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScreenShading")
            .field("surfaces", &self.surfaces.len())
            .field("pairs", &self.pairs.len())
            .finish()
    }
}

/// Which side of a surface another surface's patch centres lie on.
#[derive(Clone, Copy, Default)]
struct Beside {
    /// All in front of the plane, or inside the ball or cylinder (within the tolerance).
    front: bool,
    /// All behind the plane (never for a curved surface).
    behind: bool,
}

impl ScreenShading {
    /// The screens of `patches` as blockers; `None` when no screen can stand between two
    /// patches (a single screen, or screens that all face one inside).
    pub fn build(patches: &PatchTable) -> Option<Self> {
        let count = patches.surfaces.len();
        let screen_of: Vec<usize> = patches.surfaces.iter().map(|s| s.screen).collect();
        if screen_of.iter().all(|&s| s == screen_of[0]) {
            return None;
        }
        let ranges: Vec<Range<usize>> = patches.surfaces.iter().map(|s| s.patch_range()).collect();
        let surfaces: Vec<Surface> = patches.surfaces.iter().map(|g| g.surface.clone()).collect();
        let beside = beside(patches, &ranges);
        let side = |s: usize, u: usize| beside[s * count + u];
        let boxes: Vec<Aabb> = ranges
            .iter()
            .map(|r| Aabb::of(patches.centres[r.clone()].iter().copied()))
            .collect();
        let mut hulls: Vec<Option<HullTree>> = (0..count).map(|_| None).collect();
        let mut stands = vec![false; count];
        let mut found: Vec<(u64, u32)> = Vec::new();
        for u in (0..count).filter(|&u| !ranges[u].is_empty()) {
            let flat = curvature_radius(&surfaces[u]).is_none();
            // A pair both in front or both behind is never crossed: so one of them is
            // not in front, and one (the same or the other) is not behind.
            let not_front: Vec<usize> = (0..count)
                .filter(|&s| !ranges[s].is_empty() && !side(s, u).front)
                .collect();
            for &s in &not_front {
                for t in (0..count).filter(|&t| !ranges[t].is_empty()) {
                    if (side(s, u).behind && side(t, u).behind) || (!side(t, u).front && t < s) {
                        continue;
                    }
                    let (low, high) = (s.min(t), s.max(t));
                    let own = u == low || u == high;
                    let one_screen =
                        screen_of[low] == screen_of[high] && screen_of[u] == screen_of[low];
                    if (own && flat) || (one_screen && !own) {
                        continue;
                    }
                    // A curved surface's own shell: the other end lies outside it.
                    if !own {
                        let shaft = Shaft::between(&boxes[low], &boxes[high]);
                        let hull = hulls[u]
                            .get_or_insert_with(|| HullTree::build(patches, ranges[u].clone()));
                        if !hull.meets(&shaft) {
                            continue;
                        }
                        stands[u] = true;
                    }
                    found.push(((low * count + high) as u64, u as u32));
                }
            }
        }
        if found.is_empty() {
            return None;
        }
        found.sort_unstable();
        found.dedup();
        let mut pairs: Vec<(u64, Range<u32>)> = Vec::new();
        let standing: Vec<u32> = found.iter().map(|&(_, u)| u).collect();
        for (i, &(key, _)) in found.iter().enumerate() {
            match pairs.last_mut() {
                Some((last, range)) if *last == key => range.end = i as u32 + 1,
                _ => pairs.push((key, i as u32..i as u32 + 1)),
            }
        }
        let hulls = hulls
            .into_iter()
            .zip(&stands)
            .map(|(hull, &stands)| hull.filter(|_| stands))
            .collect();
        Some(Self {
            surfaces,
            pairs,
            standing,
            hulls,
        })
    }

    /// The surfaces that may stand between a patch of `s` and a patch of `t`, ascending.
    fn between(&self, s: u32, t: u32) -> &[u32] {
        let key = u64::from(s.min(t)) * self.surfaces.len() as u64 + u64::from(s.max(t));
        match self.pairs.binary_search_by_key(&key, |(k, _)| *k) {
            Ok(i) => {
                let range = &self.pairs[i].1;
                &self.standing[range.start as usize..range.end as usize]
            }
            Err(_) => &[],
        }
    }

    /// Whether some screen may stand between a point of box `a` on the surfaces `sa` and a
    /// point of box `b` on the surfaces `sb`: `false` guarantees none does.
    pub fn may_shade(&self, a: &Aabb, sa: Range<u32>, b: &Aabb, sb: Range<u32>) -> bool {
        if sa.len() * sb.len() > PAIRS_TESTED {
            return true;
        }
        let inside = |bx: &Aabb, u: u32| {
            let surface = &self.surfaces[u as usize];
            bx.corners().iter().all(|&c| inside_solid(surface, c, 0.0))
        };
        let mut others: Vec<u32> = Vec::new();
        for s in sa {
            for t in sb.clone() {
                for &u in self.between(s, t) {
                    if self.is_curved(u) && (u == s || u == t) {
                        // Its own shell: from it to a box inside its ball or cylinder, a
                        // segment stays inside.
                        let far_side = if u == s { b } else { a };
                        if !inside(far_side, u) {
                            return true;
                        }
                        continue;
                    }
                    others.push(u);
                }
            }
        }
        if others.is_empty() {
            return false;
        }
        others.sort_unstable();
        others.dedup();
        let shaft = Shaft::between(a, b);
        others.iter().any(|&u| {
            self.hulls[u as usize]
                .as_ref()
                .is_none_or(|hull| hull.meets(&shaft))
        })
    }

    fn is_curved(&self, u: u32) -> bool {
        curvature_radius(&self.surfaces[u as usize]).is_some()
    }

    /// Whether one flat screen surface lies across every segment from a point of box `a`
    /// on the surfaces `sa` to a point of box `b` on the surfaces `sb`; `true` guarantees it
    /// (a sufficient test, not a necessary one).
    ///
    /// With the boxes on either side of the surface's plane, the segments cross the plane
    /// inside the convex hull of the 64 points where the corner-to-corner segments cross
    /// it (the hull of the two boxes, cut by the plane); when those all lie inside the
    /// parallelogram, so does every crossing.
    pub fn hides(&self, a: &Aabb, sa: Range<u32>, b: &Aabb, sb: Range<u32>) -> bool {
        if sa.len() * sb.len() > PAIRS_TESTED {
            return false;
        }
        let pairs: Vec<&[u32]> = sa
            .flat_map(|s| sb.clone().map(move |t| self.between(s, t)))
            .collect();
        let Some((first, rest)) = pairs.split_first() else {
            return false;
        };
        let scale = a.max.max(b.max).distance(a.min.min(b.min));
        let margin = 1e-5 * scale;
        first
            .iter()
            .filter(|u| rest.iter().all(|list| list.contains(u)))
            .filter_map(|&u| match self.surfaces[u as usize] {
                Surface::Rectangle {
                    origin,
                    edge_u,
                    edge_v,
                } => Some([origin, edge_u, edge_v]),
                _ => None,
            })
            .any(|[origin, edge_u, edge_v]| {
                let normal = edge_u.cross(edge_v).normalize();
                let height = |p: DVec3| normal.dot(p - origin);
                let (ca, cb) = (a.corners(), b.corners());
                let above = |c: &[DVec3; 8]| c.iter().all(|&p| height(p) > margin);
                let below = |c: &[DVec3; 8]| c.iter().all(|&p| height(p) < -margin);
                if !((above(&ca) && below(&cb)) || (below(&ca) && above(&cb))) {
                    return false;
                }
                // Coordinates along the edges through the dual basis of the parallelogram.
                let (uu, uv, vv) = (edge_u.dot(edge_u), edge_u.dot(edge_v), edge_v.dot(edge_v));
                let determinant = uu * vv - uv * uv;
                let (mu, mv) = (margin / uu.sqrt(), margin / vv.sqrt());
                ca.iter().all(|&p| {
                    cb.iter().all(|&q| {
                        let (hp, hq) = (height(p), height(q));
                        let crossing = p + (q - p) * (hp / (hp - hq)) - origin;
                        let (du, dv) = (crossing.dot(edge_u), crossing.dot(edge_v));
                        let u = (vv * du - uv * dv) / determinant;
                        let v = (uu * dv - uv * du) / determinant;
                        u > mu && u < 1.0 - mu && v > mv && v < 1.0 - mv
                    })
                })
            })
    }

    /// Whether a screen blocks the segment between the centres of patches `x` and `y`.
    /// The ends are trimmed by a relative 1e-4, as for the occluders.
    ///
    /// A curved patch reached from outside its ball or cylinder (its centre turned away
    /// from the other end) is hidden by its own shell: what of it faces the other end is
    /// its inside, and the line to that part enters the shell just before, through the
    /// patch's neighbourhood. (Its centre alone would leave open the ring of patches on
    /// the silhouette, whose exchange comes from their inward-facing part.)
    pub fn blocked(&self, patches: &PatchTable, x: usize, y: usize) -> bool {
        let (s, t) = (patches.surface_of[x], patches.surface_of[y]);
        let (a, b) = (patches.centres[x], patches.centres[y]);
        self.between(s, t).iter().any(|&u| {
            let surface = &self.surfaces[u as usize];
            crosses(surface, a, b)
                || (u == s && reached_from_outside(surface, a, b))
                || (u == t && reached_from_outside(surface, b, a))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};

    /// A CAVE with a panel standing in it, turned a little.
    fn room_with_a_panel() -> PatchTable {
        let screen = |name: &str, (w, h, d), faces, per_metre, pose| PlacedScreen {
            name: name.into(),
            shape: ScreenShape::Cave {
                width: w,
                height: h,
                depth: d,
                faces,
                patches_per_metre: per_metre,
            },
            pose,
        };
        PatchTable::build(&[
            screen(
                "cave",
                (3.0, 2.5, 3.0),
                CaveFaces {
                    ceiling: false,
                    ..CaveFaces::ALL
                },
                4.0,
                Pose::IDENTITY,
            ),
            screen(
                "panel",
                (1.0, 1.2, 1.0),
                CaveFaces::FRONT,
                5.0,
                Pose::from_position_ypr_deg(DVec3::new(0.2, 0.5, -0.5), DVec3::new(20.0, 0.0, 0.0)),
            ),
        ])
    }

    /// Where the shaft test says no screen stands between two groups of patches, no ray
    /// between them is blocked, and where the panel hides one group from the other, every
    /// ray is; the panel does block some, and hide some groups wholly.
    #[test]
    fn the_shaft_test_never_contradicts_the_rays() {
        let patches = room_with_a_panel();
        let shading = ScreenShading::build(&patches).expect("the panel stands in the room");
        let n = patches.len();
        let group = |start: usize, len: usize| {
            let range = start..(start + len).min(n);
            let surfaces = patches.surface_of[range.start]..patches.surface_of[range.end - 1] + 1;
            let bounds = Aabb::of(patches.centres[range.clone()].iter().copied());
            (range, bounds, surfaces)
        };
        let (mut blocked, mut cleared, mut hidden) = (0, 0, 0);
        for len in [1, 3] {
            for start in (0..n).step_by(len) {
                let (xs, a, sa) = group(start, len);
                for other in (0..n).step_by(len * 3) {
                    let (ys, b, sb) = group(other, len);
                    let may = shading.may_shade(&a, sa.clone(), &b, sb.clone());
                    let hides = shading.hides(&a, sa.clone(), &b, sb.clone());
                    assert!(may || !hides);
                    cleared += usize::from(!may);
                    hidden += usize::from(hides && len > 1);
                    for x in xs.clone() {
                        for y in ys.clone() {
                            let hit = shading.blocked(&patches, x, y);
                            blocked += usize::from(hit);
                            assert!(may || !hit, "patches {x} and {y}: cleared, yet blocked");
                            assert!(!hides || hit, "patches {x} and {y}: hidden, yet open");
                        }
                    }
                }
            }
        }
        assert!(
            blocked > 100 && cleared > 100 && hidden > 100,
            "{blocked} blocked, {cleared} cleared, {hidden} groups hidden"
        );
    }

    /// The panel stands between the CAVE's faces, never between the CAVE and itself.
    #[test]
    fn a_screen_never_shades_its_own_light() {
        let patches = room_with_a_panel();
        let shading = ScreenShading::build(&patches).unwrap();
        let panel = patches.surfaces.len() - 1;
        for s in 0..patches.surfaces.len() {
            for t in 0..patches.surfaces.len() {
                let between = shading.between(s as u32, t as u32);
                assert!(!between.contains(&(s as u32)) && !between.contains(&(t as u32)));
                if s != panel && t != panel {
                    assert!(between.iter().all(|&u| u as usize == panel), "{s}, {t}");
                }
            }
        }
        // Left wall to right wall: the panel is in the way.
        let named = |name: &str| {
            patches
                .surfaces
                .iter()
                .position(|g| g.name == name)
                .unwrap()
        };
        let (left, right) = (named("cave/left"), named("cave/right"));
        assert_eq!(shading.between(left as u32, right as u32), [panel as u32]);
    }
}
