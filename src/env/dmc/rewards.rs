//! dm_control's soft indicator, `dm_control/utils/rewards.py::tolerance`,
//! for the sigmoids the six tasks use.

/// `value_at_margin` when a task does not name one.
pub(crate) const DEFAULT_VALUE_AT_MARGIN: f64 = 0.1;

/// The shapes of the fall-off outside the bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Sigmoid {
    Gaussian,
    Linear,
    Quadratic,
}

impl Sigmoid {
    /// 1 at `x` = 0, `value_at_1` at `x` = 1 (`_sigmoids` in rewards.py).
    fn eval(self, x: f64, value_at_1: f64) -> f64 {
        match self {
            Sigmoid::Gaussian => {
                debug_assert!(0.0 < value_at_1 && value_at_1 < 1.0);
                let scale = (-2.0 * value_at_1.ln()).sqrt();
                (-0.5 * (x * scale).powi(2)).exp()
            }
            Sigmoid::Linear => {
                debug_assert!((0.0..1.0).contains(&value_at_1));
                let scaled = x * (1.0 - value_at_1);
                if scaled.abs() < 1.0 { 1.0 - scaled } else { 0.0 }
            }
            Sigmoid::Quadratic => {
                debug_assert!((0.0..1.0).contains(&value_at_1));
                let scaled = x * (1.0 - value_at_1).sqrt();
                if scaled.abs() < 1.0 { 1.0 - scaled.powi(2) } else { 0.0 }
            }
        }
    }
}

/// 1 when `x` lies in `[lower, upper]`; outside, 0 when `margin` is 0 and
/// otherwise `sigmoid` of the distance to the nearest bound in units of
/// `margin`, equal to `value_at_margin` at one margin.
pub(crate) fn tolerance(
    x: f64,
    (lower, upper): (f64, f64),
    margin: f64,
    sigmoid: Sigmoid,
    value_at_margin: f64,
) -> f64 {
    debug_assert!(lower <= upper, "lower bound must be <= upper bound");
    debug_assert!(margin >= 0.0, "margin must be non-negative");
    let in_bounds = lower <= x && x <= upper;
    if in_bounds {
        1.0
    } else if margin == 0.0 {
        0.0
    } else {
        let distance = if x < lower { lower - x } else { x - upper };
        let d = distance / margin;
        sigmoid.eval(d, value_at_margin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INF: f64 = f64::INFINITY;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    #[test]
    fn inside_the_bounds_is_one() {
        for sigmoid in [Sigmoid::Gaussian, Sigmoid::Linear, Sigmoid::Quadratic] {
            assert_eq!(tolerance(0.5, (0.0, 1.0), 1.0, sigmoid, 0.5), 1.0);
            assert_eq!(tolerance(0.0, (0.0, 1.0), 1.0, sigmoid, 0.5), 1.0);
            assert_eq!(tolerance(1.0, (0.0, 1.0), 1.0, sigmoid, 0.5), 1.0);
            assert_eq!(tolerance(1e9, (1.0, INF), 1.0, sigmoid, 0.5), 1.0);
        }
    }

    #[test]
    fn margin_zero_is_an_indicator() {
        let t = |x| tolerance(x, (0.6, 2.0), 0.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN);
        assert_eq!(t(0.6), 1.0);
        assert_eq!(t(2.0), 1.0);
        assert_eq!(t(1.3), 1.0);
        assert_eq!(t(0.599), 0.0);
        assert_eq!(t(2.001), 0.0);
        assert_eq!(t(-5.0), 0.0);
    }

    #[test]
    fn gaussian_is_value_at_margin_to_the_power_d_squared() {
        // exp(-0.5 (d sqrt(-2 ln v))^2) = v^(d^2).
        let t = |x| tolerance(x, (0.0, 0.2), 1.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN);
        assert!(close(t(1.2), 0.1));
        assert!(close(t(0.7), 0.562_341_325_190_349_1)); // 0.1^0.25
        assert!(close(t(-0.5), 0.1f64.powf(0.25)));
        assert!(close(t(2.2), 1e-4)); // d = 2: 0.1^4
        // cartpole's `centered`: bounds (0, 0), margin 2; x = 1 gives d = 1/2.
        let centered = tolerance(1.0, (0.0, 0.0), 2.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN);
        assert!(close(centered, 0.562_341_325_190_349_1));
    }

    #[test]
    fn linear_falls_straight_to_zero() {
        // walker's move reward: bounds (1, inf), margin 0.5, value 0.5.
        let walk = |x| tolerance(x, (1.0, INF), 0.5, Sigmoid::Linear, 0.5);
        assert!(close(walk(0.5), 0.5)); // d = 1
        assert!(close(walk(0.75), 0.75)); // d = 0.5, scaled 0.25
        assert!(close(walk(0.0), 0.0)); // d = 2, scaled 1: not < 1
        assert_eq!(walk(-3.0), 0.0);
        // cheetah: bounds (10, inf), margin 10, value 0: speed / 10 below 10.
        let run = |x| tolerance(x, (10.0, INF), 10.0, Sigmoid::Linear, 0.0);
        assert!(close(run(3.0), 0.3));
        assert!(close(run(9.5), 0.95));
        assert_eq!(run(0.0), 0.0);
        assert_eq!(run(-2.0), 0.0);
        assert_eq!(run(12.0), 1.0);
    }

    #[test]
    fn quadratic_is_one_minus_d_squared() {
        // cartpole's `small_control`: bounds (0, 0), margin 1, value 0.
        let t = |x| tolerance(x, (0.0, 0.0), 1.0, Sigmoid::Quadratic, 0.0);
        assert!(close(t(0.5), 0.75));
        assert!(close(t(-0.3), 0.91));
        assert_eq!(t(1.0), 0.0);
        assert_eq!(t(-2.5), 0.0);
        // value 0.5: scale sqrt(0.5), d = 1 gives 0.5.
        assert!(close(tolerance(2.0, (0.0, 1.0), 1.0, Sigmoid::Quadratic, 0.5), 0.5));
    }
}
