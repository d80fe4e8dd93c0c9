//! perch-core actors as [`Policy`]s, and building a [`ControlLoop`] straight from a blob.
//!
//! An [`Actor`] (and an int8 [`QActor`]) is a policy as it stands: [`Policy::act`] is
//! [`Actor::forward`], so the
//! loop's actions are bit for bit the actor's (perch-core's numerical contract makes them
//! the same on the host and on a Cortex-M4F). The actor is never moved or copied here:
//! [`decode_loop`] fills a caller-provided actor in place (a `static`, a `Box`, a local
//! in a big enough stack) and the loop borrows it, so a 490 KB paper actor never passes
//! through a small stack.
//!
//! An int8 blob runs in place too ([`task_qview_loop`]: perch-core's [`QActorView`], its
//! derived constants in a caller's [`QTables`]).
//!
//! Invariant: on any decode error the caller's actor is untouched (perch-core's
//! [`perch_core::blob::decode_into`] guarantees it) and no loop is built.

use crate::control::{ControlLoop, LoopConfig};
use crate::error::Error;
use crate::plant::Policy;
use perch_core::blob::{self, Header};
use perch_core::mlp::Actor;
use perch_core::quant::{QActor, QActorView, QTables};
use perch_core::view::ActorView;
use perch_tasks::Task;

impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> Policy<OBS, ACT>
    for Actor<OBS, H1, H2, ACT>
{
    #[inline]
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward(obs)
    }
}

/// The int8 actor: [`Policy::act`] is [`QActor::forward`] (integer inference, the same
/// bits on the host and on a Cortex-M4 with its `SMLAD` kernel).
impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> Policy<OBS, ACT>
    for QActor<OBS, H1, H2, ACT>
{
    #[inline]
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward(obs)
    }
}

/// A view over a blob's bytes ([`ActorView`]) is a policy as it stands too:
/// [`Policy::act`] is [`ActorView::forward`], the same bits as the decoded [`Actor`].
impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> Policy<OBS, ACT>
    for ActorView<'_, OBS, H1, H2, ACT>
{
    #[inline]
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward(obs)
    }
}

/// An int8 view over a blob's bytes ([`QActorView`]): [`Policy::act`] is
/// [`QActorView::forward`], the same bits as the decoded [`QActor`].
impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> Policy<OBS, ACT>
    for QActorView<'_, OBS, H1, H2, ACT>
{
    #[inline]
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward(obs)
    }
}

/// Any of perch-core's shipped host actors (decoded by `perch_core::shipped`).
#[cfg(feature = "std")]
impl<const OBS: usize, const ACT: usize> Policy<OBS, ACT>
    for dyn perch_core::shipped::ShippedActor<OBS, ACT>
{
    #[inline]
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward(obs)
    }
}

/// A boxed policy is the policy it holds (e.g. `Box<dyn ShippedActor<..>>`).
#[cfg(feature = "std")]
impl<const OBS: usize, const ACT: usize, P: Policy<OBS, ACT> + ?Sized> Policy<OBS, ACT>
    for std::boxed::Box<P>
{
    #[inline]
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        (**self).act(obs)
    }
}

/// Decodes `bytes` into `actor` in place and builds a loop that borrows it.
///
/// The configuration is checked first, so a bad `config` leaves `actor` untouched too.
/// Returns the loop and the blob's header (task name, seed, training steps).
///
/// # Errors
/// [`Error::Blob`] with perch-core's reason (bad magic, CRC, shape mismatch naming both
/// shapes, non-finite value, ...), or a `Config…` error for `config`.
pub fn decode_loop<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    actor: &'a mut Actor<OBS, H1, H2, ACT>,
    config: LoopConfig<OBS, ACT>,
) -> Result<(ControlLoop<&'a Actor<OBS, H1, H2, ACT>, OBS, ACT>, Header), Error> {
    // Validate the configuration before touching the actor.
    ControlLoop::new(Unit, config)?;
    let header = blob::decode_into(bytes, actor)?;
    let control = ControlLoop::new(&*actor, config)?;
    Ok((control, header))
}

/// Validates `bytes` once and builds a loop running the actor in place from them
/// ([`ActorView::from_blob`]: no weight is copied, so a blob in flash costs no RAM).
///
/// # Errors
/// A `Config…` error for `config` (checked first), or [`Error::Blob`] with perch-core's
/// reason, [`perch_core::Error::BlobMisaligned`] included.
pub fn view_loop<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &'a [u8],
    config: LoopConfig<OBS, ACT>,
) -> Result<
    (
        ControlLoop<ActorView<'a, OBS, H1, H2, ACT>, OBS, ACT>,
        Header,
    ),
    Error,
> {
    ControlLoop::new(Unit, config)?;
    let (view, header) = ActorView::from_blob(bytes)?;
    let control = ControlLoop::new(view, config)?;
    Ok((control, header))
}

/// [`view_loop`] with `task`'s loop configuration ([`crate::loop_config`]) for a clock of
/// `clock_hz` ticks per second: the period is the task's control period in those ticks.
/// The firmware, the board example and the C interface all build their loop here.
///
/// # Errors
/// [`Error::ConfigClockRate`] if the period overflows `u64`, the errors of
/// [`crate::loop_config`] (a zero period for a clock too slow, a shape that is not the
/// task's) and of [`view_loop`].
pub fn task_view_loop<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    task: Task,
    bytes: &'a [u8],
    clock_hz: u64,
) -> Result<
    (
        ControlLoop<ActorView<'a, OBS, H1, H2, ACT>, OBS, ACT>,
        Header,
    ),
    Error,
> {
    view_loop(bytes, task_config(task, clock_hz)?)
}

/// [`task_view_loop`] for an int8 blob: validates `bytes` once, fills `tables` with the
/// view's derived constants and builds `task`'s loop running the int8 actor in place
/// ([`QActorView::from_blob`]: no weight is copied).
///
/// # Errors
/// As [`task_view_loop`] (a float blob is [`perch_core::Error::BlobDataTypeMismatch`]);
/// on error `tables` is untouched.
pub fn task_qview_loop<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    task: Task,
    bytes: &'a [u8],
    tables: &'a mut QTables<OBS, H1, H2>,
    clock_hz: u64,
) -> Result<
    (
        ControlLoop<QActorView<'a, OBS, H1, H2, ACT>, OBS, ACT>,
        Header,
    ),
    Error,
> {
    let config = task_config(task, clock_hz)?;
    ControlLoop::new(Unit, config)?;
    let (view, header) = QActorView::from_blob(bytes, tables)?;
    let control = ControlLoop::new(view, config)?;
    Ok((control, header))
}

/// `task`'s loop configuration for a clock of `clock_hz` ticks per second.
fn task_config<const OBS: usize, const ACT: usize>(
    task: Task,
    clock_hz: u64,
) -> Result<LoopConfig<OBS, ACT>, Error> {
    let period = clock_hz
        .checked_mul(task.spec().control_period_us)
        .ok_or(Error::ConfigClockRate { hz: clock_hz })?
        / 1_000_000;
    crate::loop_config(task, period)
}

/// A policy that is never run: lets [`decode_loop`] check a configuration up front.
struct Unit;

impl<const OBS: usize, const ACT: usize> Policy<OBS, ACT> for Unit {
    fn act(&self, _obs: &[f32; OBS]) -> [f32; ACT] {
        [0.0; ACT]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::blob::{Meta, encode_actor, max_encoded_len};
    use std::vec;

    type Small = Actor<2, 3, 3, 1>;

    fn small() -> Small {
        let mut a = Small::zeroed();
        a.layer1.weights = [[1.0, -0.5], [0.25, 0.75], [-1.0, 0.5]];
        a.layer2.weights = [[0.5, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 1.0, -1.0]];
        a.layer3.weights = [[0.5, -0.25, 1.0]];
        a.action_scale = [3.0];
        a
    }

    fn blob_of(a: &Small) -> std::vec::Vec<u8> {
        let meta = Meta::new("test", 7, 0).unwrap();
        let mut buf = vec![0u8; max_encoded_len(Small::SHAPE)];
        let n = encode_actor(a, &meta, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    #[test]
    fn the_actor_policy_is_its_forward_pass() {
        let a = small();
        for obs in [[0.5, -1.0], [2.0, 0.25], [-3.0, 7.0]] {
            let want = a.forward(&obs);
            assert_eq!(Policy::act(&a, &obs), want);
            assert_eq!(Policy::act(&&a, &obs), want);
        }
    }

    #[test]
    fn decode_loop_fills_the_actor_and_runs_it() {
        let src = small();
        let bytes = blob_of(&src);
        let mut dst = Small::zeroed();
        let (control, header) =
            decode_loop(&bytes, &mut dst, LoopConfig::new(10, [-3.0], [3.0])).expect("valid blob");
        assert_eq!(header.meta.seed, 7);
        assert_eq!(
            control.policy().act(&[0.5, -1.0]),
            src.forward(&[0.5, -1.0])
        );
        assert_eq!(**control.policy(), src);
    }

    #[test]
    fn view_loop_runs_the_blob_in_place_as_decode_loop_runs_its_copy() {
        let bytes = blob_of(&small());
        let header = blob::decode_header(&bytes).unwrap();
        let off = perch_core::view::body_offset(&header, bytes.len()).unwrap();
        let config = LoopConfig::new(10, [-3.0], [3.0]);
        let mut dst = Small::zeroed();
        let (decoded, _) = decode_loop(&bytes, &mut dst, config).unwrap();
        for shift in 0..4 {
            let mut words = vec![0u32; bytes.len().div_ceil(4) + 1];
            let store: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
            store[shift..shift + bytes.len()].copy_from_slice(&bytes);
            let here = &store[shift..shift + bytes.len()];
            match view_loop::<2, 3, 3, 1>(here, config) {
                Ok((control, h)) => {
                    assert_eq!((shift + off) % 4, 0);
                    assert_eq!(h, header);
                    for obs in [[0.5, -1.0], [2.0, 0.25], [-3.0, 7.0]] {
                        assert_eq!(
                            control.policy().act(&obs).map(f32::to_bits),
                            decoded.policy().act(&obs).map(f32::to_bits)
                        );
                    }
                }
                Err(e) => assert_eq!(
                    e,
                    Error::Blob(perch_core::Error::BlobMisaligned { body_offset: off })
                ),
            }
        }
        let e = view_loop::<2, 3, 3, 1>(&bytes, LoopConfig::new(0, [-3.0], [3.0])).err();
        assert_eq!(e, Some(Error::ConfigZeroPeriod));
    }

    #[test]
    fn decode_errors_leave_the_actor_untouched() {
        let bytes = blob_of(&small());
        // Wrong shape.
        let mut other = Actor::<2, 4, 3, 1>::zeroed();
        other.layer2.bias[1] = 9.0;
        let before = other.clone();
        let e = decode_loop(&bytes, &mut other, LoopConfig::new(10, [-3.0], [3.0])).err();
        assert!(matches!(
            e,
            Some(Error::Blob(perch_core::Error::BlobShapeMismatch { .. }))
        ));
        assert_eq!(other, before);
        // Corrupted byte.
        let mut bad = bytes.clone();
        bad[20] ^= 1;
        let mut dst = Small::zeroed();
        let e = decode_loop(&bad, &mut dst, LoopConfig::new(10, [-3.0], [3.0])).err();
        assert!(matches!(
            e,
            Some(Error::Blob(perch_core::Error::BlobBadCrc { .. }))
        ));
        assert_eq!(dst, Small::zeroed());
        // Bad configuration: checked before the actor is written.
        let e = decode_loop(&bytes, &mut dst, LoopConfig::new(0, [-3.0], [3.0])).err();
        assert_eq!(e, Some(Error::ConfigZeroPeriod));
        assert_eq!(dst, Small::zeroed());
    }

    #[test]
    fn the_int8_view_loop_runs_an_int8_blob_in_place_and_refuses_the_other_data_type() {
        use perch_core::quant::{Calibration, quantize};
        type P = Actor<4, 16, 16, 1>;
        let mut a = P::zeroed();
        for (j, row) in a.layer1.weights.iter_mut().enumerate() {
            *row = [0.25, -0.5, 0.75, 1.0].map(|v| v * (j as f32 - 7.5) / 8.0);
        }
        for (j, row) in a.layer2.weights.iter_mut().enumerate() {
            row[j] = 1.0;
        }
        a.layer3.weights[0] = core::array::from_fn(|i| if i % 2 == 0 { 0.5 } else { -0.5 });
        a.action_scale = [3.0];
        let mut cal = Calibration::new();
        for k in 0..50 {
            let t = k as f32 / 25.0 - 1.0;
            cal.observe(&a, &[t, -t, 0.5 * t, 0.25]);
        }
        let mut q = QActor::<4, 16, 16, 1>::zeroed();
        quantize(&a, &cal, &mut q).unwrap();
        let meta = Meta::new("inverted-pendulum", 1, 2).unwrap();
        let mut buf = vec![0u8; blob::int8::max_encoded_len(P::SHAPE)];
        let n = blob::int8::encode_actor(&q, &meta, &mut buf).unwrap();
        let bytes = &buf[..n];
        let off = blob::int8::body_offset(&blob::int8::decode_header(bytes).unwrap(), n).unwrap();
        let shift = (4 - off % 4) % 4;
        let mut words = vec![0u32; (n + shift).div_ceil(4)];
        let store: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        store[shift..shift + n].copy_from_slice(bytes);
        let here = &store[shift..shift + n];
        let task = Task::InvertedPendulum;
        let mut tables = QTables::new();
        let (control, header) = task_qview_loop::<4, 16, 16, 1>(task, here, &mut tables, 1_000_000)
            .expect("an aligned int8 blob");
        assert_eq!(header.data_type, blob::DataType::Int8);
        for obs in [[0.1, -0.2, 0.3, 0.0], [1.0, 1.0, -1.0, 0.5]] {
            assert_eq!(
                control.policy().act(&obs).map(f32::to_bits),
                q.forward(&obs).map(f32::to_bits)
            );
        }
        // The int8 blob to the float view, and a float blob to the int8 view.
        let e = task_view_loop::<4, 16, 16, 1>(task, here, 1_000_000).err();
        assert_eq!(
            e,
            Some(Error::Blob(perch_core::Error::BlobDataTypeMismatch {
                expected: blob::DataType::F32,
                found: blob::DataType::Int8
            }))
        );
        let mut fbuf = vec![0u8; max_encoded_len(P::SHAPE)];
        let fnum = encode_actor(&a, &meta, &mut fbuf).unwrap();
        let mut fresh = QTables::new();
        let e = task_qview_loop::<4, 16, 16, 1>(task, &fbuf[..fnum], &mut fresh, 1_000_000).err();
        assert_eq!(
            e,
            Some(Error::Blob(perch_core::Error::BlobDataTypeMismatch {
                expected: blob::DataType::Int8,
                found: blob::DataType::F32
            }))
        );
        assert_eq!(fresh, QTables::new());
    }
}
