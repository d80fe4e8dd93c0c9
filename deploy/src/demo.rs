//! Hand-made demonstration actors for the inverted pendulum, for tests, the firmware's
//! fixture and trying the simulator before a trained blob exists.
//!
//! [`pendulum_actor`] builds, in place, an actor whose output is close to the saturated
//! linear state feedback `a = 3·tanh(K·obs)`: hidden unit 0 of layer 1 is `relu(K·obs)`,
//! unit 1 is `relu(−K·obs)`, layer 2 copies them, and layer 3 takes their difference,
//! so `y = tanh(K·obs)` exactly up to rounding. Every other unit gets pseudo-random
//! weights (from a [`SplitMix64`] stream fixed by the seed) that reach the output only
//! through weights `noise` times smaller, so every multiply-accumulate of the network is
//! exercised (what the bit-exact host/firmware comparison needs) while the policy stays
//! a stabilising controller. The values are deterministic: the same arguments give the
//! same bits, hence the same blob bytes.

use perch_core::blob::{self, Meta};
use perch_core::mlp::Actor;
use std::vec::Vec;

/// State-feedback gains `K` over `[x, θ, ẋ, θ̇]` that keep the MuJoCo inverted pendulum
/// up from Gymnasium's reset distribution (chosen by hand: a stiff angle gain, light
/// position and damping terms; `tests/tests/sim.rs` checks 60 s without a fall from
/// seeds 0–3; positive action pushes the cart towards +x).
pub const PENDULUM_GAINS: [f32; 4] = [1.0, 12.0, 1.0, 1.0];

/// Sebastiano Vigna's SplitMix64 generator: tiny, portable and fully determined by its
/// seed, for the demo weights (not for statistics).
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 pseudo-random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A value in `[-scale, scale)` on a grid of 2^-24 · scale (exact in f32).
    pub fn symmetric(&mut self, scale: f32) -> f32 {
        let bits = (self.next_u64() >> 40) as u32; // 24 bits
        let unit = bits as f32 / (1u32 << 23) as f32 - 1.0; // [-1, 1)
        unit * scale
    }
}

/// Fills `actor` in place with the demo controller `≈ 3·tanh(gains·obs)` (module doc).
///
/// `noise` scales the weights of the extra units' path to the output (0 gives the exact
/// saturated linear controller; the fixtures use 1e-3). Needs `H1, H2 ≥ 2`; smaller
/// actors are left with zero weights and return `false`.
pub fn pendulum_actor<const H1: usize, const H2: usize>(
    actor: &mut Actor<4, H1, H2, 1>,
    gains: [f32; 4],
    noise: f32,
    seed: u64,
) -> bool {
    *actor = Actor::zeroed();
    if H1 < 2 || H2 < 2 {
        return false;
    }
    let mut rng = SplitMix64(seed);
    // Layer 1: units 0 and 1 are ±K·obs; the rest random with fan-in scaling.
    for (j, row) in actor.layer1.weights.iter_mut().enumerate() {
        match j {
            0 => *row = gains,
            1 => *row = gains.map(|g| -g),
            _ => row.iter_mut().for_each(|w| *w = rng.symmetric(0.5)),
        }
    }
    for b in actor.layer1.bias.iter_mut().skip(2) {
        *b = rng.symmetric(0.1);
    }
    // Layer 2: units 0 and 1 copy their layer-1 twins; the others mix everything except
    // the two signal units, so they carry no feedback of their own.
    let s2 = 1.0 / (H1 as f32);
    for (j, row) in actor.layer2.weights.iter_mut().enumerate() {
        for (i, w) in row.iter_mut().enumerate() {
            *w = match (j, i) {
                (0, 0) | (1, 1) => 1.0,
                (0 | 1, _) => 0.0,
                (_, 0 | 1) => 0.0,
                _ => rng.symmetric(s2),
            };
        }
    }
    for b in actor.layer2.bias.iter_mut().skip(2) {
        *b = rng.symmetric(0.1);
    }
    // Layer 3: the difference of the signal units, plus a faint trace of the others.
    for (i, w) in actor.layer3.weights[0].iter_mut().enumerate() {
        *w = match i {
            0 => 1.0,
            1 => -1.0,
            _ => rng.symmetric(noise),
        };
    }
    actor.action_scale = [3.0];
    actor.action_offset = [0.0];
    true
}

/// Encodes an actor into a fresh byte vector (task `inverted-pendulum`).
///
/// # Errors
/// perch-core's encode errors (a non-finite value, ...).
pub fn encode<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    actor: &Actor<OBS, H1, H2, ACT>,
    seed: u64,
) -> Result<Vec<u8>, perch_core::Error> {
    let meta = Meta::new("inverted-pendulum", seed, 0)?;
    let mut buf = std::vec![0u8; blob::max_encoded_len(Actor::<OBS, H1, H2, ACT>::SHAPE)];
    let n = blob::encode_actor(actor, &meta, &mut buf)?;
    buf.truncate(n);
    Ok(buf)
}

/// Why [`pendulum_blob`] made no blob.
#[derive(Debug, Clone, PartialEq)]
pub enum DemoError {
    /// `(h1, h2)` is not one of perch-core's shipped hidden sizes.
    NotShipped(usize, usize),
    /// The noise scale is not a finite number.
    Noise(f32),
    /// perch-core refused to encode the actor.
    Encode(perch_core::Error),
}

impl core::fmt::Display for DemoError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotShipped(h1, h2) => {
                write!(f, "--hidden {h1},{h2} is not a shipped size (")?;
                for (i, (a, b)) in perch_core::shipped::SHIPPED_HIDDEN.iter().enumerate() {
                    write!(f, "{}{a},{b}", if i == 0 { "" } else { ", " })?;
                }
                write!(f, ")")
            }
            Self::Noise(noise) => write!(f, "--noise must be a finite number, got {noise}"),
            Self::Encode(e) => write!(f, "encoding the demo actor: {e}"),
        }
    }
}

impl core::error::Error for DemoError {}

/// The demo blob for hidden sizes `(h1, h2)` (one of the shipped sizes) and a finite
/// `noise`.
///
/// # Errors
/// [`DemoError`] names the size or the noise that is refused.
pub fn pendulum_blob(h1: usize, h2: usize, noise: f32, seed: u64) -> Result<Vec<u8>, DemoError> {
    fn build<const H1: usize, const H2: usize>(
        noise: f32,
        seed: u64,
    ) -> Result<Vec<u8>, DemoError> {
        let mut a = perch_core::shipped::boxed_zeroed::<4, H1, H2, 1>();
        pendulum_actor(&mut a, PENDULUM_GAINS, noise, seed);
        encode(&*a, seed).map_err(DemoError::Encode)
    }
    if !noise.is_finite() {
        return Err(DemoError::Noise(noise));
    }
    match (h1, h2) {
        (400, 300) => build::<400, 300>(noise, seed),
        (256, 256) => build::<256, 256>(noise, seed),
        (64, 64) => build::<64, 64>(noise, seed),
        (32, 32) => build::<32, 32>(noise, seed),
        (16, 16) => build::<16, 16>(noise, seed),
        _ => Err(DemoError::NotShipped(h1, h2)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_actor_is_the_saturated_linear_controller_without_noise() {
        let mut a = Actor::<4, 16, 16, 1>::zeroed();
        assert!(pendulum_actor(&mut a, [1.0, 2.0, 0.5, 0.25], 0.0, 1));
        for obs in [[0.1, -0.05, 0.2, 0.0], [-0.3, 0.1, 0.0, -0.4], [0.0; 4]] {
            let z: f32 = obs[0] + 2.0 * obs[1] + 0.5 * obs[2] + 0.25 * obs[3];
            let want = 3.0 * libm_tanh(z);
            let got = a.forward(&obs)[0];
            assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        }
        let mut tiny = Actor::<4, 1, 4, 1>::zeroed();
        assert!(!pendulum_actor(&mut tiny, PENDULUM_GAINS, 0.0, 1));
    }

    fn libm_tanh(x: f32) -> f32 {
        (f64::from(x)).tanh() as f32
    }

    #[test]
    fn demo_blobs_are_deterministic_and_shipped_sizes_only() {
        let a = pendulum_blob(64, 64, 1e-3, 9).unwrap();
        let b = pendulum_blob(64, 64, 1e-3, 9).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, pendulum_blob(64, 64, 1e-3, 10).unwrap());
        assert_eq!(
            pendulum_blob(48, 48, 1e-3, 9),
            Err(DemoError::NotShipped(48, 48))
        );
        for noise in [f32::NAN, f32::INFINITY] {
            let err = pendulum_blob(64, 64, noise, 9).unwrap_err();
            assert!(matches!(err, DemoError::Noise(_)), "{err}");
            assert!(std::format!("{err}").contains("--noise"), "{err}");
        }
        let h = blob::decode_header(&a).unwrap();
        assert_eq!(h.shape, perch_core::mlp::Shape::new(4, 64, 64, 1));
    }

    #[test]
    fn splitmix_is_the_reference_sequence() {
        // First outputs of SplitMix64 seeded with 1234567 (Vigna's reference).
        let mut r = SplitMix64(1_234_567);
        assert_eq!(r.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(r.next_u64(), 3_203_168_211_198_807_973);
        let v = SplitMix64(3).symmetric(2.0);
        assert!((-2.0..2.0).contains(&v));
    }
}
