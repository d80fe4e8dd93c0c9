//! Element-wise activations and their backward passes, in place on batch buffers.
//!
//! Shape contract: forward maps a pre-activation buffer to its activation in place;
//! backward takes the forward *output* `y` and turns the upstream gradient `dL/dy` into
//! `dL/dz` in place (same length). Working from the output needs no stored
//! pre-activation: `relu'(z) = [y > 0]`, `tanh'(z) = 1 − y²`.
//!
//! ReLU's derivative at exactly 0 is taken as 0 (PyTorch's convention).

use serde::{Deserialize, Serialize};

use super::simd::dispatch;

/// `y = max(z, 0)`, in place.
pub fn relu(z: &mut [f32]) {
    dispatch(|| {
        for v in z {
            *v = v.max(0.0);
        }
    });
}

/// `dz = dy · [y > 0]`, in place on `grad` (which holds `dy` on entry).
///
/// # Panics
/// If the lengths differ.
pub fn relu_backward(y: &[f32], grad: &mut [f32]) {
    assert_eq!(y.len(), grad.len(), "relu_backward lengths");
    // A select rather than a conditional store, so the loop vectorises.
    dispatch(|| {
        for (g, y) in grad.iter_mut().zip(y) {
            *g = if *y <= 0.0 { 0.0 } else { *g };
        }
    });
}

/// `y = tanh(z)`, in place, with `libm`'s `tanhf` (compiled into perch, so the same
/// bits on every CPU and C library; `f32::tanh` calls the system's).
pub fn tanh(z: &mut [f32]) {
    for v in z {
        *v = libm::tanhf(*v);
    }
}

/// `dz = dy · (1 − y²)`, in place on `grad`.
///
/// # Panics
/// If the lengths differ.
pub fn tanh_backward(y: &[f32], grad: &mut [f32]) {
    assert_eq!(y.len(), grad.len(), "tanh_backward lengths");
    for (g, y) in grad.iter_mut().zip(y) {
        *g *= 1.0 - y * y;
    }
}

/// The actor's output map `a = offset + scale · tanh(z)` per action dimension, with
/// `scale = (high − low)/2` and `offset = (high + low)/2` (as in perch-core's `Actor`),
/// so tanh's (−1, 1) covers the action bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaledTanh {
    /// Per-dimension scale, `(high − low)/2`.
    pub scale: Vec<f32>,
    /// Per-dimension offset, `(high + low)/2`.
    pub offset: Vec<f32>,
}

impl ScaledTanh {
    /// The map for the bounds `low[i] ≤ a[i] ≤ high[i]`.
    ///
    /// # Panics
    /// If the lengths differ or some `low[i] > high[i]` or a bound is not finite.
    pub fn from_bounds(low: &[f32], high: &[f32]) -> Self {
        assert_eq!(low.len(), high.len(), "bound lengths");
        assert!(
            low.iter()
                .zip(high)
                .all(|(l, h)| l.is_finite() && h.is_finite() && l <= h),
            "action bounds must be finite with low ≤ high"
        );
        Self {
            scale: low.iter().zip(high).map(|(l, h)| (h - l) / 2.0).collect(),
            offset: low.iter().zip(high).map(|(l, h)| (h + l) / 2.0).collect(),
        }
    }

    /// Action dimension.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// Forward for a batch: `z` (batch × dim) becomes `t = tanh(z)` in place and
    /// `a = offset + scale · t` is written to `action`.
    ///
    /// # Panics
    /// If the lengths are not whole rows of `dim` or differ.
    pub fn forward(&self, z: &mut [f32], action: &mut [f32]) {
        let d = self.dim();
        assert!(
            z.len() == action.len() && d > 0 && z.len().is_multiple_of(d),
            "scaled tanh shapes"
        );
        tanh(z);
        for (t_row, a_row) in z.chunks_exact(d).zip(action.chunks_exact_mut(d)) {
            for (((a, t), s), o) in a_row
                .iter_mut()
                .zip(t_row)
                .zip(&self.scale)
                .zip(&self.offset)
            {
                *a = o + s * t;
            }
        }
    }

    /// Backward: `grad` holds `dL/da` on entry and `dL/dz = dL/da · scale · (1 − t²)` on
    /// return, where `t` is the stored `tanh(z)` from [`ScaledTanh::forward`].
    ///
    /// # Panics
    /// If the lengths are not whole rows of `dim` or differ.
    pub fn backward(&self, t: &[f32], grad: &mut [f32]) {
        let d = self.dim();
        assert!(
            t.len() == grad.len() && d > 0 && t.len().is_multiple_of(d),
            "scaled tanh shapes"
        );
        for (t_row, g_row) in t.chunks_exact(d).zip(grad.chunks_exact_mut(d)) {
            for ((g, t), s) in g_row.iter_mut().zip(t_row).zip(&self.scale) {
                *g *= s * (1.0 - t * t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences in f64 of the f32 forward: `(f(z+ε) − f(z−ε)) / 2ε` with
    /// `ε = 1e-3`; |analytic − numeric| < 1e-3 (f32 rounding of f is ~6e-8, divided by
    /// 2ε gives ~6e-5; tanh's third derivative term ε²/6·|f'''| ≤ 4e-7).
    fn numeric(f: impl Fn(f32) -> f32, z: f32) -> f64 {
        let eps = 1e-3f32;
        (f(z + eps) as f64 - f(z - eps) as f64) / (2.0 * eps as f64)
    }

    #[test]
    fn relu_gradient_matches_finite_differences_away_from_the_kink() {
        let zs: Vec<f32> = (-20..=20).map(|i| i as f32 * 0.173 + 0.05).collect();
        assert!(
            zs.iter().all(|z| z.abs() > 1e-2),
            "test points avoid the kink"
        );
        let mut y = zs.clone();
        relu(&mut y);
        let mut g = vec![1.0; zs.len()];
        relu_backward(&y, &mut g);
        for (z, g) in zs.iter().zip(&g) {
            let n = numeric(|z| z.max(0.0), *z);
            assert!((*g as f64 - n).abs() < 1e-3, "z={z}: {g} vs {n}");
        }
    }

    #[test]
    fn tanh_gradient_matches_finite_differences() {
        let zs: Vec<f32> = (-20..=20).map(|i| i as f32 * 0.2).collect();
        let mut y = zs.clone();
        tanh(&mut y);
        let mut g = vec![1.0; zs.len()];
        tanh_backward(&y, &mut g);
        for (z, g) in zs.iter().zip(&g) {
            let n = numeric(f32::tanh, *z);
            assert!((*g as f64 - n).abs() < 1e-3, "z={z}: {g} vs {n}");
        }
    }

    #[test]
    fn scaled_tanh_maps_onto_bounds_and_its_gradient_matches() {
        let map = ScaledTanh::from_bounds(&[-3.0, 0.0], &[3.0, 2.0]);
        assert_eq!(map.scale, [3.0, 1.0]);
        assert_eq!(map.offset, [0.0, 1.0]);
        // Saturation reaches the bounds, zero maps to the midpoint.
        let mut z = vec![50.0, -50.0, 0.0, 0.0];
        let mut a = vec![0.0; 4];
        map.forward(&mut z, &mut a);
        assert_eq!(a, [3.0, 0.0, 0.0, 1.0]);

        let zs: Vec<f32> = vec![-1.7, 0.3, 0.9, -0.2, 2.1, -2.5];
        let mut t = zs.clone();
        let mut a = vec![0.0; zs.len()];
        map.forward(&mut t, &mut a);
        let upstream = [0.5f32, -1.5, 2.0, 1.0, -0.25, 0.75];
        let mut g = upstream.to_vec();
        map.backward(&t, &mut g);
        for (i, z) in zs.iter().enumerate() {
            let d = i % 2;
            let f = |z: f32| map.offset[d] + map.scale[d] * z.tanh();
            let n = upstream[i] as f64 * numeric(f, *z);
            // scale up to 3 and |upstream| up to 2 multiply the f32 noise: bound 1e-2.
            assert!((g[i] as f64 - n).abs() < 1e-2, "i={i}: {} vs {n}", g[i]);
        }
    }
}
