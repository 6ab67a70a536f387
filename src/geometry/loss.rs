//! Robust losses on squared residuals, in the style of PoseLib: `loss(r2)` is the cost of a
//! residual with squared norm `r2`, `weight(r2)` is `d loss / d r2`, the weight an
//! iteratively reweighted least-squares step gives that residual.
//!
//! Residuals in semloc's refinement are in the normalized image plane (pixels divided by
//! the focal length), so scales here are in those units too.

/// A robust loss on squared residual norms. `Sync`: a refinement may evaluate it on two
/// threads at once.
pub trait RobustLoss: Sync {
    /// Cost of a residual with squared norm `r2` (`r2 >= 0`).
    fn loss(&self, r2: f64) -> f64;
    /// `d loss / d r2`: the IRLS weight of that residual.
    fn weight(&self, r2: f64) -> f64;
}

/// Plain least squares: `loss(r2) = r2`.
#[derive(Clone, Copy, Debug, Default)]
pub struct TrivialLoss;

impl RobustLoss for TrivialLoss {
    #[inline]
    fn loss(&self, r2: f64) -> f64 {
        r2
    }
    #[inline]
    fn weight(&self, _r2: f64) -> f64 {
        1.0
    }
}

/// Cauchy loss with scale `c`: `loss(r2) = c^2 ln(1 + r2 / c^2)`, weight `1 / (1 + r2 / c^2)`.
#[derive(Clone, Copy, Debug)]
pub struct CauchyLoss {
    inv_sq_scale: f64,
    sq_scale: f64,
}

impl CauchyLoss {
    /// A Cauchy loss with scale `scale` (a residual norm; must be positive).
    pub fn new(scale: f64) -> Self {
        let sq_scale = scale * scale;
        Self { inv_sq_scale: 1.0 / sq_scale, sq_scale }
    }
}

impl RobustLoss for CauchyLoss {
    #[inline]
    fn loss(&self, r2: f64) -> f64 {
        self.sq_scale * (r2 * self.inv_sq_scale).ln_1p()
    }
    #[inline]
    fn weight(&self, r2: f64) -> f64 {
        1.0 / (1.0 + r2 * self.inv_sq_scale)
    }
}

/// Huber loss with threshold `c`: quadratic `r2` up to `|r| = c`, then linear
/// `2 c |r| - c^2`; weight `1` inside, `c / |r|` outside.
#[derive(Clone, Copy, Debug)]
pub struct HuberLoss {
    threshold: f64,
}

impl HuberLoss {
    /// A Huber loss switching from quadratic to linear at residual norm `threshold`.
    pub fn new(threshold: f64) -> Self {
        Self { threshold }
    }
}

impl RobustLoss for HuberLoss {
    #[inline]
    fn loss(&self, r2: f64) -> f64 {
        let r = r2.sqrt();
        if r <= self.threshold { r2 } else { 2.0 * self.threshold * r - self.threshold * self.threshold }
    }
    #[inline]
    fn weight(&self, r2: f64) -> f64 {
        let r = r2.sqrt();
        if r <= self.threshold { 1.0 } else { self.threshold / r }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_weight_is_derivative(loss: &dyn RobustLoss) {
        for r2 in [1e-6, 0.3, 1.0, 2.5, 40.0] {
            let h = 1e-6 * r2;
            let numeric = (loss.loss(r2 + h) - loss.loss(r2 - h)) / (2.0 * h);
            assert!((numeric - loss.weight(r2)).abs() < 1e-6, "{r2}: {numeric} vs {}", loss.weight(r2));
        }
    }

    #[test]
    fn weights_are_derivatives_of_losses() {
        check_weight_is_derivative(&TrivialLoss);
        check_weight_is_derivative(&CauchyLoss::new(1.3));
        check_weight_is_derivative(&HuberLoss::new(1.1));
        assert_eq!(CauchyLoss::new(2.0).loss(0.0), 0.0);
        assert!((HuberLoss::new(1.0).loss(9.0) - 5.0).abs() < 1e-12);
    }
}
