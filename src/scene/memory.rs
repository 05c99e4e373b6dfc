//! The memory a scene will need, estimated from its declared counts before anything is
//! allocated, so that a scene too large for the machine is refused with what it needs
//! instead of aborting half way through (160,000 LEDs whose spots reach the whole wall of
//! the corner ask for about 15 GB).

use super::SceneError;
use super::build::Checker;
use crate::model::delivery::{self, PointLight};
use crate::model::devices::{LedSpread, ProjectorModel};
use crate::model::geometry::PlacedScreen;
use crate::model::imaging::Camera;
use crate::model::imaging::render::Hit;
use crate::model::optimisation::led_fit;
use crate::model::transport::OperatorChoice;

/// Bytes per patch of everything kept per patch: the patch table (centre, normal, area,
/// cell, grid: about 150 bytes) and the few dozen per-patch fields a method holds at once
/// (three channels of `f64` each).
const PER_PATCH: u64 = 1024;

/// Bytes per viewer pixel: the ray hit (twice: as the target maps and as the viewer sees
/// it past the occluders), the delivered light there, and the images rendered from it
/// (perceived, target, difference, intensity, reflectance, UV: three `f64` each), plus the
/// resampled target, the target's sub-patch detail that `--objective image` builds (48
/// bytes: the patch, four interpolation taps and the detail per channel), and SSIM's
/// working planes (two images' channel, their products and five filtered planes: nine
/// `f64`). The estimate is the most a run takes, so it counts the detail always.
/// Measured (`simulate --method joint`): 409 bytes a pixel more at 4000 x 4000 than at
/// 396 x 400, peak resident, where this counts 476.
const PER_VIEWER_PIXEL: u64 =
    (2 * size_of::<Option<Hit>>() + size_of::<Option<PointLight>>() + 8 * 24 + 12 + 48 + 9 * 8)
        as u64;

/// Bytes per projector pixel, besides its shares: what the delivery holds while it
/// composes the image ([`delivery::HELD_PER_PIXEL`]). Measured: 345 bytes a pixel more at
/// 4000 x 4000 than at 2000 x 2000, peak resident, where this counts 351 and the shares
/// about 21 (4000 x (84 + 60) x 2 shares where patch borders cross the pixels).
const PER_PROJECTOR_PIXEL: u64 = delivery::HELD_PER_PIXEL as u64;

/// The shares of a `width` x `height` projector's light in the patches of `surfaces`, at
/// most. On one surface the pixels that land there make at most a `width` x `height` grid
/// and its patches a `columns` x `rows` one; two grids over one region overlap in
/// `(a + columns)(b + rows)` places for an `a` x `b` grid of pixels, which is at most the
/// pixels, the patches and `max(width, height) (columns + rows)`. A pixel wider than two
/// cells (at a dome's pole) is sampled instead, its 64 rays landing on fewer places than
/// the cells it spans.
fn pixel_shares(width: u32, height: u32, surfaces: &[DeclaredSurface]) -> u128 {
    let pixels = u128::from(width) * u128::from(height);
    let side = u128::from(width.max(height));
    surfaces.iter().fold(pixels, |shares, surface| {
        shares + u128::from(surface.patches) + side * u128::from(surface.sides)
    })
}

/// One LED array as the estimate sees it: the surface it is behind, its LED count, and its
/// spot (how many patches and neighbouring LEDs each LED reaches).
pub(super) struct DeclaredLeds<'a> {
    /// The surface's name.
    pub surface: &'a str,
    /// How many LEDs.
    pub count: u64,
    /// Their spread.
    pub spread: LedSpread,
}

/// A surface as the estimate sees it: its name, patch count, and area (from its extent).
struct DeclaredSurface {
    name: String,
    patches: u64,
    /// Its columns of patches plus its rows.
    sides: u64,
    area: f64,
}

impl DeclaredSurface {
    /// How many of its patches lie within `reach` of a point (at most all of them), with a
    /// margin of two patches around the disc and a factor of two for curved surfaces, whose
    /// extent only approximates their area.
    fn patches_within(&self, reach: f64) -> u64 {
        if !(reach.is_finite() && self.area > 0.0) {
            return self.patches;
        }
        let patch = (self.area / self.patches.max(1) as f64).sqrt();
        let within = 2.0 * grid_points_within(reach + 2.0 * patch, patch);
        (within.ceil() as u64).clamp(1, self.patches)
    }
}

/// About how many points of a square grid of `spacing` lie within `reach` of a point.
fn grid_points_within(reach: f64, spacing: f64) -> f64 {
    std::f64::consts::PI * reach.powi(2) / (spacing * spacing)
}

/// One large allocation: what it is for, the field that sets its size, and its bytes.
struct Part {
    what: String,
    field: String,
    bytes: u128,
}

/// The large allocations a scene needs.
pub(super) struct MemoryEstimate {
    parts: Vec<Part>,
}

fn gib(bytes: u128) -> String {
    let gib = bytes as f64 / f64::from(1u32 << 30);
    if gib >= 1e6 {
        // A count that overflowed a patch grid would print twenty digits.
        format!("{gib:.1e} GiB")
    } else if gib >= 1.0 {
        format!("{gib:.1} GiB")
    } else {
        format!("{:.0} MiB", bytes as f64 / f64::from(1u32 << 20))
    }
}

impl MemoryEstimate {
    /// Refuses a patch count whose form-factor operator cannot fit: the first and largest
    /// of the costs, checked as soon as the patch count is known.
    pub fn check_form_factors(
        check: &Checker,
        operator: OperatorChoice,
        (patches, occluded): (u64, bool),
        memory: u64,
    ) -> Result<(), SceneError> {
        let needed = operator.estimated_bytes(patches, occluded);
        if needed > u128::from(memory) {
            // The count saturates where the declared sizes overflow it.
            let patches = if patches == u64::MAX {
                "more than 1.8e19".to_string()
            } else {
                patches.to_string()
            };
            let what = match operator {
                OperatorChoice::Dense => {
                    format!("a {patches} x {patches} dense form-factor matrix")
                }
                OperatorChoice::Compressed { .. } => "a compressed form-factor operator".into(),
            };
            let advice = match operator {
                OperatorChoice::Dense => {
                    "use fewer patches, or the compressed operator (`solver: Solver(operator: Compressed())` in the scene, or `--operator compressed` where a command takes it)"
                }
                OperatorChoice::Compressed { .. } => "use fewer patches",
            };
            return Err(check.fail(
                "screens",
                format!(
                    "{patches} patches need {what} of about {}, but only {} of memory is available; {advice}",
                    gib(needed),
                    gib(u128::from(memory))
                ),
            ));
        }
        Ok(())
    }

    /// The estimate for `screens`, their LED arrays, the viewer and the projectors.
    pub fn of(
        (operator, occluded): (OperatorChoice, bool),
        screens: &[PlacedScreen],
        led_arrays: &[DeclaredLeds],
        viewer: &Camera,
        projectors: &[ProjectorModel],
    ) -> Self {
        let surfaces: Vec<DeclaredSurface> = screens
            .iter()
            .flat_map(|screen| {
                screen.shape.local_surfaces().into_iter().map(|s| {
                    let name = if s.face.is_empty() {
                        screen.name.clone()
                    } else {
                        format!("{}/{}", screen.name, s.face)
                    };
                    let (u, v) = s.surface.extent();
                    DeclaredSurface {
                        name,
                        patches: u64::from(s.columns) * u64::from(s.rows),
                        sides: u64::from(s.columns) + u64::from(s.rows),
                        area: u * v,
                    }
                })
            })
            .collect();
        let n: u64 = surfaces.iter().map(|s| s.patches).sum();
        let mut parts = vec![
            Part {
                what: format!("{} form factors of {n} patches", operator.kind()),
                field: "screens".into(),
                bytes: operator.estimated_bytes(n, occluded),
            },
            Part {
                what: format!("per-patch fields of {n} patches"),
                field: "screens".into(),
                bytes: u128::from(n) * u128::from(PER_PATCH),
            },
        ];
        if !led_arrays.is_empty() {
            parts.extend(Self::led_parts(&surfaces, led_arrays));
        }
        let (w, h) = viewer.resolution;
        parts.push(Part {
            what: format!("viewer images of {w} x {h} pixels"),
            field: "viewer.resolution".into(),
            bytes: u128::from(w) * u128::from(h) * u128::from(PER_VIEWER_PIXEL),
        });
        for (i, projector) in projectors.iter().enumerate() {
            let (w, h) = projector.resolution;
            parts.push(Part {
                what: format!("projector `{}` image of {w} x {h} pixels", projector.name),
                field: format!("projectors[{i}].resolution"),
                bytes: u128::from(w) * u128::from(h) * u128::from(PER_PROJECTOR_PIXEL)
                    + pixel_shares(w, h, &surfaces) * delivery::HELD_PER_SHARE as u128,
            });
        }
        Self { parts }
    }

    /// The LEDs' weights, the LED fit's model of them, and its factorisation. Each LED
    /// reaches the patches within its spot and couples to the LEDs whose spots overlap its
    /// own (a point source, or a spot as wide as the surface: all of them).
    fn led_parts(surfaces: &[DeclaredSurface], led_arrays: &[DeclaredLeds]) -> Vec<Part> {
        let k = led_arrays
            .iter()
            .map(|a| a.count)
            .fold(0, u64::saturating_add);
        // The array with the most LEDs is the field to change.
        let largest = led_arrays
            .iter()
            .enumerate()
            .max_by_key(|(_, a)| a.count)
            .map_or(0, |(i, _)| i);
        let field = format!("leds[{largest}].layout");
        let everything = DeclaredSurface {
            name: String::new(),
            patches: surfaces.iter().map(|s| s.patches).max().unwrap_or(0),
            sides: 0,
            area: 0.0,
        };
        let (mut stored, mut modelled, mut fit) = (0u128, 0u128, 0u128);
        // About the least the fit's forming work `sum_x c_x^2` can be (`c_x` LEDs modelled
        // at patch x): by Cauchy–Schwarz at least `(sum_x c_x)^2 / N` on each surface.
        let mut least_work = 0u128;
        for array in led_arrays {
            let surface = surfaces
                .iter()
                .find(|s| s.name == array.surface)
                .unwrap_or(&everything);
            let count = u128::from(array.count);
            stored = stored
                .saturating_add(count * u128::from(surface.patches_within(array.spread.reach())));
            let fit_reach = array
                .spread
                .reach_above(f64::from(led_fit::MODELLED_WEIGHT));
            let array_modelled = count * u128::from(surface.patches_within(fit_reach));
            modelled = modelled.saturating_add(array_modelled);
            least_work = least_work.saturating_add(
                array_modelled.saturating_mul(array_modelled) / u128::from(surface.patches.max(1)),
            );
            // Two LEDs couple when their spots overlap: feet within twice the reach, on a
            // surface where the LEDs are spread like its patches. Half of them are in the
            // lower triangle, and the factor's fill in faer's minimum degree order grows
            // like the log of the count: measured on a 3 m wall of 96 x 96 patches, 1,600
            // to 12,544 LEDs with 2 and 4 cm spots, the matrix and factor held 281 to 2,336
            // entries per LED, 0.31 to 0.42 of this estimate.
            let pitch = (surface.area / array.count.max(1) as f64).sqrt();
            let lower = if surface.area > 0.0 && fit_reach.is_finite() {
                (grid_points_within(2.0 * fit_reach + pitch, pitch) / 2.0).min(array.count as f64)
            } else {
                array.count as f64
            };
            let per_led = lower * (1.0 + (array.count.max(2) as f64).log2());
            // A factor holds at most the whole lower triangle.
            let entries = (count as f64 * per_led).min((count as f64).powi(2));
            // Values and row indices, of the matrix and of its factor.
            fit = fit.saturating_add((entries as u128).saturating_mul(16));
        }
        let matrix_free = u128::from(k) * u128::from(led_fit::MATRIX_FREE_BYTES_PER_LED);
        let fit = if k < led_fit::SPARSE_FROM_LEDS as u64 {
            2 * u128::from(k) * u128::from(k) * 8
        } else if least_work > 16 * u128::from(led_fit::MOST_FORMING_WORK) {
            // Far past the work at which the fit stops forming its matrix, even where the
            // LEDs crowd no patch more than another: it surely solves matrix-free. (The
            // margin: `patches_within` counts a rim of patches beyond the reach, and LEDs
            // near an edge reach fewer.)
            matrix_free
        } else {
            // Beyond that the fit solves matrix-free, in a Krylov basis (the estimate does
            // not tell which it will do, so it keeps the larger).
            fit.min(u128::from(led_fit::MOST_FORMED_BYTES))
                .max(matrix_free)
        };
        vec![
            Part {
                what: format!("LED fit for {k} LEDs"),
                field: field.clone(),
                bytes: fit,
            },
            Part {
                what: format!(
                    "LED influence of {k} LEDs on {} patches",
                    surfaces.iter().map(|s| s.patches).sum::<u64>()
                ),
                field: field.clone(),
                // A patch index and a weight per entry.
                bytes: stored.saturating_mul(8),
            },
            Part {
                what: "LED fit's sparse model".into(),
                field,
                // Each entry by patch (an LED and a weight) and by LED (a patch, a weight and
                // where it is by patch), 32 bits each.
                bytes: modelled.saturating_mul(20),
            },
        ]
    }

    /// Total bytes.
    pub fn total(&self) -> u128 {
        self.parts
            .iter()
            .map(|p| p.bytes)
            .fold(0, u128::saturating_add)
    }

    /// About how much is needed, and what needs it: the parts over a hundredth of the
    /// total, largest first.
    pub fn summary(&self) -> String {
        format!(
            "about {} ({})",
            gib(self.total()),
            self.largest_parts().join(", ")
        )
    }

    /// The parts over a hundredth of the total, largest first, with their sizes.
    fn largest_parts(&self) -> Vec<String> {
        let total = self.total();
        self.by_size()
            .iter()
            .filter(|p| p.bytes.saturating_mul(100) >= total)
            .map(|p| format!("{} {}", p.what, gib(p.bytes)))
            .collect()
    }

    fn by_size(&self) -> Vec<&Part> {
        let mut parts: Vec<&Part> = self.parts.iter().collect();
        parts.sort_by_key(|p| std::cmp::Reverse(p.bytes));
        parts
    }

    /// Refuses the scene when the estimate exceeds `memory` bytes, naming the field of the
    /// largest part and listing the parts over a hundredth of the total.
    pub fn check(&self, check: &Checker, memory: u64) -> Result<(), SceneError> {
        let total = self.total();
        if total <= u128::from(memory) {
            return Ok(());
        }
        Err(check.fail(
            self.by_size()[0].field.clone(),
            format!(
                "the scene needs about {} of memory ({}), but only {} is available",
                gib(total),
                self.largest_parts().join(", "),
                gib(u128::from(memory))
            ),
        ))
    }
}

/// Bytes of memory this process can still be handed, where known: the least of what the
/// machine has available (`MemAvailable`), what the control groups it runs in still allow
/// (a Slurm or Kubernetes job's limit), and what its own address-space and data-size limits
/// leave (`ulimit -v`, `ulimit -d`). A scene checked against the machine alone would pass
/// and then abort at the first allocation past the job's limit. What this process holds
/// itself (resident) counts as available: a study or placement builds a scene while it
/// still holds the previous one, which it frees or reuses for the next.
pub fn memory_available() -> Option<u64> {
    let read = |path: &str| std::fs::read_to_string(path).ok();
    let status = read("/proc/self/status");
    let own = status
        .as_deref()
        .and_then(|s| kib_field(s, "VmRSS:"))
        .unwrap_or(0);
    let machine = read("/proc/meminfo").and_then(|text| meminfo_available(&text));
    let groups = read("/proc/self/cgroup").and_then(|text| cgroup_available(&text, &read));
    let process = read("/proc/self/limits")
        .zip(status.as_deref())
        .and_then(|(limits, status)| rlimit_available(&limits, status));
    [machine, groups, process]
        .into_iter()
        .flatten()
        .min()
        .map(|left| left.saturating_add(own))
}

/// `MemAvailable` of `/proc/meminfo`, in bytes.
fn meminfo_available(meminfo: &str) -> Option<u64> {
    kib_field(meminfo, "MemAvailable:")
}

/// The value of a `NAME: N kB` line, in bytes.
fn kib_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(name))?;
    let kib: u64 = line[name.len()..].split_whitespace().next()?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// What the tightest memory limit among the control groups of `/proc/self/cgroup` (its
/// text: `self_cgroup`) and their ancestors leaves: the limit less the usage, counting the
/// inactive page cache as free (the kernel reclaims it before it refuses). cgroup v2
/// (`memory.max`) and v1 (`memory.limit_in_bytes`); `None` where no limit is set or none
/// can be read.
fn cgroup_available(self_cgroup: &str, read: &dyn Fn(&str) -> Option<String>) -> Option<u64> {
    let number = |text: Option<String>| text.and_then(|t| t.trim().parse::<u64>().ok());
    let stat = |path: String, name: &str| {
        read(&path).and_then(|text| {
            text.lines()
                .find_map(|l| l.strip_prefix(name)?.trim().parse::<u64>().ok())
        })
    };
    let mut tightest: Option<u64> = None;
    for line in self_cgroup.lines() {
        let mut fields = line.splitn(3, ':');
        let (Some(_), Some(controllers), Some(path)) =
            (fields.next(), fields.next(), fields.next())
        else {
            continue;
        };
        let (root, limit_file, usage_file, inactive) = match controllers {
            "" => (
                "/sys/fs/cgroup",
                "memory.max",
                "memory.current",
                "inactive_file ",
            ),
            c if c.split(',').any(|c| c == "memory") => (
                "/sys/fs/cgroup/memory",
                "memory.limit_in_bytes",
                "memory.usage_in_bytes",
                "total_inactive_file ",
            ),
            _ => continue,
        };
        // The group and each of its ancestors up to the root: a parent's limit binds too.
        let mut group = std::path::PathBuf::from(format!("{root}{}", path.trim_end_matches('/')));
        loop {
            let dir = group.display().to_string();
            // "max" (v2) does not parse: no limit at this level.
            if let Some(limit) = number(read(&format!("{dir}/{limit_file}"))) {
                let used = number(read(&format!("{dir}/{usage_file}"))).unwrap_or(0);
                let reclaimable = stat(format!("{dir}/memory.stat"), inactive).unwrap_or(0);
                let left = limit.saturating_sub(used.saturating_sub(reclaimable));
                tightest = Some(tightest.map_or(left, |t| t.min(left)));
            }
            if dir == root || !group.pop() || !group.starts_with(root) {
                break;
            }
        }
    }
    tightest
}

/// What the soft address-space and data-size limits of `/proc/self/limits` leave of the
/// process's current sizes (`VmSize`, `VmData` of `/proc/self/status`); `None` where both
/// are unlimited. The address space threads started later reserve (a stack each, and up
/// to 64 MiB of allocator arena) is not foreseen: under `ulimit -v` on a machine of many
/// cores a scene may pass by that much and still not fit.
fn rlimit_available(limits: &str, status: &str) -> Option<u64> {
    let soft = |name: &str| -> Option<u64> {
        let line = limits.lines().find(|l| l.starts_with(name))?;
        line[name.len()..].split_whitespace().next()?.parse().ok()
    };
    let left = |limit: Option<u64>, used: &str| {
        limit.map(|limit| limit.saturating_sub(kib_field(status, used).unwrap_or(0)))
    };
    [
        left(soft("Max address space"), "VmSize:"),
        left(soft("Max data size"), "VmData:"),
    ]
    .into_iter()
    .flatten()
    .min()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_read_in_mib_gib_and_beyond_a_million_gib_in_powers_of_ten() {
        assert_eq!(gib(300 << 20), "300 MiB");
        assert_eq!(gib(3 << 30), "3.0 GiB");
        assert_eq!(gib(u128::from(u64::MAX) * 100), "1.7e12 GiB");
    }

    #[test]
    fn the_available_memory_is_the_tightest_of_machine_group_and_process_limits() {
        let meminfo =
            "MemTotal:       24000000 kB\nMemFree: 1000 kB\nMemAvailable:   20000000 kB\n";
        assert_eq!(meminfo_available(meminfo), Some(20_000_000 * 1024));

        // cgroup v2: a job's group under a parent with a looser limit, and a level without.
        let files = |path: &str| -> Option<String> {
            Some(
                match path {
                    "/sys/fs/cgroup/job/step/memory.max" => "max\n",
                    "/sys/fs/cgroup/job/memory.max" => "4294967296\n",
                    "/sys/fs/cgroup/job/memory.current" => "1073741824\n",
                    "/sys/fs/cgroup/job/memory.stat" => "anon 1\ninactive_file 536870912\n",
                    "/sys/fs/cgroup/memory.max" => "8589934592\n",
                    "/sys/fs/cgroup/memory.current" => "0\n",
                    _ => return None,
                }
                .to_string(),
            )
        };
        // 4 GiB less (1 GiB used less 0.5 GiB of inactive cache).
        assert_eq!(
            cgroup_available("0::/job/step\n", &files),
            Some((4 << 30) - (1 << 29))
        );
        assert_eq!(cgroup_available("0::/\n", &files), Some(8 << 30));
        assert_eq!(cgroup_available("0::/elsewhere\n", &|_| None), None);
        // cgroup v1: the memory controller's own line.
        let v1 = |path: &str| -> Option<String> {
            match path {
                "/sys/fs/cgroup/memory/slurm/memory.limit_in_bytes" => Some("2147483648".into()),
                "/sys/fs/cgroup/memory/slurm/memory.usage_in_bytes" => Some("1073741824".into()),
                _ => None,
            }
        };
        assert_eq!(
            cgroup_available("5:cpu,cpuacct:/slurm\n4:memory:/slurm\n", &v1),
            Some(1 << 30)
        );

        let limits = "Limit                     Soft Limit           Hard Limit           Units\n\
                      Max data size             unlimited            unlimited            bytes\n\
                      Max address space         8192000000           unlimited            bytes\n";
        let status = "VmPeak:\t  200000 kB\nVmSize:\t  100000 kB\nVmData:\t   50000 kB\n";
        assert_eq!(
            rlimit_available(limits, status),
            Some(8_192_000_000 - 100_000 * 1024)
        );
        let unlimited = limits.replace("8192000000", "unlimited");
        assert_eq!(rlimit_available(&unlimited, status), None);
    }

    #[test]
    fn the_shares_bound_every_overlap_of_a_pixel_grid_and_a_patch_grid() {
        // Pixels and patches as two grids over one square, counted cell by cell: the
        // bound holds whatever their shapes (a square estimate missed grids unlike in
        // shape: 40,000 x 1 patches under 4000 x 4000 pixels).
        let overlaps = |(a, b): (u32, u32), (c, d): (u32, u32)| {
            let meets = |i: u32, n: u32, k: u32, m: u32| {
                let (lo, hi) = (f64::from(i) / f64::from(n), f64::from(i + 1) / f64::from(n));
                let (from, to) = (f64::from(k) / f64::from(m), f64::from(k + 1) / f64::from(m));
                lo.max(from) < hi.min(to)
            };
            let along = |n: u32, m: u32| {
                (0..n)
                    .map(|i| (0..m).filter(|&k| meets(i, n, k, m)).count() as u128)
                    .collect::<Vec<_>>()
            };
            let (x, y) = (along(a, c), along(b, d));
            x.iter().sum::<u128>() * y.iter().sum::<u128>()
        };
        for (pixels, patches) in [((7, 5), (13, 3)), ((40, 40), (400, 1)), ((9, 9), (2, 2))] {
            let surface = DeclaredSurface {
                name: "wall".into(),
                patches: u64::from(patches.0 * patches.1),
                sides: u64::from(patches.0 + patches.1),
                area: 1.0,
            };
            let exact = overlaps(pixels, patches);
            let bound = pixel_shares(pixels.0, pixels.1, &[surface]);
            assert!(
                bound >= exact,
                "{pixels:?} over {patches:?}: {bound} < {exact}"
            );
        }
    }

    fn wall(patches: u64) -> DeclaredSurface {
        DeclaredSurface {
            name: "wall".into(),
            patches,
            sides: 0,
            area: 9.0,
        }
    }

    fn leds(count: u64, spread: LedSpread) -> DeclaredLeds<'static> {
        DeclaredLeds {
            surface: "wall",
            count,
            spread,
        }
    }

    #[test]
    fn small_spots_on_a_large_wall_need_memory_in_proportion_to_the_leds() {
        // A 3 m wall of 96 x 96 patches behind 112 x 112 LEDs with 2 cm spots: each LED
        // reaches a few hundred patches and couples to a hundred LEDs, so nothing is
        // K x K or K x N. What the fit really held there (faer's factor and the matrix,
        // 874 entries per LED) and the weights stored (80 per LED, out to 8 sigma; measured
        // with 112 x 56 such LEDs on a wall of the corner) stay below the estimate.
        let (k, n) = (12_544u128, 9216u128);
        let spread = LedSpread::Gaussian { sigma: 0.02 };
        let parts = MemoryEstimate::led_parts(&[wall(9216)], &[leds(12_544, spread)]);
        let [fit, influence, model] = [&parts[0], &parts[1], &parts[2]].map(|p| p.bytes);
        assert!(fit < 2 * k * k * 8 / 4, "{fit}");
        assert!(fit >= k * 874 * 16, "{fit}");
        assert!(
            influence < k * n * 8 / 4 && influence >= k * 80 * 8,
            "{influence}"
        );
        assert!(model < k * n * 20 / 4, "{model}");
        // Four times the patches, about four times the weights: the spots cover as much
        // (a little less in the estimate, whose margin of two patches around a 16 cm reach
        // is wider on the coarser wall).
        let finer = MemoryEstimate::led_parts(&[wall(4 * 9216)], &[leds(12_544, spread)]);
        assert!(
            finer[1].bytes > 5 * influence / 2,
            "{} {influence}",
            finer[1].bytes
        );
        assert_eq!(finer[0].bytes, fit, "the fit couples LEDs, not patches");
    }

    #[test]
    fn wide_spots_and_point_sources_reach_every_patch_and_led() {
        let (k, n) = (1000u128, 576u128);
        for spread in [
            LedSpread::PointSource { exponent: 1.0 },
            LedSpread::Gaussian { sigma: 2.0 },
        ] {
            let parts = MemoryEstimate::led_parts(&[wall(576)], &[leds(1000, spread)]);
            assert_eq!(parts[0].bytes, 2 * k * k * 8, "{spread:?}: the dense bound");
            assert_eq!(parts[1].bytes, k * n * 8, "{spread:?}");
            // Twenty-five thousand, every one at every patch: forming the matrix would take
            // 576 x 25,000^2 multiply-adds, far past the fit's limit, so it surely solves
            // matrix-free, in a few vectors per LED.
            let parts = MemoryEstimate::led_parts(&[wall(576)], &[leds(25_000, spread)]);
            assert_eq!(
                parts[0].bytes,
                25_000 * u128::from(led_fit::MATRIX_FREE_BYTES_PER_LED),
                "{spread:?}"
            );
        }
        // Below the sparse factorisation's threshold the fit is dense whatever the spots.
        let parts = MemoryEstimate::led_parts(
            &[wall(576)],
            &[leds(120, LedSpread::Gaussian { sigma: 0.001 })],
        );
        assert_eq!(parts[0].bytes, 2 * 120 * 120 * 8);
    }
}
