//! [`ActorView`]: a DDPG actor that borrows its weights instead of owning them, so that a
//! blob kept in flash runs in place and RAM holds none of its weights.
//!
//! [`ActorView::from_blob`] validates the blob once, exactly as
//! [`crate::blob::decode_into`] does (CRC, header, shape against the const generics, every
//! value finite, every std positive), and then borrows the body's little-endian f32 arrays
//! as `&[f32; N]` and `&[[f32; IN]; OUT]`. The borrow goes through `bytemuck`'s checked
//! cast (no `unsafe` here): it needs the body's first byte, `body_offset` bytes into the
//! blob, at a 4-byte-aligned address, and a little-endian target, where the in-memory f32
//! is the wire's bytes; otherwise the result is [`Error::BlobMisaligned`], never a copy.
//! [`body_offset`] tells a build script or a linker how to place the blob.
//!
//! [`ActorView::forward`] is the only forward pass of perch-core's float actor:
//! [`Actor::forward`] runs the view of itself ([`From<&Actor>`](ActorView::from)), so a
//! view over a blob and the actor decoded from the same blob compute the same bits (the
//! numerical contract of [`crate::mlp`]). Nothing here allocates or panics on any input.

use crate::Error;
use crate::blob::{self, CRC_LEN, Header};
use crate::mlp::{Activation, Actor, Shape, dense_forward_into, normalise};

/// One dense layer borrowed: row-major weights (`weights[j]` is output `j`'s row) and bias.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DenseRef<'a, const IN: usize, const OUT: usize> {
    /// Row-major `[out][in]` weights.
    pub weights: &'a [[f32; IN]; OUT],
    /// One bias per output unit.
    pub bias: &'a [f32; OUT],
}

/// A borrowed actor: the same layout as [`Actor`] (optional normalisation, three dense
/// layers with their activations, action scale and offset), every array a reference.
///
/// Invariant (when built by [`ActorView::from_blob`]): every value is finite and every
/// std positive, as for a decoded [`Actor`]. `Copy`: a view is a handful of pointers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActorView<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> {
    /// Observation normalisation `(mean, std)`, if the blob has one.
    pub normalisation: Option<(&'a [f32; OBS], &'a [f32; OBS])>,
    /// First dense layer, `OBS → H1`.
    pub layer1: DenseRef<'a, OBS, H1>,
    /// Second dense layer, `H1 → H2`.
    pub layer2: DenseRef<'a, H1, H2>,
    /// Output dense layer, `H2 → ACT`.
    pub layer3: DenseRef<'a, H2, ACT>,
    /// Activation after each layer.
    pub activations: [Activation; 3],
    /// Per-dimension scale of the output, `(high − low) / 2`.
    pub action_scale: &'a [f32; ACT],
    /// Per-dimension offset of the output, `(high + low) / 2`.
    pub action_offset: &'a [f32; ACT],
}

impl<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>
    From<&'a Actor<OBS, H1, H2, ACT>> for ActorView<'a, OBS, H1, H2, ACT>
{
    #[inline]
    fn from(a: &'a Actor<OBS, H1, H2, ACT>) -> Self {
        Self {
            normalisation: a.normalisation.as_ref().map(|n| (&n.mean, &n.std)),
            layer1: DenseRef {
                weights: &a.layer1.weights,
                bias: &a.layer1.bias,
            },
            layer2: DenseRef {
                weights: &a.layer2.weights,
                bias: &a.layer2.bias,
            },
            layer3: DenseRef {
                weights: &a.layer3.weights,
                bias: &a.layer3.bias,
            },
            activations: a.activations,
            action_scale: &a.action_scale,
            action_offset: &a.action_offset,
        }
    }
}

/// Offset of the body (the first f32) from the start of a blob of `blob_len` bytes with
/// this header, or `None` if the blob is shorter than its header says (not a valid blob).
/// A blob placed so that `address + body_offset` is a multiple of 4 can be viewed.
pub fn body_offset(header: &Header, blob_len: usize) -> Option<usize> {
    let s = header.shape;
    let norm = if header.normalised { s.obs } else { 0 };
    let values = s
        .dense_params()?
        .checked_add(norm.checked_mul(2)?)?
        .checked_add(s.act.checked_mul(2)?)?;
    blob_len.checked_sub(values.checked_mul(4)?.checked_add(CRC_LEN)?)
}

/// Borrows `bytes` (a validated field of little-endian 4-byte values, f32 or i32, or of
/// bytes) as `N` values in place; [`Error::BlobMisaligned`] naming `body_offset` if the
/// bytes are not aligned for `T` (or the target is big-endian, where the in-memory value
/// is not the wire's). Shared with the int8 view (`crate::quant::QActorView`).
pub(crate) fn borrow_array<T: bytemuck::Pod, const N: usize>(
    bytes: &[u8],
    body_offset: usize,
) -> Result<&[T; N], Error> {
    let misaligned = Error::BlobMisaligned { body_offset };
    if cfg!(target_endian = "big") {
        return Err(misaligned);
    }
    let values: &[T] = bytemuck::try_cast_slice(bytes).map_err(|_| misaligned)?;
    // The field's length is the header's (checked by the validation), so this holds.
    values.try_into().map_err(|_| Error::BlobTruncated)
}

/// Borrows a validated weight field as `OUT` rows of `IN` values in place (as
/// [`borrow_array`]).
pub(crate) fn borrow_rows<T: bytemuck::Pod, const IN: usize, const OUT: usize>(
    bytes: &[u8],
    body_offset: usize,
) -> Result<&[[T; IN]; OUT], Error> {
    let misaligned = Error::BlobMisaligned { body_offset };
    if cfg!(target_endian = "big") {
        return Err(misaligned);
    }
    let values: &[T] = bytemuck::try_cast_slice(bytes).map_err(|_| misaligned)?;
    if IN == 0 {
        // Unreachable after the shape check (dimensions are ≥ 1), and `as_chunks` needs it.
        return Err(Error::BlobInvalidShape {
            shape: Shape::new(IN, OUT, 0, 0),
        });
    }
    let (chunks, rest) = values.as_chunks::<IN>();
    if !rest.is_empty() {
        return Err(Error::BlobTruncated);
    }
    chunks.try_into().map_err(|_| Error::BlobTruncated)
}

impl<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>
    ActorView<'a, OBS, H1, H2, ACT>
{
    /// This type's shape as a runtime value.
    pub const SHAPE: Shape = Shape::new(OBS, H1, H2, ACT);

    /// Validates `bytes` (exactly one blob) and borrows its arrays in place; returns the
    /// view and the blob's header.
    ///
    /// # Errors
    /// Every error of [`crate::blob::decode_into`] for an actor of this shape, in the same
    /// order, then [`Error::BlobMisaligned`] if the body is not 4-byte aligned in memory.
    pub fn from_blob(bytes: &'a [u8]) -> Result<(Self, Header), Error> {
        let (header, fields) = blob::validated_fields(bytes, Self::SHAPE)?;
        let off = body_offset(&header, bytes.len()).ok_or(Error::BlobTruncated)?;
        let [mean, std, w1, b1, w2, b2, w3, b3, scale, offset] = fields;
        let normalisation = if header.normalised {
            Some((borrow_array(mean, off)?, borrow_array(std, off)?))
        } else {
            None
        };
        let view = Self {
            normalisation,
            layer1: DenseRef {
                weights: borrow_rows(w1, off)?,
                bias: borrow_array(b1, off)?,
            },
            layer2: DenseRef {
                weights: borrow_rows(w2, off)?,
                bias: borrow_array(b2, off)?,
            },
            layer3: DenseRef {
                weights: borrow_rows(w3, off)?,
                bias: borrow_array(b3, off)?,
            },
            activations: header.activations,
            action_scale: borrow_array(scale, off)?,
            action_offset: borrow_array(offset, off)?,
        };
        Ok((view, header))
    }

    /// Computes the action for one observation (the numerical contract of
    /// [`crate::mlp`]). Allocates nothing and cannot panic; the stack holds the
    /// `H1 + H2` intermediate activations.
    #[inline]
    pub fn forward(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        let [act1, act2, act3] = self.activations;
        let x = match self.normalisation {
            Some((mean, std)) => normalise(mean, std, obs),
            None => *obs,
        };
        let mut h1 = [0.0; H1];
        dense_forward_into(self.layer1.weights, self.layer1.bias, &x, act1, &mut h1);
        let mut h2 = [0.0; H2];
        dense_forward_into(self.layer2.weights, self.layer2.bias, &h1, act2, &mut h2);
        let mut y = [0.0; ACT];
        dense_forward_into(self.layer3.weights, self.layer3.bias, &h2, act3, &mut y);
        for ((a, s), o) in y.iter_mut().zip(self.action_scale).zip(self.action_offset) {
            *a = *s * *a + *o;
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::{Meta, decode_into, encode_actor, max_encoded_len};
    use crate::mlp::Normalisation;
    use crate::shipped::boxed_zeroed;
    use std::vec;
    use std::vec::Vec;

    /// Weights from a fixed integer hash (not dyadic: real rounding in every product).
    fn fill<const O: usize, const A: usize, const B: usize, const C: usize>(
        a: &mut Actor<O, A, B, C>,
        salt: u32,
        normalised: bool,
    ) {
        let mut k = salt;
        let mut next = || {
            k = k.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            ((k >> 8) as f32 / 16_777_216.0 - 0.5) * 0.7
        };
        for w in a
            .layer1
            .weights
            .as_flattened_mut()
            .iter_mut()
            .chain(a.layer2.weights.as_flattened_mut())
            .chain(a.layer3.weights.as_flattened_mut())
            .chain(&mut a.layer1.bias)
            .chain(&mut a.layer2.bias)
            .chain(&mut a.layer3.bias)
        {
            *w = next();
        }
        a.action_scale = core::array::from_fn(|i| 1.5 + i as f32);
        a.action_offset = core::array::from_fn(|i| 0.25 - i as f32);
        a.normalisation = normalised.then(|| Normalisation {
            mean: core::array::from_fn(|_| next()),
            std: core::array::from_fn(|_| 0.5 + next().abs()),
        });
    }

    fn encode<const O: usize, const A: usize, const B: usize, const C: usize>(
        a: &Actor<O, A, B, C>,
        task: &str,
    ) -> Vec<u8> {
        let meta = Meta::new(task, 11, 1234).unwrap();
        let mut buf = vec![0u8; max_encoded_len(Actor::<O, A, B, C>::SHAPE)];
        let n = encode_actor(a, &meta, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    /// `bytes` copied into 4-byte-aligned storage at `shift` bytes past an aligned address
    /// (0..4), returned with the offset at which the copy starts.
    fn placed(bytes: &[u8], shift: usize) -> (Vec<u32>, usize) {
        let mut words = vec![0u32; (bytes.len() + shift).div_ceil(4)];
        bytemuck::cast_slice_mut::<u32, u8>(&mut words)[shift..shift + bytes.len()]
            .copy_from_slice(bytes);
        (words, shift)
    }

    /// A view of `bytes` at the one shift (of four) that aligns its body.
    fn aligned_copy(bytes: &[u8]) -> (Vec<u32>, usize) {
        let h = blob::decode_header(bytes).unwrap();
        let off = body_offset(&h, bytes.len()).unwrap();
        placed(bytes, (4 - off % 4) % 4)
    }

    fn check_shape<const O: usize, const H1: usize, const H2: usize, const A: usize>(salt: u32) {
        for normalised in [false, true] {
            let mut src = boxed_zeroed::<O, H1, H2, A>();
            fill(&mut *src, salt, normalised);
            let bytes = encode(&*src, "inverted-pendulum");
            let mut decoded = boxed_zeroed::<O, H1, H2, A>();
            decode_into(&bytes, &mut *decoded).unwrap();
            let (store, shift) = aligned_copy(&bytes);
            let here = &bytemuck::cast_slice::<u32, u8>(&store)[shift..shift + bytes.len()];
            let (view, header) = ActorView::<O, H1, H2, A>::from_blob(here).unwrap();
            assert_eq!(header, blob::decode_header(&bytes).unwrap());
            assert_eq!(view.normalisation.is_some(), normalised);
            let mut state = salt ^ 0x5bd1_e995;
            for case in 0..64 {
                let obs: [f32; O] = core::array::from_fn(|_| {
                    state ^= state << 13;
                    state ^= state >> 17;
                    state ^= state << 5;
                    ((state >> 8) as f32 / 16_777_216.0 - 0.5) * 6.0
                });
                let (got, want) = (view.forward(&obs), decoded.forward(&obs));
                for (g, w) in got.iter().zip(&want) {
                    assert_eq!(g.to_bits(), w.to_bits(), "{O}-{H1}-{H2}-{A} case {case}");
                }
                // And the owned source (the decoded actor equals it value for value).
                assert_eq!(src.forward(&obs).map(f32::to_bits), got.map(f32::to_bits));
            }
        }
    }

    #[test]
    fn the_view_is_the_decoded_actor_bit_for_bit_for_every_shipped_shape() {
        // Every shipped hidden size for the three tasks' observation/action sizes in
        // perch-tasks (pendulum 4/1, double pendulum 9/1, hopper 11/3); the two big sizes
        // take long under Miri, the small ones run the same code.
        #[cfg(not(miri))]
        {
            check_shape::<4, 400, 300, 1>(1);
            check_shape::<4, 256, 256, 1>(2);
            check_shape::<9, 400, 300, 1>(3);
            check_shape::<11, 256, 256, 3>(4);
            check_shape::<4, 64, 64, 1>(5);
            check_shape::<9, 64, 64, 1>(6);
            check_shape::<11, 64, 64, 3>(7);
        }
        check_shape::<4, 32, 32, 1>(8);
        check_shape::<4, 16, 16, 1>(9);
        check_shape::<11, 16, 16, 3>(10);
        // Odd sizes: a last unpaired row, a partial eight-lane chunk.
        check_shape::<3, 13, 7, 2>(11);
    }

    #[test]
    fn a_misaligned_body_is_an_error_naming_its_offset() {
        let mut src = Actor::<4, 16, 16, 1>::zeroed();
        fill(&mut src, 3, true);
        let bytes = encode(&src, "inverted-pendulum");
        let off = body_offset(&blob::decode_header(&bytes).unwrap(), bytes.len()).unwrap();
        let mut ok = 0;
        for shift in 0..4 {
            let (store, s) = placed(&bytes, shift);
            let here = &bytemuck::cast_slice::<u32, u8>(&store)[s..s + bytes.len()];
            match ActorView::<4, 16, 16, 1>::from_blob(here) {
                Ok(_) => {
                    assert_eq!((shift + off) % 4, 0);
                    ok += 1;
                }
                Err(e) => {
                    assert_ne!((shift + off) % 4, 0);
                    assert_eq!(e, Error::BlobMisaligned { body_offset: off });
                }
            }
        }
        assert_eq!(ok, 1, "exactly one of four placements aligns the body");
    }

    #[test]
    fn errors_are_decode_into_s_in_the_same_order() {
        let mut src = Actor::<4, 16, 16, 1>::zeroed();
        fill(&mut src, 5, false);
        let bytes = encode(&src, "inverted-pendulum");
        let check = |b: &[u8]| {
            let mut dst = Actor::<4, 16, 16, 1>::zeroed();
            let want = decode_into(b, &mut dst).err();
            assert!(want.is_some(), "the case must be invalid");
            assert_eq!(ActorView::<4, 16, 16, 1>::from_blob(b).err(), want);
        };
        check(&[]);
        check(b"PRCH");
        check(&bytes[..bytes.len() - 1]);
        let mut bad = bytes.clone();
        bad[30] ^= 4;
        check(&bad);
        // Another shape: the same shape-mismatch error.
        let other = encode(&Actor::<4, 32, 32, 1>::zeroed(), "inverted-pendulum");
        let e = ActorView::<4, 16, 16, 1>::from_blob(&other).err();
        assert_eq!(
            e,
            Some(Error::BlobShapeMismatch {
                expected: Shape::new(4, 16, 16, 1),
                found: Shape::new(4, 32, 32, 1),
            })
        );
    }

    #[test]
    fn every_truncation_and_byte_flip_is_an_error_and_never_a_panic() {
        let mut src = Actor::<2, 3, 3, 1>::zeroed();
        fill(&mut src, 9, true);
        let bytes = encode(&src, "p");
        for cut in 0..bytes.len() {
            assert!(ActorView::<2, 3, 3, 1>::from_blob(&bytes[..cut]).is_err());
        }
        for i in 0..bytes.len() {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                assert!(ActorView::<2, 3, 3, 1>::from_blob(&b).is_err(), "{i}:{bit}");
            }
        }
    }

    #[test]
    fn body_offset_is_where_the_first_f32_starts() {
        // Task names of every length move the body by one byte each.
        for len in 0..=blob::MAX_TASK_LEN {
            let task: std::string::String = "t".repeat(len);
            let mut a = Actor::<2, 3, 3, 1>::zeroed();
            a.layer1.weights[0][0] = 0.75;
            let bytes = encode(&a, &task);
            let off = body_offset(&blob::decode_header(&bytes).unwrap(), bytes.len()).unwrap();
            // Not normalised: the body starts with W1[0][0].
            assert_eq!(bytes[off..off + 4], 0.75f32.to_le_bytes());
            assert_eq!(off, blob::PREFIX_LEN + 4 + 3 + 1 + 1 + len + 1 + 2);
        }
    }
}
