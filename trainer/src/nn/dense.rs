//! A fully connected layer for batches: `Y = X · Wᵀ + 1·bᵀ`.
//!
//! Shape contract: `W` is `out × in`, stored row-major `[out][in]` (row `o` holds output
//! unit `o`'s input weights), the same layout as perch-core's fixed-size
//! `Dense<IN, OUT>` (`weights: [[f32; IN]; OUT]`), so export is a copy of
//! [`Dense::weight`]. `X` is `batch × in` row-major, `Y` is `batch × out`. Backward, given
//! `dL/dY` (`batch × out`), writes `dL/dW = dYᵀ·X` (`out × in`), `dL/db = Σ_rows dY`
//! (`out`) and optionally `dL/dX = dY·W` (`batch × in`); gradients are overwritten, not
//! accumulated.
//!
//! Initialisation: [`Dense::uniform`] draws every weight, then every bias, from
//! `U[−bound, bound)` in row-major order from the given RNG; [`Dense::fan_in`] uses
//! `bound = 1/√in` for weights and biases (Lillicrap et al. 2015, §7, hidden layers).
//!
//! Invariants (checked at construction and deserialisation): `in, out ≥ 1`,
//! `weight.len() == out·in`, `bias.len() == out`.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::matmul::{MatMut, MatRef, matmul};
use super::params::{ParamKind, ParamView, ParamViewMut};

/// A dense layer's parameters (see the module doc for the shape contract).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DenseRepr")]
pub struct Dense {
    in_dim: usize,
    out_dim: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

#[derive(Deserialize)]
struct DenseRepr {
    in_dim: usize,
    out_dim: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl TryFrom<DenseRepr> for Dense {
    type Error = String;

    fn try_from(r: DenseRepr) -> Result<Self, String> {
        if r.in_dim == 0 || r.out_dim == 0 {
            return Err(format!(
                "dense layer {}→{} has a zero dimension",
                r.in_dim, r.out_dim
            ));
        }
        // Checked: a decoded (e.g. corrupt) checkpoint may claim any dimensions.
        if r.in_dim.checked_mul(r.out_dim) != Some(r.weight.len()) || r.bias.len() != r.out_dim {
            return Err(format!(
                "dense layer {}→{}: {} weights and {} biases",
                r.in_dim,
                r.out_dim,
                r.weight.len(),
                r.bias.len()
            ));
        }
        Ok(Self {
            in_dim: r.in_dim,
            out_dim: r.out_dim,
            weight: r.weight,
            bias: r.bias,
        })
    }
}

impl Dense {
    /// An `in_dim → out_dim` layer with all parameters zero.
    ///
    /// # Panics
    /// If a dimension is zero.
    pub fn zeros(in_dim: usize, out_dim: usize) -> Self {
        assert!(
            in_dim > 0 && out_dim > 0,
            "dense layer dimensions must be positive"
        );
        Self {
            in_dim,
            out_dim,
            weight: vec![0.0; in_dim * out_dim],
            bias: vec![0.0; out_dim],
        }
    }

    /// Weights from `U[−weight_bound, weight_bound)` then biases from
    /// `U[−bias_bound, bias_bound)`, drawn in that order (a bound of 0 gives zeros).
    ///
    /// # Panics
    /// If a dimension is zero or a bound is negative or not finite.
    pub fn uniform(
        in_dim: usize,
        out_dim: usize,
        weight_bound: f32,
        bias_bound: f32,
        rng: &mut impl Rng,
    ) -> Self {
        let mut layer = Self::zeros(in_dim, out_dim);
        fill_uniform(&mut layer.weight, weight_bound, rng);
        fill_uniform(&mut layer.bias, bias_bound, rng);
        layer
    }

    /// Lillicrap's hidden-layer initialisation: weights and biases from
    /// `U[−1/√in, 1/√in)`.
    pub fn fan_in(in_dim: usize, out_dim: usize, rng: &mut impl Rng) -> Self {
        let bound = 1.0 / (in_dim as f32).sqrt();
        Self::uniform(in_dim, out_dim, bound, bound, rng)
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// Weights, row-major `[out][in]`.
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }

    /// Weights, row-major `[out][in]`, mutably.
    pub fn weight_mut(&mut self) -> &mut [f32] {
        &mut self.weight
    }

    /// Biases, one per output.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }

    /// Biases, mutably.
    pub fn bias_mut(&mut self) -> &mut [f32] {
        &mut self.bias
    }

    /// A zero gradient buffer of this layer's shape.
    pub fn zero_grad(&self) -> DenseGrad {
        DenseGrad {
            weight: vec![0.0; self.weight.len()],
            bias: vec![0.0; self.bias.len()],
        }
    }

    fn batch_of(&self, x: &[f32]) -> usize {
        assert!(
            x.len().is_multiple_of(self.in_dim),
            "input length {} is not a multiple of {}",
            x.len(),
            self.in_dim
        );
        x.len() / self.in_dim
    }

    /// `y = x·Wᵀ + b` for a batch (`x`: batch × in, `y`: batch × out; batch from `x`).
    ///
    /// # Panics
    /// If the lengths do not fit the shape contract.
    pub fn forward(&self, x: &[f32], y: &mut [f32]) {
        let batch = self.batch_of(x);
        self.forward_view(
            MatRef::row_major(x, batch, self.in_dim),
            MatMut::row_major(y, batch, self.out_dim),
        );
    }

    pub(crate) fn forward_view(&self, x: MatRef<'_>, mut y: MatMut<'_>) {
        y.fill_cols(|o| self.bias[o]);
        let w_t = MatRef::row_major(&self.weight, self.out_dim, self.in_dim).t();
        matmul(y, x, w_t, true);
    }

    /// Backward for a batch: from the forward input `x` and `dy = dL/dY`, overwrites
    /// `grad` with `dL/dW`, `dL/db`, and writes `dL/dX` into `dx` if given.
    ///
    /// # Panics
    /// If the lengths do not fit the shape contract.
    pub fn backward(&self, x: &[f32], dy: &[f32], grad: &mut DenseGrad, dx: Option<&mut [f32]>) {
        let batch = self.batch_of(x);
        let dy = MatRef::row_major(dy, batch, self.out_dim);
        self.backward_params_view(MatRef::row_major(x, batch, self.in_dim), dy, grad);
        if let Some(dx) = dx {
            self.backward_input_view(
                dy,
                0,
                self.in_dim,
                MatMut::row_major(dx, batch, self.in_dim),
            );
        }
    }

    /// `grad.weight = dyᵀ·x`, `grad.bias = Σ_rows dy`.
    pub(crate) fn backward_params_view(&self, x: MatRef<'_>, dy: MatRef<'_>, grad: &mut DenseGrad) {
        assert_eq!(grad.weight.len(), self.weight.len(), "gradient shape");
        assert_eq!(grad.bias.len(), self.bias.len(), "gradient shape");
        matmul(
            MatMut::row_major(&mut grad.weight, self.out_dim, self.in_dim),
            dy.t(),
            x,
            false,
        );
        bias_grad(dy, &mut grad.bias);
    }

    /// `dx = dy · W[:, start..start + len]`: the input gradient for the input columns
    /// `start..start + len` only (the critic needs the `H1` part or the action part).
    pub(crate) fn backward_input_view(
        &self,
        dy: MatRef<'_>,
        start: usize,
        len: usize,
        dx: MatMut<'_>,
    ) {
        let w = MatRef::row_major(&self.weight, self.out_dim, self.in_dim).cols(start, len);
        matmul(dx, dy, w, false);
    }
}

/// `db = Σ_rows dy`, each sum taken row by row from 0 (`((0 + dy_0o) + dy_1o) + …`)
/// whatever the layout, so the bits do not depend on it. A contiguous row is added as a
/// slice and contiguous columns in groups of [`BIAS_LANES`] independent sums, so both
/// loops run without a chain of dependent additions per element.
fn bias_grad(dy: MatRef<'_>, db: &mut [f32]) {
    let rows = dy.nrows();
    db.fill(0.0);
    if dy.col(0).is_some() {
        for (block, sums) in db.chunks_mut(BIAS_LANES).enumerate() {
            let first = block * BIAS_LANES;
            let cols: [&[f32]; BIAS_LANES] = core::array::from_fn(|f| {
                if f < sums.len() {
                    dy.col(first + f).unwrap_or_default()
                } else {
                    &[]
                }
            });
            let mut acc = [0.0f32; BIAS_LANES];
            for i in 0..rows {
                for (a, col) in acc.iter_mut().zip(&cols[..sums.len()]) {
                    *a += col[i];
                }
            }
            sums.copy_from_slice(&acc[..sums.len()]);
        }
        return;
    }
    for j in 0..rows {
        match dy.row(j) {
            Some(row) => {
                for (g, d) in db.iter_mut().zip(row) {
                    *g += *d;
                }
            }
            None => {
                for (o, g) in db.iter_mut().enumerate() {
                    *g += dy.get(j, o);
                }
            }
        }
    }
}

/// Columns summed side by side by [`bias_grad`].
const BIAS_LANES: usize = 16;

fn fill_uniform(values: &mut [f32], bound: f32, rng: &mut impl Rng) {
    assert!(
        bound.is_finite() && bound >= 0.0,
        "bound {bound} must be finite and ≥ 0"
    );
    if bound == 0.0 {
        values.fill(0.0);
        return;
    }
    for v in values {
        *v = rng.random_range(-bound..bound);
    }
}

/// Gradient buffers of a [`Dense`] layer: same shapes and order as its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseGrad {
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl DenseGrad {
    /// `dL/dW`, row-major `[out][in]`.
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }

    /// `dL/db`.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
}

impl ParamView for Dense {
    fn params(&self) -> impl Iterator<Item = (ParamKind, &[f32])> {
        [
            (ParamKind::Weight, &self.weight[..]),
            (ParamKind::Bias, &self.bias[..]),
        ]
        .into_iter()
    }
}

impl ParamViewMut for Dense {
    fn params_mut(&mut self) -> impl Iterator<Item = (ParamKind, &mut [f32])> {
        [
            (ParamKind::Weight, &mut self.weight[..]),
            (ParamKind::Bias, &mut self.bias[..]),
        ]
        .into_iter()
    }
}

impl ParamView for DenseGrad {
    fn params(&self) -> impl Iterator<Item = (ParamKind, &[f32])> {
        [
            (ParamKind::Weight, &self.weight[..]),
            (ParamKind::Bias, &self.bias[..]),
        ]
        .into_iter()
    }
}

impl ParamViewMut for DenseGrad {
    fn params_mut(&mut self) -> impl Iterator<Item = (ParamKind, &mut [f32])> {
        [
            (ParamKind::Weight, &mut self.weight[..]),
            (ParamKind::Bias, &mut self.bias[..]),
        ]
        .into_iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dimensions whose product overflows are a decoding error, not a panic (found by the
    /// checkpoint_decode fuzz target: `attempt to multiply with overflow`).
    #[test]
    fn dimensions_whose_product_overflows_are_refused() {
        let repr = DenseRepr {
            in_dim: usize::MAX / 2 + 1,
            out_dim: 2,
            weight: Vec::new(),
            bias: vec![0.0; 2],
        };
        assert!(Dense::try_from(repr).is_err());
    }
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    /// The bias gradient is the same sum, bit for bit, whichever layout `dy` has: the
    /// sequential `((0 + dy_0o) + dy_1o) + …` of every column, including a width that
    /// is not a multiple of the lane count.
    #[test]
    fn bias_grad_is_layout_independent_and_sequential() {
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        for &(rows, cols) in &[(32, 300), (3, 17), (1, 5), (64, 16)] {
            let dy: Vec<f32> = (0..rows * cols)
                .map(|_| rng.random_range(-1e3..1e3f32) * rng.random_range(1e-4..1.0f32))
                .collect();
            let want: Vec<u32> = (0..cols)
                .map(|o| {
                    (0..rows)
                        .fold(0.0f32, |s, i| s + dy[i * cols + o])
                        .to_bits()
                })
                .collect();
            let mut col_major = vec![0.0; rows * cols];
            super::super::matmul::transpose_into(
                MatRef::row_major(&dy, rows, cols),
                &mut col_major,
            );
            for view in [
                MatRef::row_major(&dy, rows, cols),
                MatRef::col_major(&col_major, rows, cols),
            ] {
                let mut db = vec![f32::NAN; cols];
                bias_grad(view, &mut db);
                let got: Vec<u32> = db.iter().map(|x| x.to_bits()).collect();
                assert_eq!(got, want, "{rows}×{cols}");
            }
        }
    }
}
