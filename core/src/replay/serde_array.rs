//! serde for `[f32; N]` at any `N` (serde's own impls stop at 32): a tuple of `N`
//! floats, the same shape serde uses for short arrays. Used with `#[serde(with)]`.

use core::fmt;
use core::marker::PhantomData;
use serde::de::{Error as _, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserializer, Serializer};

/// Serialises `array` as a tuple of `N` `f32`s.
pub(crate) fn serialize<S: Serializer, const N: usize>(
    array: &[f32; N],
    serializer: S,
) -> Result<S::Ok, S::Error> {
    let mut tuple = serializer.serialize_tuple(N)?;
    for x in array {
        tuple.serialize_element(x)?;
    }
    tuple.end()
}

struct ArrayVisitor<const N: usize>(PhantomData<[f32; N]>);

impl<'de, const N: usize> Visitor<'de> for ArrayVisitor<N> {
    type Value = [f32; N];

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an array of {N} f32")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f32; N], A::Error> {
        let mut array = [0.0; N];
        for (i, x) in array.iter_mut().enumerate() {
            *x = seq
                .next_element()?
                .ok_or_else(|| A::Error::invalid_length(i, &self))?;
        }
        Ok(array)
    }
}

/// Deserialises a tuple of `N` `f32`s.
pub(crate) fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
    deserializer: D,
) -> Result<[f32; N], D::Error> {
    deserializer.deserialize_tuple(N, ArrayVisitor::<N>(PhantomData))
}
