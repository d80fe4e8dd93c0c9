use super::*;
use crate::blob::{self, CRC32, VERSION, VERSION_TYPED, encode_actor as encode_f32_actor};
use crate::mlp::Actor;
use std::string::ToString;
use std::vec;
use std::vec::Vec;

type Tiny = QActor<2, 3, 3, 1>;

fn meta() -> Meta {
    Meta::new("pendulum", 7, 1000).unwrap()
}

const MEAN: [f32; 2] = [0.5, -0.25];
const STD: [f32; 2] = [2.0, 0.125];
const R0: [f32; 2] = [1.0, 2.0];
const W1: [i8; 6] = [1, -2, 3, 4, -127, 0];
const S1: [f32; 3] = [0.001953125, 0.0009765625, 0.00390625]; // 2^-9, 2^-10, 2^-8
const B1: [i32; 3] = [0, 10, -5];
const R1: [f32; 3] = [4.0, 4.0, 2.0];
const W2: [i8; 9] = [127, 0, 0, 0, 127, 0, 0, 0, -127];
const S2: [f32; 3] = [0.0078125; 3]; // 2^-7
const B2: [i32; 3] = [1, 0, 0];
const R2: [f32; 3] = [4.0; 3];
const W3: [i8; 3] = [64, -64, 127];
const S3: [f32; 1] = [1.0 / 8192.0]; // 2^-13
const B3: [i32; 1] = [0];

/// The golden int8 spec: 2-3-3-1, normalised, small exact values.
fn spec(m: &Meta) -> QuantSpec<'_> {
    QuantSpec {
        shape: Shape::new(2, 3, 3, 1),
        activations: Actor::<2, 3, 3, 1>::DDPG_ACTIVATIONS,
        normalisation: Some(NormalisationSpec {
            mean: &MEAN,
            std: &STD,
        }),
        ranges: [&R0, &R1, &R2],
        layers: [
            LayerSpec {
                weights: &W1,
                scale: &S1,
                bias: &B1,
            },
            LayerSpec {
                weights: &W2,
                scale: &S2,
                bias: &B2,
            },
            LayerSpec {
                weights: &W3,
                scale: &S3,
                bias: &B3,
            },
        ],
        action_scale: &[2.0],
        action_offset: &[-1.0],
        meta: m,
    }
}

fn golden_blob() -> Vec<u8> {
    let m = meta();
    let mut out = vec![0u8; max_encoded_len(Tiny::SHAPE)];
    let n = encode(&spec(&m), &mut out).unwrap();
    out.truncate(n);
    out
}

fn reseal(b: &mut [u8]) {
    let n = b.len() - CRC_LEN;
    let crc = CRC32.checksum(&b[..n]);
    b[n..].copy_from_slice(&crc.to_le_bytes());
}

/// Golden bytes of the version-2 int8 blob of `spec()`, annotated field by field as in
/// `docs/blob-format.md` (CRC checked with Python's `zlib.crc32`). They ARE the format:
/// a change here is a format change and needs a new version.
#[rustfmt::skip]
const GOLDEN: &[u8] = &[
    0x50, 0x52, 0x43, 0x48,             // magic "PRCH"
    0x02, 0x00,                         // version 2, u16 LE
    0x01,                               // data type 1 = int8
    0x02, 0x03, 0x03, 0x01,             // shape 2-3-3-1
    0x01, 0x01, 0x02,                   // ReLU, ReLU, tanh
    0x01,                               // normalised
    0x08, b'p', b'e', b'n', b'd', b'u', b'l', b'u', b'm', // task
    0x07,                               // seed 7
    0xe8, 0x07,                         // training_steps 1000
    0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x80, 0xbe, // mean [0.5, -0.25]
    0x00, 0x00, 0x00, 0x40, 0x00, 0x00, 0x00, 0x3e, // std [2, 0.125]
    0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0x40, // Range(0) [1, 2]
    0x00, 0x00, 0x00, 0x3b, 0x00, 0x00, 0x80, 0x3a, 0x00, 0x00, 0x80, 0x3b, // WeightScale(1)
    0x00, 0x00, 0x00, 0x00, 0x0a, 0x00, 0x00, 0x00, 0xfb, 0xff, 0xff, 0xff, // Bias(1) i32
    0x00, 0x00, 0x80, 0x40, 0x00, 0x00, 0x80, 0x40, 0x00, 0x00, 0x00, 0x40, // Range(1)
    0x00, 0x00, 0x00, 0x3c, 0x00, 0x00, 0x00, 0x3c, 0x00, 0x00, 0x00, 0x3c, // WeightScale(2)
    0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // Bias(2)
    0x00, 0x00, 0x80, 0x40, 0x00, 0x00, 0x80, 0x40, 0x00, 0x00, 0x80, 0x40, // Range(2)
    0x00, 0x00, 0x00, 0x39,             // WeightScale(3) [2^-13]
    0x00, 0x00, 0x00, 0x00,             // Bias(3) [0]
    0x00, 0x00, 0x00, 0x40,             // action scale [2]
    0x00, 0x00, 0x80, 0xbf,             // action offset [-1]
    0x01, 0xfe, 0x03, 0x04, 0x81, 0x00, // Weights(1) i8 [1, -2, 3, 4, -127, 0]
    0x7f, 0x00, 0x00, 0x00, 0x7f, 0x00, 0x00, 0x00, 0x81, // Weights(2)
    0x40, 0xc0, 0x7f,                   // Weights(3) [64, -64, 127]
    0xa3, 0x00, 0xc0, 0x48,             // CRC-32/ISO-HDLC 0x48c000a3, LE
];

#[test]
fn golden_bytes() {
    let b = golden_blob();
    assert_eq!(b, GOLDEN, "{b:02x?}");
    let m = meta();
    assert_eq!(encoded_len(&spec(&m)), Ok(GOLDEN.len()));
    let h = decode_header(GOLDEN).unwrap();
    assert_eq!(
        (h.version, h.data_type, h.shape),
        (VERSION_TYPED, DataType::Int8, Tiny::SHAPE)
    );
    assert_eq!(h.meta, m);
    assert_eq!(blob::decode_any_header(GOLDEN), Ok(h));
}

#[test]
fn decodes_to_the_spec_and_re_encodes_to_the_same_bytes() {
    let mut q = Tiny::zeroed();
    decode_into(GOLDEN, &mut q).unwrap();
    assert_eq!(q.layer1.weights, [[1, -2], [3, 4], [-127, 0]]);
    assert_eq!(q.layer2.bias, B2);
    assert_eq!(q.hidden1.range, R1);
    assert_eq!(q.input_mult, [127.0, 63.5]);
    let m = meta();
    let mut again = vec![0u8; max_encoded_len(Tiny::SHAPE)];
    let n = encode_actor(&q, &m, &mut again).unwrap();
    assert_eq!(&again[..n], GOLDEN);
}

#[test]
fn the_golden_actor_computes_the_documented_integers() {
    let mut q = Tiny::zeroed();
    decode_into(GOLDEN, &mut q).unwrap();
    // obs [1.5, 0] normalises to [0.5, 2]; × 127 / [1, 2] = [63.5, 127] → [64, 127].
    let obs = [1.5f32, 0.0];
    let q0 = q.quantize_obs(&obs);
    assert_eq!(q0, [64, 127]);
    // Layer 1: acc = [64 − 254, 10 + 192 + 508, −5 − 8128] = [−190, 710, −8133]; factors
    // s · 127 / r = 2^-9 · 31.75, 2^-10 · 31.75, 2^-8 · 63.5; ReLU: [0, 22.01 → 22, 0].
    let mut acc1 = [0; 3];
    q.layer1.accumulate(&q0, &mut acc1);
    assert_eq!(acc1, [-190, 710, -8133]);
    let q1: [i8; 3] = core::array::from_fn(|j| q.hidden1.requant[j].apply(acc1[j], 0));
    assert_eq!(q1, [0, 22, 0]);
    // Layer 2: acc = [1, 127 · 22, 0] = [1, 2794, 0]; factor 2^-7 · 31.75 = 0.248:
    // [0.248 → 0, 692.9 → 127, 0].
    let mut acc2 = [0; 3];
    q.layer2.accumulate(&q1, &mut acc2);
    assert_eq!(acc2, [1, 2794, 0]);
    let q2: [i8; 3] = core::array::from_fn(|j| q.hidden2.requant[j].apply(acc2[j], 0));
    assert_eq!(q2, [0, 127, 0]);
    // Layer 3: acc = −64 · 127 = −8128; z = −8128 · 2^-13 = −0.9921875 (exact);
    // a = 2 · tanh(z) − 1.
    let a = q.forward(&obs);
    let want = 2.0 * crate::mlp::tanh(-0.992_187_5) - 1.0;
    assert_eq!(a[0].to_bits(), want.to_bits());
    assert_eq!(q.forward_portable(&obs), a);
}

#[test]
fn a_quantized_blob_given_to_the_float_path_and_the_reverse_are_typed_errors() {
    let mut f = Actor::<2, 3, 3, 1>::zeroed();
    let before = f.clone();
    let e = Error::BlobDataTypeMismatch {
        expected: DataType::F32,
        found: DataType::Int8,
    };
    assert_eq!(blob::decode_header(GOLDEN), Err(e));
    assert_eq!(blob::decode_into(GOLDEN, &mut f), Err(e));
    assert_eq!(f, before);

    let m = meta();
    let mut buf = vec![0u8; blob::max_encoded_len(Tiny::SHAPE)];
    let n = encode_f32_actor(&Actor::<2, 3, 3, 1>::zeroed(), &m, &mut buf).unwrap();
    let float = &buf[..n];
    let mut q = Tiny::zeroed();
    let e = Error::BlobDataTypeMismatch {
        expected: DataType::Int8,
        found: DataType::F32,
    };
    assert_eq!(decode_header(float), Err(e));
    assert_eq!(decode_into(float, &mut q), Err(e));
    assert_eq!(q, Tiny::zeroed());
    let h = blob::decode_any_header(float).unwrap();
    assert_eq!((h.version, h.data_type), (VERSION, DataType::F32));
    assert!(
        e.to_string().contains("f32 blob given to the int8 decoder"),
        "{e}"
    );
}

#[test]
fn a_version_2_f32_blob_reads_like_version_1() {
    let m = meta();
    let mut a = Actor::<2, 3, 3, 1>::zeroed();
    a.layer1.weights = [[1.0, -1.0], [0.5, 0.25], [-2.0, 0.0]];
    a.action_offset = [0.25];
    let mut buf = vec![0u8; blob::max_encoded_len(Tiny::SHAPE)];
    let n = encode_f32_actor(&a, &m, &mut buf).unwrap();
    let mut v2 = buf[..n].to_vec();
    v2[4] = 2;
    v2.insert(PREFIX_LEN, DataType::F32.byte());
    reseal(&mut v2);
    let mut back = Actor::<2, 3, 3, 1>::zeroed();
    let h = blob::decode_into(&v2, &mut back).unwrap();
    assert_eq!((h.version, h.data_type), (VERSION_TYPED, DataType::F32));
    assert_eq!(back, a);
    let e = Error::BlobDataTypeMismatch {
        expected: DataType::Int8,
        found: DataType::F32,
    };
    assert_eq!(decode_header(&v2), Err(e));
}

#[test]
fn unsupported_data_type_and_version() {
    let mut b = GOLDEN.to_vec();
    b[PREFIX_LEN] = 2;
    reseal(&mut b);
    let e = Error::BlobUnsupportedDataType { found: 2 };
    assert_eq!(blob::decode_any_header(&b), Err(e));
    assert_eq!(blob::decode_header(&b), Err(e));
    let mut q = Tiny::zeroed();
    assert_eq!(decode_into(&b, &mut q), Err(e));
    let mut b = GOLDEN.to_vec();
    b[4] = 3;
    reseal(&mut b);
    assert_eq!(
        decode_header(&b),
        Err(Error::BlobUnsupportedVersion {
            found: 3,
            supported: 2
        })
    );
}

/// Offset of the first byte of 4-byte body value `k` of the golden blob (values counted
/// from the mean).
fn value_at(k: usize) -> usize {
    PREFIX_LEN + 1 + 20 + 4 * k
}

/// Writes `bytes` over 4-byte value `k` of a golden copy, reseals, and decodes.
fn patched(k: usize, bytes: [u8; 4]) -> (Vec<u8>, Result<Header, Error>) {
    let mut b = GOLDEN.to_vec();
    let at = value_at(k);
    b[at..at + 4].copy_from_slice(&bytes);
    reseal(&mut b);
    let mut q = Tiny::zeroed();
    let r = decode_into(&b, &mut q);
    assert!(r.is_err() || q != Tiny::zeroed());
    if r.is_err() {
        assert_eq!(q, Tiny::zeroed(), "destination touched");
        assert_eq!(decode_header(&b), r);
        assert_eq!(blob::decode_any_header(&b), r);
    }
    (b, r)
}

#[test]
fn bad_scales_ranges_and_biases_are_typed_errors() {
    // Value indices: mean 0–1, std 2–3, Range(0) 4–5, WeightScale(1) 6–8, Bias(1) 9–11,
    // Range(1) 12–14, WeightScale(2) 15–17, Bias(2) 18–20, Range(2) 21–23,
    // WeightScale(3) 24, Bias(3) 25, action scale 26, offset 27.
    let ws1 = Field::WeightScale(1);
    let cases: [(usize, [u8; 4], Error); 12] = [
        (
            7,
            0.0f32.to_le_bytes(),
            Error::BlobNonPositiveScale {
                field: ws1,
                index: 1,
            },
        ),
        (
            7,
            (-0.0f32).to_le_bytes(),
            Error::BlobNonPositiveScale {
                field: ws1,
                index: 1,
            },
        ),
        (
            8,
            (-1.0f32).to_le_bytes(),
            Error::BlobNonPositiveScale {
                field: ws1,
                index: 2,
            },
        ),
        (
            6,
            f32::INFINITY.to_le_bytes(),
            Error::BlobNonFinite {
                field: ws1,
                index: 0,
            },
        ),
        (
            24,
            f32::NAN.to_le_bytes(),
            Error::BlobNonFinite {
                field: Field::WeightScale(3),
                index: 0,
            },
        ),
        (
            5,
            0.0f32.to_le_bytes(),
            Error::BlobZeroRange {
                field: Field::Range(0),
                index: 1,
            },
        ),
        (
            13,
            (-4.0f32).to_le_bytes(),
            Error::BlobZeroRange {
                field: Field::Range(1),
                index: 1,
            },
        ),
        (
            23,
            f32::NAN.to_le_bytes(),
            Error::BlobNonFinite {
                field: Field::Range(2),
                index: 2,
            },
        ),
        // A range so small that s · 127 / r ≥ 2^-1.
        (
            12,
            1e-7f32.to_le_bytes(),
            Error::BlobScaleOutOfRange {
                field: ws1,
                index: 0,
            },
        ),
        // A scale so small that s · 127 / 4 < 2^-33.
        (
            16,
            1e-14f32.to_le_bytes(),
            Error::BlobScaleOutOfRange {
                field: Field::WeightScale(2),
                index: 1,
            },
        ),
        (
            10,
            i32::MAX.to_le_bytes(),
            Error::BlobBiasOutOfRange {
                field: Field::Bias(1),
                index: 1,
            },
        ),
        (
            3,
            0.0f32.to_le_bytes(),
            Error::BlobNonPositiveStd { index: 1 },
        ),
    ];
    for (k, bytes, want) in cases {
        let (_, got) = patched(k, bytes);
        assert_eq!(got, Err(want), "value {k}");
        assert!(want.to_string().starts_with("blob: "));
    }
    // The largest admitted bias: i32::MAX − 2 · 128 · 127 for layer 1 (2 inputs).
    let edge = i32::MAX - 2 * 128 * 127;
    assert!(patched(10, edge.to_le_bytes()).1.is_ok());
    assert!(patched(10, (edge + 1).to_le_bytes()).1.is_err());
    assert!(patched(10, (-edge).to_le_bytes()).1.is_ok());
}

#[test]
fn a_hidden_tanh_is_refused() {
    let mut b = GOLDEN.to_vec();
    b[PREFIX_LEN + 1 + 4 + 1] = 2; // layer 2's activation := tanh
    reseal(&mut b);
    let e = Error::BlobUnsupportedActivation {
        layer: 2,
        activation: Activation::Tanh,
    };
    assert_eq!(decode_header(&b), Err(e));
    let m = meta();
    let mut s = spec(&m);
    s.activations[0] = Activation::Tanh;
    assert_eq!(
        encoded_len(&s),
        Err(Error::BlobUnsupportedActivation {
            layer: 1,
            activation: Activation::Tanh
        })
    );
}

#[test]
fn encode_validates_and_writes_nothing_on_error() {
    let m = meta();
    let mut s = spec(&m);
    let zero = [0.5, 0.0, 1.0];
    s.layers[0].scale = &zero;
    let mut out = [0xaau8; 256];
    assert_eq!(
        encode(&s, &mut out),
        Err(Error::BlobNonPositiveScale {
            field: Field::WeightScale(1),
            index: 1
        })
    );
    assert!(out.iter().all(|b| *b == 0xaa));
    let mut s = spec(&m);
    s.layers[1].weights = &W1;
    assert_eq!(
        encoded_len(&s),
        Err(Error::BlobSpecLength {
            field: Field::Weights(2),
            expected: 9,
            found: 6
        })
    );
    let mut short = [0u8; 100];
    assert!(matches!(
        encode(&spec(&m), &mut short),
        Err(Error::BlobBufferTooSmall { .. })
    ));
}

#[test]
fn every_truncation_and_bit_flip_is_an_error() {
    for len in 0..GOLDEN.len() {
        let mut q = Tiny::zeroed();
        assert!(decode_into(&GOLDEN[..len], &mut q).is_err(), "len {len}");
        assert_eq!(q, Tiny::zeroed());
    }
    for byte in (0..GOLDEN.len()).step_by(if cfg!(miri) { 5 } else { 1 }) {
        for bit in 0..8 {
            let mut b = GOLDEN.to_vec();
            b[byte] ^= 1 << bit;
            let mut q = Tiny::zeroed();
            assert!(decode_into(&b, &mut q).is_err(), "byte {byte} bit {bit}");
            assert_eq!(q, Tiny::zeroed());
        }
    }
}

#[test]
fn shape_mismatch_and_invalid_shapes() {
    let mut q = QActor::<4, 3, 3, 1>::zeroed();
    assert_eq!(
        decode_into(GOLDEN, &mut q),
        Err(Error::BlobShapeMismatch {
            expected: Shape::new(4, 3, 3, 1),
            found: Shape::new(2, 3, 3, 1)
        })
    );
    assert_eq!(max_encoded_len(Shape::new(MAX_IN + 1, 1, 1, 1)), usize::MAX);
    assert!(max_encoded_len(Shape::new(MAX_IN, 1, 1, 1)) < usize::MAX);
}

/// `bytes` in 4-byte-aligned storage, starting `shift` (0..4) bytes past an aligned
/// address.
fn placed(bytes: &[u8], shift: usize) -> Vec<u32> {
    let mut words = vec![0u32; (bytes.len() + shift).div_ceil(4)];
    bytemuck::cast_slice_mut::<u32, u8>(&mut words)[shift..shift + bytes.len()]
        .copy_from_slice(bytes);
    words
}

/// The shift that aligns the golden blob's body.
fn golden_shift() -> usize {
    let off = body_offset(&decode_header(GOLDEN).unwrap(), GOLDEN.len()).unwrap();
    (4 - off % 4) % 4
}

/// `QActorView::from_blob` of `bytes` placed at the golden blob's aligned shift: the
/// same result as `decode_into` (errors included), `tables` untouched on error.
fn view_agrees_with_decode(bytes: &[u8]) -> Result<Header, Error> {
    let shift = golden_shift();
    let store = placed(bytes, shift);
    let here = &bytemuck::cast_slice::<u32, u8>(&store)[shift..shift + bytes.len()];
    let mut q = Tiny::zeroed();
    let want = decode_into(bytes, &mut q);
    let mut tables = crate::quant::QTables::<2, 3, 3>::new();
    let got = crate::quant::QActorView::<2, 3, 3, 1>::from_blob(here, &mut tables);
    match (&got, &want) {
        (Ok((view, h)), Ok(w)) => {
            assert_eq!(h, w);
            for obs in [[0.5f32, -1.0], [3.0, 0.25], [f32::NAN, 1e9], [-0.75, 0.125]] {
                assert_eq!(
                    view.forward(&obs).map(f32::to_bits),
                    q.forward(&obs).map(f32::to_bits)
                );
                assert_eq!(
                    view.forward_portable(&obs).map(f32::to_bits),
                    q.forward_portable(&obs).map(f32::to_bits)
                );
            }
        }
        (Err(e), Err(w)) => {
            assert_eq!(e, w);
            assert_eq!(tables, crate::quant::QTables::new(), "tables touched");
        }
        _ => panic!("view {:?} vs decode {want:?}", got.as_ref().map(|(_, h)| h)),
    }
    want
}

#[test]
fn the_view_runs_the_blob_in_place_as_the_decoded_actor() {
    let off = body_offset(&decode_header(GOLDEN).unwrap(), GOLDEN.len()).unwrap();
    // The body starts with the mean: 0.5.
    assert_eq!(GOLDEN[off..off + 4], 0.5f32.to_le_bytes());
    assert!(view_agrees_with_decode(GOLDEN).is_ok());
    // Exactly one of the four placements aligns the body; the others are refused.
    let mut ok = 0;
    for shift in 0..4 {
        let store = placed(GOLDEN, shift);
        let here = &bytemuck::cast_slice::<u32, u8>(&store)[shift..shift + GOLDEN.len()];
        let mut tables = crate::quant::QTables::<2, 3, 3>::new();
        match crate::quant::QActorView::<2, 3, 3, 1>::from_blob(here, &mut tables) {
            Ok((view, _)) => {
                ok += 1;
                assert_eq!((shift + off) % 4, 0);
                // The weights are the blob's bytes, not a copy.
                let w = view_weights_ptr(&view);
                assert!(here.as_ptr_range().contains(&w));
            }
            Err(e) => {
                assert_eq!(e, Error::BlobMisaligned { body_offset: off });
                assert_eq!(tables, crate::quant::QTables::new());
            }
        }
    }
    assert_eq!(ok, 1);
}

/// Where a view's first weight lives.
fn view_weights_ptr(v: &crate::quant::QActorView<'_, 2, 3, 3, 1>) -> *const u8 {
    v.layer1_weights().as_ptr().cast()
}

#[test]
fn the_view_refuses_what_decode_into_refuses_in_the_same_order() {
    // Every truncation and bit flip.
    for len in 0..GOLDEN.len() {
        assert!(
            view_agrees_with_decode(&GOLDEN[..len]).is_err(),
            "len {len}"
        );
    }
    for byte in (0..GOLDEN.len()).step_by(if cfg!(miri) { 7 } else { 1 }) {
        for bit in 0..8 {
            let mut b = GOLDEN.to_vec();
            b[byte] ^= 1 << bit;
            assert!(
                view_agrees_with_decode(&b).is_err(),
                "byte {byte} bit {bit}"
            );
        }
    }
    // Scales of zero, infinity and NaN, a zero range, an unrepresentable requantisation,
    // a bias past the bound (resealed, so that the value checks are what fails).
    for (k, v) in [
        (7, 0.0f32.to_le_bytes()),
        (6, f32::INFINITY.to_le_bytes()),
        (15, f32::NAN.to_le_bytes()),
        (4, 0.0f32.to_le_bytes()),
        (13, 1e-30f32.to_le_bytes()),
        (9, i32::MAX.to_le_bytes()),
    ] {
        let mut b = GOLDEN.to_vec();
        let at = value_at(k);
        b[at..at + 4].copy_from_slice(&v);
        reseal(&mut b);
        assert!(view_agrees_with_decode(&b).is_err(), "value {k}");
    }
    // A float blob given to the int8 view.
    let float = {
        let a = Actor::<2, 3, 3, 1>::zeroed();
        let mut out = vec![0u8; blob::max_encoded_len(Actor::<2, 3, 3, 1>::SHAPE)];
        let n = encode_f32_actor(&a, &meta(), &mut out).unwrap();
        out.truncate(n);
        out
    };
    assert_eq!(
        view_agrees_with_decode(&float),
        Err(Error::BlobDataTypeMismatch {
            expected: DataType::Int8,
            found: DataType::F32
        })
    );
    // Another shape.
    let mut tables = crate::quant::QTables::<4, 3, 3>::new();
    let store = placed(GOLDEN, golden_shift());
    let s = golden_shift();
    let here = &bytemuck::cast_slice::<u32, u8>(&store)[s..s + GOLDEN.len()];
    assert_eq!(
        crate::quant::QActorView::<4, 3, 3, 1>::from_blob(here, &mut tables).err(),
        Some(Error::BlobShapeMismatch {
            expected: Shape::new(4, 3, 3, 1),
            found: Shape::new(2, 3, 3, 1)
        })
    );
}
