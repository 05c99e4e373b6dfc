//! Gauss–Legendre rules on [0, 1], the building block of every surface integral here.

use std::sync::OnceLock;

/// Highest order [`gauss_legendre`] provides.
pub const MAX_ORDER: usize = 16;

/// Nodes and weights of a Gauss–Legendre rule on [0, 1]; the weights sum to 1.
#[derive(Clone, Debug)]
pub struct Rule {
    /// Abscissae in (0, 1), ascending.
    pub nodes: Vec<f64>,
    /// Weights, summing to 1.
    pub weights: Vec<f64>,
}

/// The `order`-point Gauss–Legendre rule on [0, 1] (exact for polynomials of degree
/// `2 * order - 1`). Rules are computed once, by Newton's method on the Legendre
/// recurrence, and cached.
///
/// # Panics
/// If `order` is 0 or above [`MAX_ORDER`].
pub fn gauss_legendre(order: usize) -> &'static Rule {
    static RULES: OnceLock<Vec<Rule>> = OnceLock::new();
    assert!(
        (1..=MAX_ORDER).contains(&order),
        "Gauss-Legendre order {order} outside 1..={MAX_ORDER}"
    );
    &RULES.get_or_init(|| (1..=MAX_ORDER).map(compute_rule).collect())[order - 1]
}

fn compute_rule(n: usize) -> Rule {
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    for k in 0..n.div_ceil(2) {
        // Tricomi's initial guess for the k-th root of P_n on [-1, 1].
        let mut x = (std::f64::consts::PI * (k as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut derivative = 0.0;
        for _ in 0..100 {
            let (p, dp) = legendre_with_derivative(n, x);
            derivative = dp;
            let step = p / dp;
            x -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        let (_, dp) = legendre_with_derivative(n, x);
        if dp != 0.0 {
            derivative = dp;
        }
        let w = 2.0 / ((1.0 - x * x) * derivative * derivative);
        // Map [-1, 1] to [0, 1]: node (1 - x) / 2 keeps ascending order for descending x.
        nodes[k] = 0.5 * (1.0 - x);
        nodes[n - 1 - k] = 0.5 * (1.0 + x);
        weights[k] = 0.5 * w;
        weights[n - 1 - k] = 0.5 * w;
    }
    Rule { nodes, weights }
}

fn legendre_with_derivative(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    let dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, dp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_nodes_are_inside() {
        for order in 1..=MAX_ORDER {
            let rule = gauss_legendre(order);
            let sum: f64 = rule.weights.iter().sum();
            assert!((sum - 1.0).abs() < 1e-13, "order {order}: sum {sum}");
            assert!(rule.nodes.iter().all(|&x| x > 0.0 && x < 1.0));
            assert!(rule.nodes.windows(2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn exact_for_polynomials_up_to_degree_2n_minus_1() {
        for order in 1..=MAX_ORDER {
            let rule = gauss_legendre(order);
            for degree in 0..(2 * order) {
                let integral: f64 = rule
                    .nodes
                    .iter()
                    .zip(&rule.weights)
                    .map(|(x, w)| w * x.powi(degree as i32))
                    .sum();
                let exact = 1.0 / (degree as f64 + 1.0);
                assert!(
                    (integral - exact).abs() < 1e-12,
                    "order {order}, degree {degree}: {integral} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn known_three_point_rule() {
        let rule = gauss_legendre(3);
        let half_width = 0.5 * (3.0f64 / 5.0).sqrt();
        assert!((rule.nodes[0] - (0.5 - half_width)).abs() < 1e-14);
        assert!((rule.nodes[1] - 0.5).abs() < 1e-14);
        assert!((rule.weights[1] - 4.0 / 9.0).abs() < 1e-14);
    }
}
