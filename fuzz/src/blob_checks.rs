//! Blob decoding under fuzzing: raw bytes into `decode_header`, and blobs assembled from
//! the input decoded into every shipped actor size.
//!
//! What is checked, for every input:
//! - nothing panics, and the first failing check of the documented order (length,
//!   magic, version, CRC) is the error reported, with the stored and computed CRC (or,
//!   for a CRC mismatch, the input's length against the one its header describes, or a
//!   header cut short in a short input);
//! - `decode_header`, `decode_into` and `shipped::decode_boxed` agree: `Ok` from the
//!   header means every actor of that shape decodes; a blob of another shape is
//!   [`Error::BlobShapeMismatch`] naming both; a value error of the header is the same
//!   error from the actor of that shape;
//! - on any error the destination actor is untouched (it holds a sentinel that no blob
//!   of this generator writes: non-default activations, odd constants);
//! - `view::ActorView::from_blob` agrees with `decode_into` (same error, or the same header
//!   and output bits with the body aligned, `BlobMisaligned` one byte off);
//! - on success the actor re-encodes to a blob whose body equals the input's body byte
//!   for byte (headers may differ only by padded varints, which postcard reads), and that
//!   blob decodes to the same header and values; the boxed actor computes the same bits.

use crate::input::{Input, rng};
use perch_core::Error;
use perch_core::blob::{self, CRC_LEN, Header, MAGIC, MAX_TASK_LEN, PREFIX_LEN, VERSION};
use perch_core::mlp::{Activation, Actor, Normalisation, Shape};
use perch_core::shipped::{self, SHIPPED_HIDDEN, boxed_zeroed};
use perch_core::view::{self, ActorView};
use rand_core::RngCore;
use std::cell::RefCell;

/// The harness's own CRC (the same CRC-32 as perch-core's, slice-by-16): sixteen bytes
/// per step, so resealing and restating the CRC check of a 490 kB blob stay cheap under
/// the fuzzer's per-comparison tracing.
pub(crate) const CRC32: crc::Crc<u32, crc::Table<16>> =
    crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);

/// Values generated at most for a shape read as four raw `u32`s (none of them shipped):
/// a body this long is complete up to about `4-40-40-1`, and a longer one is cut short,
/// so it must fail as truncated (or invalid) whatever its nominal length.
const MAX_ANY_SHAPE_VALUES: usize = 1 << 12;

/// The shortest and longest possible postcard header (`docs/blob-format.md`).
const HEADER_LEN: core::ops::RangeInclusive<usize> = 11..=77;

/// Overwrites the last four bytes with the CRC of the rest (when there is a CRC to
/// overwrite: prefix plus CRC at least), so a mutation reaches the parser behind it.
pub(crate) fn reseal(bytes: &mut [u8]) {
    if bytes.len() >= PREFIX_LEN + CRC_LEN {
        let (content, crc) = bytes.split_at_mut(bytes.len() - CRC_LEN);
        crc.copy_from_slice(&CRC32.checksum(content).to_le_bytes());
    }
}

/// Body bytes of `shape`, by the formula of `docs/blob-format.md` (in `u128`: no
/// overflow for `u32` dimensions).
fn body_bytes(shape: Shape, normalised: bool) -> u128 {
    let [o, h1, h2, a] = [shape.obs, shape.h1, shape.h2, shape.act].map(|d| d as u128);
    let norm = if normalised { 2 * o } else { 0 };
    4 * (norm + h1 * (o + 1) + h2 * (h1 + 1) + a * (h2 + 1) + 2 * a)
}

/// Whether an error is one a decoder may return (the others belong to the encoder or to
/// `decode_boxed`).
fn is_decode_error(e: &Error) -> bool {
    matches!(
        e,
        Error::BlobBadMagic
            | Error::BlobUnsupportedVersion { .. }
            | Error::BlobTruncated
            | Error::BlobTrailingBytes { .. }
            | Error::BlobBadCrc { .. }
            | Error::BlobLengthMismatch { .. }
            | Error::BlobMalformedHeader
            | Error::BlobInvalidShape { .. }
            | Error::BlobTaskTooLong { .. }
            | Error::BlobNonFinite { .. }
            | Error::BlobNonPositiveStd { .. }
            | Error::BlobUnsupportedDataType { .. }
            | Error::BlobDataTypeMismatch { .. }
    )
}

/// Errors raised by the value checks, after the shape is known.
fn is_value_error(e: &Error) -> bool {
    matches!(
        e,
        Error::BlobNonFinite { .. } | Error::BlobNonPositiveStd { .. }
    )
}

/// The checks every decoder makes before parsing the header, restated from the format
/// document: returns the error they must give, if any.
pub(crate) fn prefix_error(bytes: &[u8]) -> Option<Error> {
    if bytes.len() < MAGIC.len() {
        return Some(Error::BlobTruncated);
    }
    if bytes[..4] != MAGIC {
        return Some(Error::BlobBadMagic);
    }
    if bytes.len() < PREFIX_LEN {
        return Some(Error::BlobTruncated);
    }
    let found = u16::from_le_bytes([bytes[4], bytes[5]]);
    if found != VERSION && found != blob::VERSION_TYPED {
        return Some(Error::BlobUnsupportedVersion {
            found,
            supported: blob::NEWEST_VERSION,
        });
    }
    if bytes.len() < PREFIX_LEN + CRC_LEN {
        return Some(Error::BlobTruncated);
    }
    let (content, crc) = bytes.split_at(bytes.len() - CRC_LEN);
    let stored = u32::from_le_bytes(crc.try_into().unwrap());
    let computed = CRC32.checksum(content);
    if stored != computed {
        return Some(Error::BlobBadCrc { stored, computed });
    }
    // Version 2: the data-type byte (an int8 blob that passes the structure checks is
    // refused by the float readers as `BlobDataTypeMismatch`, checked in `int8_checks`).
    if found == blob::VERSION_TYPED {
        return match content.get(PREFIX_LEN) {
            None => Some(Error::BlobTruncated),
            Some(0 | 1) => None,
            Some(b) => Some(Error::BlobUnsupportedDataType { found: *b }),
        };
    }
    None
}

/// Asserts that a reader's answer `got` for `bytes` is the prefix check's error `want`.
/// A CRC mismatch may instead be told apart as a cut or extended blob: by the
/// unverified header's length, or as a header cut short in a short input.
pub(crate) fn assert_prefix_answer<T: core::fmt::Debug + PartialEq>(
    bytes: &[u8],
    want: Error,
    got: &Result<T, Error>,
) {
    // The same content sealed: what the checks behind the CRC say of it, which the
    // length answers must agree with.
    let sealed = || {
        let mut b = bytes.to_vec();
        reseal(&mut b);
        blob::decode_any_header(&b)
    };
    match (want, got) {
        (Error::BlobBadCrc { .. }, Err(Error::BlobLengthMismatch { len, described })) => {
            assert_eq!(*len, bytes.len());
            assert_ne!(described, len);
            assert!(*described >= PREFIX_LEN + HEADER_LEN.start() + CRC_LEN);
            let expected = if len < described {
                Error::BlobTruncated
            } else {
                Error::BlobTrailingBytes {
                    extra: len - described,
                }
            };
            assert_eq!(
                sealed().err(),
                Some(expected),
                "sealed, {len} of {described}"
            );
        }
        (Error::BlobBadCrc { .. }, Err(Error::BlobTruncated)) => {
            assert!(
                bytes.len() < PREFIX_LEN + 1 + HEADER_LEN.end() + CRC_LEN,
                "a CRC mismatch of {} bytes reported as a header cut short",
                bytes.len()
            );
            assert_eq!(sealed().err(), Some(Error::BlobTruncated), "sealed");
        }
        (want, got) => assert_eq!(*got, Err(want), "prefix check"),
    }
}

/// Checks `decode_header`'s answer for `bytes` against the format's rules; returns it.
fn checked_header(bytes: &[u8]) -> Result<Header, Error> {
    let result = blob::decode_header(bytes);
    match (prefix_error(bytes), &result) {
        (Some(want), got) => assert_prefix_answer(bytes, want, got),
        (None, Err(e)) => assert!(
            is_decode_error(e)
                && !matches!(
                    e,
                    Error::BlobBadMagic
                        | Error::BlobUnsupportedVersion { .. }
                        | Error::BlobBadCrc { .. }
                        | Error::BlobLengthMismatch { .. }
                ),
            "unexpected error {e:?} after the prefix checks passed"
        ),
        (None, Ok(h)) => {
            assert_eq!(h.data_type, blob::DataType::F32);
            assert!(h.version == VERSION || h.version == blob::VERSION_TYPED);
            // Version 2's data-type byte sits between the prefix and the header.
            let type_byte = usize::from(h.version == blob::VERSION_TYPED);
            assert!(h.meta.task.len() <= MAX_TASK_LEN);
            let s = h.shape;
            assert!(s.obs >= 1 && s.h1 >= 1 && s.h2 >= 1 && s.act >= 1, "{s}");
            let body = body_bytes(s, h.normalised);
            let header_len = ((bytes.len() - PREFIX_LEN - type_byte - CRC_LEN) as u128)
                .checked_sub(body)
                .expect("accepted a blob shorter than its body");
            assert!(
                HEADER_LEN.contains(&(header_len as usize)),
                "header of {header_len} bytes"
            );
        }
    }
    result
}

/// `decode_into` an actor of shape `OBS-H1-H2-ACT`: the same answer as the header, or a
/// shape mismatch; the actor untouched on error. On success, the actor's output for
/// [`PROBE`] (repeated to `OBS` values), then the actor is reset to the sentinel.
fn check_into<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    header: &Result<Header, Error>,
    actor: &mut Actor<OBS, H1, H2, ACT>,
    sentinel: &Actor<OBS, H1, H2, ACT>,
) -> Option<[f32; ACT]> {
    let shape = Actor::<OBS, H1, H2, ACT>::SHAPE;
    let got = blob::decode_into(bytes, actor);
    let mismatch = |found: Shape| Error::BlobShapeMismatch {
        expected: shape,
        found,
    };
    match (header, &got) {
        (Ok(h), _) if h.shape == shape => assert_eq!(got.as_ref(), Ok(h)),
        (Ok(h), _) => assert_eq!(got, Err(mismatch(h.shape))),
        (Err(e), Err(Error::BlobShapeMismatch { expected, found })) => {
            assert!(is_value_error(e), "{e:?} reported as a shape mismatch");
            assert_eq!(*expected, shape);
            assert_ne!(*found, shape);
        }
        (Err(e), _) => assert_eq!(got, Err(*e)),
    }
    match got {
        Ok(h) => {
            check_round_trip(bytes, &h, actor);
            let out = actor.forward(&core::array::from_fn(|i| PROBE[i % PROBE.len()]));
            check_view::<OBS, H1, H2, ACT>(bytes, Ok((&h, out)));
            actor.clone_from(sentinel);
            Some(out)
        }
        Err(e) => {
            assert!(*actor == *sentinel, "{shape} touched by a failed decode");
            check_view::<OBS, H1, H2, ACT>(bytes, Err(e));
            None
        }
    }
}

/// `view::ActorView::from_blob` of `bytes` placed at two addresses (the one that aligns
/// the body, and one byte past it): `decode_into`'s error when it failed; otherwise its
/// header and the decoded actor's bits for [`PROBE`] at the aligned placement, and
/// [`Error::BlobMisaligned`] naming the body's offset at the other.
fn check_view<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    decoded: Result<(&Header, [f32; ACT]), Error>,
) {
    let off = match &decoded {
        Ok((h, _)) => view::body_offset(h, bytes.len()).expect("a valid blob has a body"),
        Err(_) => 0,
    };
    let aligned = (4 - off % 4) % 4;
    for shift in [aligned, aligned + 1] {
        let mut words = vec![0u32; (bytes.len() + shift).div_ceil(4)];
        let store: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        let placed = &mut store[shift..shift + bytes.len()];
        placed.copy_from_slice(bytes);
        let got = ActorView::<OBS, H1, H2, ACT>::from_blob(placed);
        match (&decoded, got) {
            (Err(e), got) => assert_eq!(got.err(), Some(*e), "view error"),
            (Ok(_), Err(e)) => {
                assert_ne!(shift, aligned, "the aligned view failed: {e:?}");
                assert_eq!(e, Error::BlobMisaligned { body_offset: off });
            }
            (Ok((h, out)), Ok((v, vh))) => {
                assert_eq!(shift, aligned, "a misaligned body was viewed");
                assert_eq!(vh, **h);
                let probe = core::array::from_fn(|i| PROBE[i % PROBE.len()]);
                assert_eq!(
                    v.forward(&probe).map(f32::to_bits),
                    out.map(f32::to_bits),
                    "the view computes other bits than the decoded actor"
                );
            }
        }
    }
}

/// Re-encodes a decoded actor and checks the body bytes and the second decode.
fn check_round_trip<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    header: &Header,
    actor: &Actor<OBS, H1, H2, ACT>,
) {
    let shape = Actor::<OBS, H1, H2, ACT>::SHAPE;
    let mut again = vec![0u8; blob::max_encoded_len(shape)];
    let n = blob::encode_actor(actor, &header.meta, &mut again).expect("a decoded actor encodes");
    again.truncate(n);
    let body = body_bytes(shape, header.normalised) as usize + CRC_LEN;
    assert_eq!(
        again[again.len() - body..again.len() - CRC_LEN],
        bytes[bytes.len() - body..bytes.len() - CRC_LEN],
        "body bytes differ after a round trip"
    );
    assert!(n <= bytes.len(), "re-encoding grew the header");
    let mut back = boxed_zeroed::<OBS, H1, H2, ACT>();
    assert_eq!(blob::decode_into(&again, &mut *back).as_ref(), Ok(header));
    assert!(*back == *actor, "second decode differs");
}

/// For `decode_header` on raw bytes: the shapes compiled in here (beyond the shipped
/// ones through `decode_boxed`), so an accepted blob of a tiny shape is decoded too.
fn check_tiny_shapes(bytes: &[u8], header: &Result<Header, Error>) {
    fn one<const O: usize, const H1: usize, const H2: usize, const A: usize>(
        bytes: &[u8],
        header: &Result<Header, Error>,
    ) {
        let sentinel = sentinel::<O, H1, H2, A>();
        let mut actor = sentinel.clone();
        check_into(bytes, header, &mut *actor, &sentinel);
    }
    one::<2, 3, 3, 1>(bytes, header);
    one::<1, 1, 1, 1>(bytes, header);
    one::<4, 1, 1, 1>(bytes, header);
}

/// `shipped::decode_boxed::<4, 1>` against the header's answer; on success, the boxed
/// actor's output for a fixed observation, as bits.
fn check_boxed(bytes: &[u8], header: &Result<Header, Error>) -> Option<u32> {
    let got = shipped::decode_boxed::<4, 1>(bytes);
    match (header, got) {
        (Err(e), got) => {
            assert_eq!(got.err(), Some(*e));
            None
        }
        (Ok(h), Ok(actor)) => {
            assert!(shipped::shipped_shapes::<4, 1>().contains(&h.shape));
            assert_eq!(actor.shape(), h.shape);
            assert_eq!(actor.activations(), h.activations);
            Some(actor.forward(&PROBE)[0].to_bits())
        }
        (Ok(h), Err(e)) => {
            assert!(!shipped::shipped_shapes::<4, 1>().contains(&h.shape));
            assert_eq!(
                e,
                Error::BlobUnshippedShape {
                    found: h.shape,
                    shipped: shipped::shipped_shapes::<4, 1>(),
                }
            );
            None
        }
    }
}

/// The observation the decoded actors are compared on.
const PROBE: [f32; 4] = [0.25, -0.5, 1.0, -0.125];

/// An actor no blob of [`blob_decode`]'s generator equals: activations `[Tanh, Identity,
/// Tanh]`, normalisation present, constants the generator never writes.
fn sentinel<const O: usize, const H1: usize, const H2: usize, const A: usize>()
-> Box<Actor<O, H1, H2, A>> {
    let mut a = boxed_zeroed::<O, H1, H2, A>();
    a.activations = [Activation::Tanh, Activation::Identity, Activation::Tanh];
    a.normalisation = Some(Normalisation {
        mean: [1.75; O],
        std: [3.5; O],
    });
    a.layer1.weights.as_flattened_mut().fill(1.375);
    a.layer2.weights.as_flattened_mut().fill(-1.625);
    a.layer3.weights.as_flattened_mut().fill(1.875);
    a.layer1.bias.fill(-1.125);
    a.layer2.bias.fill(1.25);
    a.layer3.bias.fill(-1.5);
    a.action_scale = [7.0; A];
    a.action_offset = [-9.0; A];
    a
}

/// Decodes raw bytes with `decode_header`; the first input byte's bit 0 asks for the
/// CRC to be repaired first.
pub fn blob_header(data: &[u8]) {
    let (flags, rest) = data.split_first().unwrap_or((&0, &[]));
    let mut bytes = rest.to_vec();
    if flags & 1 == 1 {
        reseal(&mut bytes);
    }
    let header = checked_header(&bytes);
    check_tiny_shapes(&bytes, &header);
    check_boxed(&bytes, &header);
}

/// One destination per shipped size, with the sentinel it must keep on error.
struct Dest<const H1: usize, const H2: usize> {
    actor: Box<Actor<4, H1, H2, 1>>,
    sentinel: Box<Actor<4, H1, H2, 1>>,
}

impl<const H1: usize, const H2: usize> Dest<H1, H2> {
    fn new() -> Self {
        let sentinel = sentinel::<4, H1, H2, 1>();
        Self {
            actor: sentinel.clone(),
            sentinel,
        }
    }

    /// Decodes `bytes`; on success the actor's output for [`PROBE`] as bits. A blob
    /// over [`BIG_BLOB`] bytes is decoded only into its own size and the smallest one,
    /// a shorter one into the 400-300 and 256-256 sizes (other than its own) only when
    /// `large` (the plan's flag bit 5): checking that a failed decode left them
    /// untouched compares 490 or 270 kB, more than the rest of such an execution.
    fn check(
        &mut self,
        bytes: &[u8],
        header: &Result<Header, Error>,
        own: Shape,
        large: bool,
    ) -> Option<u32> {
        let shape = Actor::<4, H1, H2, 1>::SHAPE;
        let skip = bytes.len() > BIG_BLOB || (H1 >= 256 && !large);
        if skip && shape != own && (H1, H2) != (16, 16) {
            return None;
        }
        check_into(bytes, header, &mut *self.actor, &self.sentinel).map(|a| a[0].to_bits())
    }
}

/// Blobs longer than this (the 32-32 size and up) skip the mismatching sizes but the
/// smallest: every decode checks the CRC of the whole blob first, which dominates the
/// time. The mismatch into every size is checked on the shorter blobs (16-16, its near
/// misses, small raw shapes).
const BIG_BLOB: usize = 1 << 12;

/// Every shipped size (the list is checked against [`SHIPPED_HIDDEN`]).
struct Dests {
    d400: Dest<400, 300>,
    d256: Dest<256, 256>,
    d64: Dest<64, 64>,
    d32: Dest<32, 32>,
    d16: Dest<16, 16>,
}

thread_local! {
    static DESTS: RefCell<Option<Dests>> = const { RefCell::new(None) };
}

/// How [`blob_decode`] assembles a blob from its input.
struct Plan {
    shape: [u32; 4],
    /// The shape is four raw `u32`s: at most [`MAX_ANY_SHAPE_VALUES`] body values.
    any_shape: bool,
    normalised_byte: u8,
    activations: [u8; 3],
    pad_varints: bool,
    reseal_after_edits: bool,
}

impl Plan {
    fn read(input: &mut Input<'_>) -> Self {
        let select = input.u8();
        // Bits: 0 normalised, 1 activations, 2 reseal after edits, 3 normalisation byte,
        // 4 padded varints, 5 decode a short blob into the large sizes (`blob_decode`).
        let flags = input.u8();
        let shipped = |i: u8| SHIPPED_HIDDEN[usize::from(i) % SHIPPED_HIDDEN.len()];
        // The two large sizes (490 and 270 kB blobs, every decode CRC-checks all of
        // them) are picked by one selector value each, and their near misses by one
        // each: the fuzzer still reaches them, without them taking most of the
        // executions (the values are not 0x00 or 0xff, which mutations write often).
        let shape = match select {
            // 64-64, 32-32, 16-16 in proportions 1 : 2 : 5 (18, 5 and 1.5 kB blobs).
            0..=199 => {
                let (h1, h2) = shipped(match select % 8 {
                    0 => 2,
                    1 | 2 => 3,
                    _ => 4,
                });
                [4, h1 as u32, h2 as u32, 1]
            }
            // 400-300, 256-256.
            200 | 201 => {
                let (h1, h2) = shipped(select - 200);
                [4, h1 as u32, h2 as u32, 1]
            }
            // A near miss: shipped hidden widths, other observation/action sizes.
            202..=219 => {
                let b = input.u8();
                let (h1, h2) = match select {
                    202 | 203 => shipped(select - 202),
                    _ => shipped(2 + (b >> 3) % 3),
                };
                [
                    3 + u32::from(b % 3),
                    h1 as u32,
                    h2 as u32,
                    1 + u32::from((b >> 2) & 1),
                ]
            }
            220..=237 => [4, u32::from(input.u8() % 40), u32::from(input.u8() % 40), 1],
            238..=255 => [input.u32(), input.u32(), input.u32(), input.u32()],
        };
        let activations = if flags & 2 == 2 {
            input.bytes::<3>().map(|b| b % 4)
        } else {
            [1, 1, 2]
        };
        let normalised_byte = if flags & 8 == 8 {
            input.u8() % 3
        } else {
            flags & 1
        };
        Self {
            shape,
            any_shape: select >= 238,
            normalised_byte,
            activations,
            pad_varints: flags & 16 == 16,
            reseal_after_edits: flags & 4 == 4,
        }
    }

    fn varint(&self, out: &mut Vec<u8>, mut v: u64) {
        loop {
            let low = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                if self.pad_varints && out.len() < PREFIX_LEN + 10 {
                    // A padded form postcard also reads: `81 00` for 1.
                    out.extend_from_slice(&[low | 0x80, 0]);
                } else {
                    out.push(low);
                }
                return;
            }
            out.push(low | 0x80);
        }
    }

    /// The blob: prefix, header, body values from a seeded stream plus patches, CRC,
    /// then byte-level edits.
    fn build(&self, input: &mut Input<'_>) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        for d in self.shape {
            self.varint(&mut out, u64::from(d));
        }
        for a in self.activations {
            self.varint(&mut out, u64::from(a));
        }
        out.push(self.normalised_byte);
        let task = input.slice(MAX_TASK_LEN + 4);
        self.varint(&mut out, task.len() as u64);
        out.extend_from_slice(task);
        let (seed, steps) = (input.u64(), input.u64());
        self.varint(&mut out, seed);
        self.varint(&mut out, steps);

        let [obs, h1, h2, act] = self.shape.map(|d| d as usize);
        let shape = Shape::new(obs, h1, h2, act);
        // Huge shapes get a short body (they must fail as truncated or invalid), and so
        // do raw shapes beyond MAX_ANY_SHAPE_VALUES (the shipped ones and their near
        // misses get their whole body, 122,412 values for 400-300).
        let max = if self.any_shape {
            MAX_ANY_SHAPE_VALUES
        } else {
            1 << 18
        };
        let values = (body_bytes(shape, self.normalised_byte == 1) / 4).min(max as u128) as usize;
        let std = if self.normalised_byte == 1 {
            obs..2 * obs
        } else {
            0..0
        };
        let mut rng = rng(input.u64());
        out.reserve(4 * values + CRC_LEN + 64);
        let body_start = out.len();
        for i in 0..values {
            let unit = (rng.next_u32() >> 8) as f32 / (1 << 24) as f32; // [0, 1)
            let v = if std.contains(&i) {
                0.5 + unit
            } else {
                2.0 * unit - 1.0
            };
            out.extend_from_slice(&v.to_le_bytes());
        }
        for _ in 0..input.u8() % 8 {
            let k = input.u32() as usize % values.max(1);
            let v = input.f32();
            if let Some(dst) = out.get_mut(body_start + 4 * k..body_start + 4 * k + 4) {
                dst.copy_from_slice(&v.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0; CRC_LEN]);
        reseal(&mut out);
        edit(&mut out, input);
        if self.reseal_after_edits {
            reseal(&mut out);
        }
        out
    }
}

/// Up to three byte-level edits read from the input: a truncation, appended bytes, a bit
/// flip or a byte overwrite.
pub(crate) fn edit(out: &mut Vec<u8>, input: &mut Input<'_>) {
    for _ in 0..input.u8() % 4 {
        let len = out.len();
        match input.u8() % 4 {
            0 => out.truncate(len - usize::from(input.u16()) % (len + 1)),
            1 => out.extend_from_slice(input.slice(16)),
            2 if len > 0 => out[input.u32() as usize % len] ^= 1 << (input.u8() % 8),
            3 if len > 0 => out[input.u32() as usize % len] = input.u8(),
            _ => {}
        }
    }
}

/// The blob [`blob_decode`] makes of `data`, and the shape its header was written with.
fn assemble(data: &[u8]) -> (Vec<u8>, Shape) {
    let mut input = Input::new(data);
    let plan = Plan::read(&mut input);
    let [obs, h1, h2, act] = plan.shape.map(|d| d as usize);
    (plan.build(&mut input), Shape::new(obs, h1, h2, act))
}

/// Assembles a blob from the input (a shipped size, a near miss or any shape; valid or
/// patched values; edits before or after the CRC) and decodes it into every shipped size.
pub fn blob_decode(data: &[u8]) {
    let (bytes, own) = assemble(data);
    let large = data.get(1).is_some_and(|flags| flags & 32 == 32);
    let header = checked_header(&bytes);
    let boxed = check_boxed(&bytes, &header);
    DESTS.with(|cell| {
        let mut cell = cell.borrow_mut();
        let d = cell.get_or_insert_with(|| Dests {
            d400: Dest::new(),
            d256: Dest::new(),
            d64: Dest::new(),
            d32: Dest::new(),
            d16: Dest::new(),
        });
        let outputs = [
            d.d400.check(&bytes, &header, own, large),
            d.d256.check(&bytes, &header, own, large),
            d.d64.check(&bytes, &header, own, large),
            d.d32.check(&bytes, &header, own, large),
            d.d16.check(&bytes, &header, own, large),
        ];
        let decoded: Vec<u32> = outputs.into_iter().flatten().collect();
        assert!(decoded.len() <= 1, "one blob decoded into two sizes");
        // decode_boxed and decode_into compute the same bits.
        assert_eq!(decoded.first().copied(), boxed);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_destinations_are_the_shipped_sizes() {
        let ours = [(400, 300), (256, 256), (64, 64), (32, 32), (16, 16)];
        assert_eq!(ours, SHIPPED_HIDDEN);
    }

    /// An input for [`blob_decode`] that must decode: shipped size `select`, no patches,
    /// no edits.
    fn clean(select: u8, flags: u8) -> Vec<u8> {
        let mut v = vec![select, flags];
        v.push(4); // task length
        v.extend_from_slice(b"test");
        v.extend_from_slice(&[0; 8 + 8 + 8]); // seed, steps, body seed
        v.extend_from_slice(&[0, 0]); // no patches, no edits
        v
    }

    #[test]
    fn clean_blobs_of_every_shipped_size_decode() {
        for (size, select) in [200, 201, 0, 1, 3u8].into_iter().enumerate() {
            for flags in [0, 1, 1 | 16] {
                // Selectors 200, 201, 0, 1, 3 pick 400-300, 256-256, 64-64, 32-32, 16-16.
                let data = clean(select, flags);
                let h = blob::decode_header(&assemble(&data).0).unwrap();
                let (h1, h2) = SHIPPED_HIDDEN[size];
                assert_eq!(h.shape, Shape::new(4, h1, h2, 1));
                assert_eq!(
                    (h.normalised, h.meta.task.as_str()),
                    (flags & 1 == 1, "test")
                );
                blob_decode(&data);
            }
        }
    }

    #[test]
    fn a_patched_nan_is_caught() {
        let mut data = clean(3, 1);
        let n = data.len();
        data[n - 2] = 1; // one patch
        data.splice(n - 1..n - 1, [0, 0, 0, 0, 16]); // value 0 := NaN
        assert_eq!(
            blob::decode_header(&assemble(&data).0),
            Err(Error::BlobNonFinite {
                field: blob::Field::NormMean,
                index: 0
            })
        );
        blob_decode(&data);
    }
}
