//! Ornstein–Uhlenbeck exploration noise (Uhlenbeck & Ornstein 1930), as used by DDPG
//! (Lillicrap et al. 2016) and by Hou et al. (2017), one independent process per action
//! dimension.
//!
//! Each [`OrnsteinUhlenbeck::sample`] takes one Euler–Maruyama step
//!
//! ```text
//! x <- x + theta * (mu - x) * dt + sigma * sqrt(dt) * z,   z ~ N(0, 1)
//! ```
//!
//! and returns the new `x`. Defaults ([`OuParams::default`]): `theta = 0.15`,
//! `sigma = 0.2`, `mu = 0` (the papers) and `dt = 1e-2` (the step used by the common
//! DDPG implementations, e.g. OpenAI baselines; the papers do not state one). With
//! these, the stationary law is `N(mu, sigma^2 / (2 theta))` up to the Euler factor
//! `1 / (1 - theta dt / 2)` (`+0.075 %` in variance), i.e. a standard deviation of
//! about `0.365`, and the correlation time is `1 / theta` time units (`667` steps).
//!
//! Invariants: parameters are validated at construction (finite; `theta, sigma >= 0`;
//! `dt > 0`). That keeps one step's arithmetic finite, not `x` forever: with
//! `theta · dt >= 2` the Euler step amplifies the deviation from `mu` and `x` grows
//! without bound, which callers exposing these parameters refuse (perch's trainer does).
//! The state is `Copy` and serde-able for checkpoints; [`OrnsteinUhlenbeck::reset`] sets
//! `x = mu` (call it at every episode start).
//!
//! Normal deviates come from the Box–Muller transform in `f32` with `libm` (no `std`,
//! no rejection loop): two 24-bit uniforms `u1 in (0, 1]`, `u2 in [0, 1)` give
//! `sqrt(-2 ln u1) * (cos, sin)(2 pi u2)`, so one pair of `next_u32` calls feeds two
//! action dimensions (a pair's second value is dropped when `ACT` is odd). The tails
//! are cut at `|z| <= sqrt(48 ln 2) ≈ 5.77` (mass lost below `1e-8`).

use crate::Error;
use crate::replay::serde_array;
use rand_core::RngCore;
use serde::{Deserialize, Serialize};

/// Ornstein–Uhlenbeck parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OuParams {
    /// Mean-reversion rate `theta >= 0` (per time unit). Default `0.15`.
    pub theta: f32,
    /// Volatility `sigma >= 0`. Default `0.2`.
    pub sigma: f32,
    /// Long-run mean `mu`, also the state after [`OrnsteinUhlenbeck::reset`]. Default `0`.
    pub mu: f32,
    /// Time step `dt > 0` of one [`OrnsteinUhlenbeck::sample`]. Default `1e-2`.
    pub dt: f32,
}

impl OuParams {
    /// `theta = 0.15, sigma = 0.2, mu = 0, dt = 1e-2`.
    pub const DEFAULT: Self = Self {
        theta: 0.15,
        sigma: 0.2,
        mu: 0.0,
        dt: 1e-2,
    };

    /// Checks every parameter; the first bad one gives its `Noise…` error.
    pub const fn validate(&self) -> Result<(), Error> {
        if !(self.theta.is_finite() && self.theta >= 0.0) {
            return Err(Error::NoiseBadTheta);
        }
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(Error::NoiseBadSigma);
        }
        if !self.mu.is_finite() {
            return Err(Error::NoiseBadMu);
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(Error::NoiseBadDt);
        }
        Ok(())
    }
}

impl Default for OuParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// `ACT` independent Ornstein–Uhlenbeck processes sharing one [`OuParams`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrnsteinUhlenbeck<const ACT: usize> {
    params: OuParams,
    #[serde(with = "serde_array")]
    x: [f32; ACT],
}

impl<const ACT: usize> OrnsteinUhlenbeck<ACT> {
    /// A process at `x = mu`.
    pub const fn new(params: OuParams) -> Result<Self, Error> {
        if let Err(e) = params.validate() {
            return Err(e);
        }
        Ok(Self {
            params,
            x: [params.mu; ACT],
        })
    }

    /// A process at state `x` (restoring a checkpoint); `x` must be finite.
    pub fn with_state(params: OuParams, x: [f32; ACT]) -> Result<Self, Error> {
        params.validate()?;
        if x.iter().any(|v| !v.is_finite()) {
            return Err(Error::NoiseBadMu);
        }
        Ok(Self { params, x })
    }

    /// Checks a deserialised process (parameters and a finite state).
    pub fn validate(&self) -> Result<(), Error> {
        Self::with_state(self.params, self.x).map(|_| ())
    }

    /// The parameters.
    pub fn params(&self) -> &OuParams {
        &self.params
    }

    /// The current state `x` (the last value returned).
    pub fn state(&self) -> [f32; ACT] {
        self.x
    }

    /// Back to `x = mu`; call at the start of every episode.
    pub fn reset(&mut self) {
        self.x = [self.params.mu; ACT];
    }

    /// One step of the process (see the module doc); returns the new `x`.
    pub fn sample(&mut self, rng: &mut impl RngCore) -> [f32; ACT] {
        let OuParams {
            theta,
            sigma,
            mu,
            dt,
        } = self.params;
        let diffusion = sigma * libm::sqrtf(dt);
        for pair in self.x.chunks_mut(2) {
            let (z0, z1) = standard_normal_pair(rng);
            for (x, z) in pair.iter_mut().zip([z0, z1]) {
                *x += theta * (mu - *x) * dt + diffusion * z;
            }
        }
        self.x
    }
}

/// Two independent standard normal deviates by Box–Muller (see the module doc); uses
/// two `next_u32` calls. `|z| <= 5.77`.
pub fn standard_normal_pair(rng: &mut impl RngCore) -> (f32, f32) {
    const SCALE: f32 = 1.0 / 16_777_216.0; // 2^-24
    // (0, 1]; `k as f32` and `+ 1.0` are exact for k < 2^24.
    let u1 = ((rng.next_u32() >> 8) as f32 + 1.0) * SCALE;
    let u2 = (rng.next_u32() >> 8) as f32 * SCALE; // [0, 1)
    let r = libm::sqrtf(-2.0 * libm::logf(u1));
    let (sin, cos) = libm::sincosf(core::f32::consts::TAU * u2);
    (r * cos, r * sin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;
    use std::vec::Vec;

    #[test]
    fn default_params_are_the_papers() {
        let p = OuParams::default();
        assert_eq!((p.theta, p.sigma, p.mu, p.dt), (0.15, 0.2, 0.0, 1e-2));
        assert!(p.validate().is_ok());
    }

    #[test]
    fn invalid_params_are_typed_errors() {
        let d = OuParams::DEFAULT;
        let cases = [
            (OuParams { sigma: -0.1, ..d }, Error::NoiseBadSigma),
            (
                OuParams {
                    sigma: f32::NAN,
                    ..d
                },
                Error::NoiseBadSigma,
            ),
            (OuParams { theta: -1.0, ..d }, Error::NoiseBadTheta),
            (
                OuParams {
                    theta: f32::INFINITY,
                    ..d
                },
                Error::NoiseBadTheta,
            ),
            (OuParams { mu: f32::NAN, ..d }, Error::NoiseBadMu),
            (OuParams { dt: 0.0, ..d }, Error::NoiseBadDt),
            (OuParams { dt: -1e-2, ..d }, Error::NoiseBadDt),
            (
                OuParams {
                    dt: f32::INFINITY,
                    ..d
                },
                Error::NoiseBadDt,
            ),
        ];
        for (p, e) in cases {
            assert_eq!(OrnsteinUhlenbeck::<2>::new(p), Err(e));
        }
        assert_eq!(
            OrnsteinUhlenbeck::<2>::with_state(d, [0.0, f32::NAN]),
            Err(Error::NoiseBadMu)
        );
    }

    #[test]
    #[cfg_attr(
        miri,
        ignore = "statistical: hundreds of thousands of draws, hours under Miri"
    )]
    fn normal_pair_moments() {
        let mut rng = Pcg64::seed_from_u64(7);
        let n = 200_000;
        let (mut s1, mut s2, mut s11, mut cross) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let (a, b) = standard_normal_pair(&mut rng);
            assert!(a.abs() <= 5.78 && b.abs() <= 5.78);
            let (a, b) = (f64::from(a), f64::from(b));
            s1 += a + b;
            s2 += a * a + b * b;
            s11 += a * a * a * a + b * b * b * b;
            cross += a * b;
        }
        let m = 2.0 * n as f64;
        // Standard errors: mean 1/sqrt(m) = 0.0016, variance sqrt(2/m) = 0.0022,
        // 4th moment sqrt(96/m) = 0.015, correlation 1/sqrt(n) = 0.0022; bounds ~4-5 se.
        assert!((s1 / m).abs() < 0.008, "mean {}", s1 / m);
        assert!((s2 / m - 1.0).abs() < 0.01, "var {}", s2 / m);
        assert!((s11 / m - 3.0).abs() < 0.08, "kurtosis {}", s11 / m);
        assert!((cross / n as f64).abs() < 0.01, "corr {}", cross / n as f64);
    }

    #[test]
    fn noiseless_process_decays_geometrically() {
        let p = OuParams {
            sigma: 0.0,
            ..OuParams::DEFAULT
        };
        let mut ou = OrnsteinUhlenbeck::<3>::with_state(p, [1.0, -2.0, 0.5]).unwrap();
        let mut rng = Pcg64::seed_from_u64(1);
        for _ in 0..1000 {
            ou.sample(&mut rng);
        }
        let factor = (1.0f64 - 0.15 * 0.01).powi(1000);
        for (x, x0) in ou.state().iter().zip([1.0, -2.0, 0.5]) {
            assert!(
                (f64::from(*x) - x0 * factor).abs() < 1e-4,
                "{x} vs {}",
                x0 * factor
            );
        }
    }

    #[test]
    #[cfg_attr(
        miri,
        ignore = "statistical: hundreds of thousands of draws, hours under Miri"
    )]
    fn mean_reversion_over_many_paths() {
        // 1000 paths x 4 dims from x0 = 2: after 500 steps E[x] = 2 (1 - theta dt)^500
        // = 0.944, sd of x ~0.32, so the standard error of the mean is 0.005; bound 0.03.
        let mut rng = Pcg64::seed_from_u64(11);
        let p = OuParams::DEFAULT;
        let mut sum = 0.0f64;
        for _ in 0..1000 {
            let mut ou = OrnsteinUhlenbeck::<4>::with_state(p, [2.0; 4]).unwrap();
            for _ in 0..500 {
                ou.sample(&mut rng);
            }
            sum += ou.state().iter().map(|&v| f64::from(v)).sum::<f64>();
        }
        let mean = sum / 4000.0;
        let expected = 2.0 * (1.0f64 - 0.15 * 0.01).powi(500);
        assert!((mean - expected).abs() < 0.03, "{mean} vs {expected}");
    }

    #[test]
    #[cfg_attr(
        miri,
        ignore = "statistical: hundreds of thousands of draws, hours under Miri"
    )]
    fn stationary_mean_and_variance() {
        // 2e6 steps x 4 dims after a burn-in of 5 correlation times. The integrated
        // autocorrelation time is 2/(theta dt) = 1333 steps, so ~6000 effective samples:
        // se(mean) = 0.005, se(var)/var = 1.8 %. Bounds: |mean| < 0.025, var within 6 %
        // of sigma^2 / (2 theta) = 0.1333.
        let mut rng = Pcg64::seed_from_u64(2024);
        let mut ou = OrnsteinUhlenbeck::<4>::new(OuParams::DEFAULT).unwrap();
        for _ in 0..3500 {
            ou.sample(&mut rng);
        }
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        let steps = 2_000_000;
        for _ in 0..steps {
            for v in ou.sample(&mut rng) {
                let v = f64::from(v);
                s1 += v;
                s2 += v * v;
            }
        }
        let m = 4.0 * steps as f64;
        let mean = s1 / m;
        let var = s2 / m - mean * mean;
        let target = 0.2f64 * 0.2 / (2.0 * 0.15);
        assert!(mean.abs() < 0.025, "mean {mean}");
        assert!((var / target - 1.0).abs() < 0.06, "var {var} vs {target}");
    }

    #[test]
    fn reset_returns_to_mu() {
        let p = OuParams {
            mu: 0.3,
            ..OuParams::DEFAULT
        };
        let mut ou = OrnsteinUhlenbeck::<2>::new(p).unwrap();
        assert_eq!(ou.state(), [0.3, 0.3]);
        let mut rng = Pcg64::seed_from_u64(3);
        for _ in 0..10 {
            ou.sample(&mut rng);
        }
        assert_ne!(ou.state(), [0.3, 0.3]);
        ou.reset();
        assert_eq!(ou.state(), [0.3, 0.3]);
    }

    #[test]
    fn same_seed_same_noise_and_checkpoint_resumes() {
        let run = |seed| {
            let mut rng = Pcg64::seed_from_u64(seed);
            let mut ou = OrnsteinUhlenbeck::<3>::new(OuParams::DEFAULT).unwrap();
            (0..100).map(|_| ou.sample(&mut rng)).collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));

        // Serialise mid-run, restore, continue with the same rng: identical bits.
        let mut rng = Pcg64::seed_from_u64(9);
        let mut ou = OrnsteinUhlenbeck::<3>::new(OuParams::DEFAULT).unwrap();
        for _ in 0..50 {
            ou.sample(&mut rng);
        }
        let mut buf = [0u8; 64];
        let bytes = postcard::to_slice(&ou, &mut buf).unwrap();
        let mut restored: OrnsteinUhlenbeck<3> = postcard::from_bytes(bytes).unwrap();
        assert!(restored.validate().is_ok());
        let mut rng2 = rng.clone();
        for _ in 0..50 {
            assert_eq!(
                ou.sample(&mut rng).map(f32::to_bits),
                restored.sample(&mut rng2).map(f32::to_bits)
            );
        }
    }

    #[test]
    fn odd_action_dims_use_their_own_deviates() {
        // ACT = 1 consumes one pair per step; ACT = 2 uses both values of the pair:
        // dimension 0 of both sees the same deviate.
        let mut r1 = Pcg64::seed_from_u64(4);
        let mut r2 = Pcg64::seed_from_u64(4);
        let mut a = OrnsteinUhlenbeck::<1>::new(OuParams::DEFAULT).unwrap();
        let mut b = OrnsteinUhlenbeck::<2>::new(OuParams::DEFAULT).unwrap();
        for _ in 0..20 {
            assert_eq!(
                a.sample(&mut r1)[0].to_bits(),
                b.sample(&mut r2)[0].to_bits()
            );
        }
        assert_ne!(b.state()[0], b.state()[1]);
    }
}
