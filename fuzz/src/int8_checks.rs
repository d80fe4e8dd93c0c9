//! Int8 blob decoding under fuzzing: blobs of format version 2 with data type int8
//! assembled from the input, decoded into int8 actors of several sizes and through every
//! reader.
//!
//! What is checked, for every input:
//! - nothing panics; the first failing check of the documented order (length, magic,
//!   version, CRC, data type) is the error reported;
//! - the readers agree: `int8::decode_header` and `blob::decode_any_header` give the same
//!   answer for an int8 blob, and the float readers refuse one that passes the structure
//!   checks with `BlobDataTypeMismatch`; `Ok` from the header means the int8 actor of
//!   that shape decodes, another shape is `BlobShapeMismatch`, and
//!   `shipped::decode_boxed_int8` agrees;
//! - on any error the destination actor is untouched (it starts as a sentinel decoded
//!   from a fixed blob with values this generator never writes);
//! - on success the actor re-encodes to the input's body bytes exactly (headers may
//!   differ only by padded varints), its action is finite, and the portable kernel and
//!   the packed path (its instructions emulated) give the same bits as `forward`;
//! - the in-place view (`quant::QActorView::from_blob`) agrees with `decode_into` on
//!   every input: the same error (its tables then untouched), or, with the body placed at
//!   a 4-byte-aligned address, a view whose actions are the decoded actor's bits, and
//!   `BlobMisaligned` naming the body offset at every other placement.

use crate::blob_checks::{assert_prefix_answer, edit, prefix_error, reseal};
use crate::input::{Input, rng};
use perch_core::Error;
use perch_core::blob::{
    self, CRC_LEN, DataType, Header, MAGIC, MAX_TASK_LEN, Meta, NormalisationSpec, VERSION_TYPED,
    int8,
};
use perch_core::mlp::{Activation, Shape};
use perch_core::quant::{QActor, QActorView, QTables};
use perch_core::shipped;
use rand_core::RngCore;

/// Int8 body bytes of `shape` by the formula of `docs/blob-format.md`.
fn body_bytes(shape: Shape, normalised: bool) -> usize {
    let Shape { obs, h1, h2, act } = shape;
    let norm = if normalised { 2 * obs } else { 0 };
    4 * (norm + obs + 3 * h1 + 3 * h2 + 2 * act + 2 * act) + h1 * obs + h2 * h1 + act * h2
}

/// A fixed valid 2-3-3-1 int8 blob whose values no generated blob has (ranges of 9.0,
/// scales of 2^-6): decoded into each destination as its sentinel.
fn sentinel_blob(shape: Shape) -> Vec<u8> {
    let Shape { obs, h1, h2, act } = shape;
    let meta = Meta::new("sentinel", 1, 1).unwrap();
    let (w1, w2, w3) = (
        vec![3i8; h1 * obs],
        vec![-5i8; h2 * h1],
        vec![7i8; act * h2],
    );
    let (r0, r1, r2) = (vec![9.0f32; obs], vec![9.0f32; h1], vec![9.0f32; h2]);
    let (s1, s2, s3) = (
        vec![0.015625f32; h1],
        vec![0.015625f32; h2],
        vec![0.015625f32; act],
    );
    let (b1, b2, b3) = (vec![11i32; h1], vec![-13i32; h2], vec![17i32; act]);
    let (mean, std) = (vec![0.75f32; obs], vec![1.25f32; obs]);
    let (scale, offset) = (vec![6.0f32; act], vec![-6.0f32; act]);
    let spec = int8::QuantSpec {
        shape,
        activations: [Activation::Identity, Activation::Relu, Activation::Identity],
        normalisation: Some(NormalisationSpec {
            mean: &mean,
            std: &std,
        }),
        ranges: [&r0, &r1, &r2],
        layers: [
            int8::LayerSpec {
                weights: &w1,
                scale: &s1,
                bias: &b1,
            },
            int8::LayerSpec {
                weights: &w2,
                scale: &s2,
                bias: &b2,
            },
            int8::LayerSpec {
                weights: &w3,
                scale: &s3,
                bias: &b3,
            },
        ],
        action_scale: &scale,
        action_offset: &offset,
        meta: &meta,
    };
    let mut out = vec![0u8; int8::max_encoded_len(shape)];
    let n = int8::encode(&spec, &mut out).unwrap();
    out.truncate(n);
    out
}

/// `int8::decode_into` a [`QActor`] of `OBS-H1-H2-ACT` starting from its sentinel: the
/// header's answer or a shape mismatch, untouched on error, the round trip on success.
fn check_into<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    header: &Result<Header, Error>,
) -> Option<u32> {
    let shape = QActor::<OBS, H1, H2, ACT>::SHAPE;
    let mut sentinel = Box::new(QActor::<OBS, H1, H2, ACT>::zeroed());
    int8::decode_into(&sentinel_blob(shape), &mut sentinel).unwrap();
    let mut actor = sentinel.clone();
    let got = int8::decode_into(bytes, &mut actor);
    match (header, &got) {
        (Ok(h), _) if h.shape == shape => assert_eq!(got.as_ref(), Ok(h)),
        (Ok(h), _) => assert_eq!(
            got,
            Err(Error::BlobShapeMismatch {
                expected: shape,
                found: h.shape
            })
        ),
        (Err(_), Err(Error::BlobShapeMismatch { expected, found })) => {
            assert_eq!(*expected, shape);
            assert_ne!(*found, shape);
        }
        (Err(e), _) => assert_eq!(got, Err(*e)),
    }
    check_view::<OBS, H1, H2, ACT>(bytes, &got, &actor);
    let Ok(h) = got else {
        assert!(actor == sentinel, "{shape} touched by a failed decode");
        return None;
    };
    let mut again = vec![0u8; int8::max_encoded_len(shape)];
    let n = int8::encode_actor(&actor, &h.meta, &mut again).unwrap();
    let body = body_bytes(shape, h.normalised) + CRC_LEN;
    assert_eq!(
        again[n - body..n - CRC_LEN],
        bytes[bytes.len() - body..bytes.len() - CRC_LEN],
        "body bytes differ after a round trip"
    );
    let obs: [f32; OBS] = core::array::from_fn(|i| [0.25, -0.5, 1.0, -0.125][i % 4]);
    let a = actor.forward(&obs);
    assert!(a.iter().all(|v| v.is_finite()), "{a:?}");
    assert_eq!(
        a.map(f32::to_bits),
        actor.forward_portable(&obs).map(f32::to_bits)
    );
    assert_eq!(
        a.map(f32::to_bits),
        actor.forward_emulated(&obs).map(f32::to_bits)
    );
    Some(a[0].to_bits())
}

/// `bytes` in 4-byte-aligned storage starting `shift` bytes past an aligned address.
fn placed(bytes: &[u8], shift: usize) -> Vec<u32> {
    let mut words = vec![0u32; (bytes.len() + shift).div_ceil(4)];
    bytemuck::cast_slice_mut::<u32, u8>(&mut words)[shift..shift + bytes.len()]
        .copy_from_slice(bytes);
    words
}

/// The view of `bytes` against `decode_into`'s result `got` and its `actor` (module doc).
fn check_view<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    got: &Result<Header, Error>,
    actor: &QActor<OBS, H1, H2, ACT>,
) {
    let fresh = QTables::<OBS, H1, H2>::new();
    let Ok(h) = got else {
        for shift in 0..4 {
            let store = placed(bytes, shift);
            let here = &bytemuck::cast_slice::<u32, u8>(&store)[shift..shift + bytes.len()];
            let mut tables = fresh.clone();
            let view = QActorView::<OBS, H1, H2, ACT>::from_blob(here, &mut tables);
            assert_eq!(view.err(), got.as_ref().err().copied());
            assert!(tables == fresh, "tables touched by a failed view");
        }
        return;
    };
    let off = int8::body_offset(h, bytes.len()).expect("a decoded blob has a body");
    for shift in 0..4 {
        let store = placed(bytes, shift);
        let here = &bytemuck::cast_slice::<u32, u8>(&store)[shift..shift + bytes.len()];
        let mut tables = fresh.clone();
        match QActorView::<OBS, H1, H2, ACT>::from_blob(here, &mut tables) {
            Ok((view, vh)) => {
                assert_eq!((shift + off) % 4, 0, "a misaligned body was viewed");
                assert_eq!(&vh, h);
                for obs in [[0.25f32, -0.5, 1.0, -0.125], [f32::NAN, 3e5, -7.0, 0.0]] {
                    let o: [f32; OBS] = core::array::from_fn(|i| obs[i % 4]);
                    assert_eq!(
                        view.forward(&o).map(f32::to_bits),
                        actor.forward(&o).map(f32::to_bits)
                    );
                }
            }
            Err(e) => {
                assert_ne!((shift + off) % 4, 0, "an aligned body was refused: {e}");
                assert_eq!(e, Error::BlobMisaligned { body_offset: off });
                assert!(tables == fresh, "tables touched by a misaligned view");
            }
        }
    }
}

/// Every reader on `bytes` (module doc).
fn check_readers(bytes: &[u8]) {
    let header = int8::decode_header(bytes);
    let any = blob::decode_any_header(bytes);
    let float = blob::decode_header(bytes);
    match prefix_error(bytes) {
        Some(want) => {
            assert_prefix_answer(bytes, want, &header);
            assert_eq!(any, header);
        }
        None => {
            let is_int8 = bytes[4] == 2 && bytes[6] == DataType::Int8.byte();
            if is_int8 {
                assert_eq!(any, header);
                // The structure checks pass, or the float reader reports the same one.
                match &float {
                    Err(Error::BlobDataTypeMismatch { expected, found }) => {
                        assert_eq!((*expected, *found), (DataType::F32, DataType::Int8));
                    }
                    other => assert_eq!(other.as_ref().err(), header.as_ref().err()),
                }
            } else {
                assert_eq!(any, float);
                if any.is_ok() {
                    assert!(matches!(header, Err(Error::BlobDataTypeMismatch { .. })));
                }
            }
        }
    }
    if let Ok(h) = &header {
        assert_eq!((h.version, h.data_type), (VERSION_TYPED, DataType::Int8));
        assert!(h.meta.task.len() <= MAX_TASK_LEN);
        assert!(!matches!(h.activations[0], Activation::Tanh));
        assert!(!matches!(h.activations[1], Activation::Tanh));
    }
    let decoded = [
        check_into::<2, 3, 3, 1>(bytes, &header),
        check_into::<4, 16, 16, 1>(bytes, &header),
        check_into::<4, 32, 32, 1>(bytes, &header),
        check_into::<4, 64, 64, 1>(bytes, &header),
    ];
    let ok: Vec<u32> = decoded.iter().flatten().copied().collect();
    assert!(ok.len() <= 1, "one blob decoded into two sizes");
    match shipped::decode_boxed_int8::<4, 1>(bytes) {
        Ok(a) => {
            let h = header.as_ref().unwrap();
            assert_eq!(a.shape(), h.shape);
            if h.shape.h1 <= 64 {
                assert_eq!(
                    ok.first(),
                    Some(&a.forward(&[0.25, -0.5, 1.0, -0.125])[0].to_bits())
                );
            }
        }
        Err(e) => match &header {
            Err(h) => assert_eq!(e, *h),
            Ok(h) => {
                assert!(matches!(e, Error::BlobUnshippedShape { found, .. } if found == h.shape))
            }
        },
    }
}

/// Raw bytes (first byte bit 0: repair the CRC first) through every reader.
pub fn blob_int8_raw(data: &[u8]) {
    let (flags, rest) = data.split_first().unwrap_or((&0, &[]));
    let mut bytes = rest.to_vec();
    if flags & 1 == 1 {
        reseal(&mut bytes);
    }
    check_readers(&bytes);
}

/// Assembles an int8 blob from the input ([`assemble`]) and checks every reader on it.
pub fn blob_int8(data: &[u8]) {
    check_readers(&assemble(data));
}

/// The blob [`blob_int8`] makes of `data`.
///
/// Input: a shape selector (2-3-3-1, 4-16-16-1, 4-32-32-1, 4-64-64-1, or small random
/// dimensions), flags (bit 0 normalised, bit 1 random activations, bit 2 reseal after
/// the edits, bit 3 a raw data-type byte, bit 4 padded varints), task, seed, steps, a
/// body seed, then value patches (any 4-byte value of the 4-byte arrays, as f32 or i32)
/// and byte edits.
pub fn assemble(data: &[u8]) -> Vec<u8> {
    let mut input = Input::new(data);
    let select = input.u8();
    let flags = input.u8();
    let shape = match select % 8 {
        0 | 1 => Shape::new(2, 3, 3, 1),
        2 | 3 => Shape::new(4, 16, 16, 1),
        4 => Shape::new(4, 32, 32, 1),
        5 => Shape::new(4, 64, 64, 1),
        _ => {
            let d = input.bytes::<4>();
            Shape::new(
                usize::from(d[0] % 9),
                usize::from(d[1] % 9),
                usize::from(d[2] % 9),
                usize::from(d[3] % 3),
            )
        }
    };
    let normalised = flags & 1 == 1;
    let activations = if flags & 2 == 2 {
        input.bytes::<3>().map(|b| b % 4)
    } else {
        [1, 1, 2]
    };
    let data_type = if flags & 8 == 8 { input.u8() % 3 } else { 1 };
    let mut out = Vec::new();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION_TYPED.to_le_bytes());
    out.push(data_type);
    let varint = |out: &mut Vec<u8>, mut v: u64| loop {
        let low = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            if flags & 16 == 16 {
                out.extend_from_slice(&[low | 0x80, 0]);
            } else {
                out.push(low);
            }
            return;
        }
        out.push(low | 0x80);
    };
    for d in [shape.obs, shape.h1, shape.h2, shape.act] {
        varint(&mut out, d as u64);
    }
    for a in activations {
        varint(&mut out, u64::from(a));
    }
    out.push(u8::from(normalised));
    let task = input.slice(MAX_TASK_LEN + 2);
    varint(&mut out, task.len() as u64);
    out.extend_from_slice(task);
    varint(&mut out, input.u64());
    varint(&mut out, input.u64());

    // Body: 4-byte arrays in the documented order, each from its own value family,
    // then random int8 weights.
    let Shape { obs, h1, h2, act } = shape;
    let norm = if normalised { obs } else { 0 };
    // (count, kind): 0 mean/offset in [-1, 1), 1 std/range in [0.5, 1.5), 2 scale in
    // [2^-12, 2^-9) (so that every requantisation factor s · 127 / r is below 2^-1), 3 bias
    // in [-4096, 4096).
    let arrays = [
        (norm, 0u8),
        (norm, 1),
        (obs, 1),
        (h1, 2),
        (h1, 3),
        (h1, 1),
        (h2, 2),
        (h2, 3),
        (h2, 1),
        (act, 2),
        (act, 3),
        (act, 0),
        (act, 0),
    ];
    let mut rng = rng(input.u64());
    let body_start = out.len();
    for (n, kind) in arrays {
        for _ in 0..n {
            let unit = (rng.next_u32() >> 8) as f32 / (1 << 24) as f32;
            let bytes = match kind {
                0 => (2.0 * unit - 1.0).to_le_bytes(),
                1 => (0.5 + unit).to_le_bytes(),
                2 => ((1.0 + 7.0 * unit) / 4096.0).to_le_bytes(),
                _ => ((rng.next_u32() % 8192) as i32 - 4096).to_le_bytes(),
            };
            out.extend_from_slice(&bytes);
        }
    }
    let four_byte_values = (out.len() - body_start) / 4;
    for _ in 0..h1 * obs + h2 * h1 + act * h2 {
        out.push(rng.next_u32() as u8);
    }
    for _ in 0..input.u8() % 8 {
        let k = input.u32() as usize % four_byte_values.max(1);
        let v = if input.u8() & 1 == 0 {
            input.f32().to_le_bytes()
        } else {
            input.u32().to_le_bytes()
        };
        if let Some(dst) = out.get_mut(body_start + 4 * k..body_start + 4 * k + 4) {
            dst.copy_from_slice(&v);
        }
    }
    out.extend_from_slice(&[0; CRC_LEN]);
    reseal(&mut out);
    edit(&mut out, &mut input);
    if flags & 4 == 4 {
        reseal(&mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan for [`blob_int8`]: selector, flags, task, no patches or edits.
    fn clean(select: u8, flags: u8) -> Vec<u8> {
        let mut v = vec![select, flags, 4];
        v.extend_from_slice(b"test");
        v.extend_from_slice(&[0; 24]);
        v.extend_from_slice(&[0, 0]);
        v
    }

    #[test]
    fn clean_plans_decode() {
        for (select, shape) in [
            (0u8, Shape::new(2, 3, 3, 1)),
            (2, Shape::new(4, 16, 16, 1)),
            (4, Shape::new(4, 32, 32, 1)),
            (5, Shape::new(4, 64, 64, 1)),
        ] {
            for flags in [0, 1, 1 | 16] {
                let data = clean(select, flags);
                blob_int8(&data);
                let h = int8::decode_header(&assemble(&data)).unwrap();
                assert_eq!((h.shape, h.normalised), (shape, flags & 1 == 1));
            }
        }
    }

    #[test]
    fn a_patched_zero_scale_is_caught() {
        // Patch value 2 (WeightScale(1)[0] of an unnormalised 2-3-3-1) with 0.0.
        let mut data = clean(0, 0);
        let n = data.len();
        data[n - 2] = 1; // one patch
        data.splice(n - 1..n - 1, [2, 0, 0, 0, 0, 0]); // k = 2, as f32, special 0 = 0.0
        blob_int8(&data);
        assert_eq!(
            int8::decode_header(&assemble(&data)),
            Err(Error::BlobNonPositiveScale {
                field: blob::Field::WeightScale(1),
                index: 0
            })
        );
    }
}
