//! The encoders' bytes do not drift: each blob committed with the firmware decodes and
//! encodes again to the same bytes, float and int8.

use perch_core::blob::{self, DataType, int8};
use perch_core::mlp::{Actor, Shape};
use perch_core::quant::QActor;

/// Decodes `bytes` as a `Actor<OBS, H1, H2, ACT>` and encodes it again.
fn f32_again<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
) -> Vec<u8> {
    let mut actor = Box::new(Actor::<OBS, H1, H2, ACT>::zeroed());
    let header = blob::decode_into(bytes, &mut actor).expect("decodes");
    let mut out = vec![0u8; bytes.len() + 64];
    let n = blob::encode_actor(&actor, &header.meta, &mut out).expect("encodes");
    out.truncate(n);
    out
}

/// Decodes `bytes` as a `QActor<OBS, H1, H2, ACT>` and encodes it again.
fn int8_again<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
) -> Vec<u8> {
    let mut actor = Box::new(QActor::<OBS, H1, H2, ACT>::zeroed());
    let header = int8::decode_into(bytes, &mut actor).expect("decodes");
    let mut out = vec![0u8; bytes.len() + 64];
    let n = int8::encode_actor(&actor, &header.meta, &mut out).expect("encodes");
    out.truncate(n);
    out
}

#[test]
fn committed_blobs_encode_again_to_the_same_bytes() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/firmware/data");
    for path in [
        "policy.blob",
        "inverted-double-pendulum/policy.blob",
        "inverted-pendulum-int8/policy.blob",
    ] {
        let bytes = std::fs::read(format!("{root}/{path}")).expect("committed blob");
        let header = blob::decode_any_header(&bytes).expect("valid");
        let shape = header.shape;
        let again = match (header.data_type, shape) {
            (DataType::F32, s) if s == Shape::new(4, 64, 64, 1) => {
                f32_again::<4, 64, 64, 1>(&bytes)
            }
            (DataType::F32, s) if s == Shape::new(9, 64, 64, 1) => {
                f32_again::<9, 64, 64, 1>(&bytes)
            }
            (DataType::Int8, s) if s == Shape::new(4, 64, 64, 1) => {
                int8_again::<4, 64, 64, 1>(&bytes)
            }
            other => panic!("{path}: no case for {other:?}"),
        };
        assert!(again == bytes, "{path} ({shape:?}) encodes to other bytes");
    }
}
