//! The C functions called from Rust as a C program calls them: the same actions as
//! perch-deploy's loop over the decoded actor, bit for bit, for every compiled shape of
//! every task; and every kind of bad input answered with its status, the action left at
//! the safe value, never a panic.

use core::ffi::c_void;
use perch_capi::*;
use perch_core::blob::{Meta, encode_actor, max_encoded_len};
use perch_core::mlp::{Actor, Normalisation};
use perch_core::shipped::boxed_zeroed;
use perch_deploy::plant::PlantFailure;
use perch_deploy::{Clock, ControlLoop, Plant};
use perch_tasks::Task;
use std::ptr;

/// A C clock: one tick further per reading of the `u64` behind `ctx`.
unsafe extern "C" fn counter(ctx: *mut c_void) -> u64 {
    let t = ctx.cast::<u64>();
    // SAFETY: every test passes a live `u64` as the context.
    unsafe {
        *t += 1;
        *t
    }
}

/// A zeroed controller on the heap (as a C `static` starts).
fn controller() -> Box<PerchController> {
    Box::new(PerchController {
        magic: 0,
        reserved: 0,
        storage: [0; PERCH_CONTROLLER_WORDS],
    })
}

/// `bytes` in 4-aligned storage, placed so that the body is aligned (`misalign` = 0) or
/// `misalign` bytes past that; returns the storage and the blob's start in bytes.
fn placed(bytes: &[u8], misalign: usize) -> (Vec<u32>, usize) {
    let mut off = 0usize;
    // SAFETY: valid pointers to live values.
    let s = unsafe { perch_blob_body_offset(bytes.as_ptr(), bytes.len(), &mut off) };
    let shift = if s == PerchStatus::Ok {
        (4 - off % 4) % 4 + misalign
    } else {
        misalign
    };
    let mut words = vec![0u32; (bytes.len() + shift).div_ceil(4) + 1];
    bytemuck::cast_slice_mut::<u32, u8>(&mut words)[shift..shift + bytes.len()]
        .copy_from_slice(bytes);
    (words, shift)
}

/// Initialises `ctrl` from `bytes` placed as [`placed`] says; the storage must outlive it.
fn init(
    ctrl: &mut PerchController,
    store: &(Vec<u32>, usize),
    len: usize,
    period: u64,
    clock: &mut u64,
) -> PerchStatus {
    let base = bytemuck::cast_slice::<u32, u8>(&store.0);
    // SAFETY: the storage lives as long as the controller in every test.
    unsafe {
        perch_init(
            ctrl,
            base[store.1..].as_ptr(),
            len,
            period,
            Some(counter),
            ptr::from_mut(clock).cast(),
        )
    }
}

fn fill<const O: usize, const A: usize, const B: usize, const C: usize>(
    a: &mut Actor<O, A, B, C>,
    salt: u32,
) {
    let mut k = salt;
    let mut next = || {
        k = k.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        ((k >> 8) as f32 / 16_777_216.0 - 0.5) * 0.6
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
    {
        *w = next();
    }
    a.normalisation = Some(Normalisation {
        mean: core::array::from_fn(|_| next()),
        std: core::array::from_fn(|_| 0.5 + next().abs()),
    });
}

fn blob_of<const O: usize, const A: usize, const B: usize, const C: usize>(
    a: &Actor<O, A, B, C>,
    task: &str,
) -> Vec<u8> {
    let meta = Meta::new(task, 1, 2).unwrap();
    let mut buf = vec![0u8; max_encoded_len(Actor::<O, A, B, C>::SHAPE)];
    let n = encode_actor(a, &meta, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

struct Replay<const OBS: usize>(std::vec::IntoIter<[f32; OBS]>);

impl<const OBS: usize, const ACT: usize> Plant<OBS, ACT> for Replay<OBS> {
    fn read(&mut self) -> Result<[f32; OBS], PlantFailure> {
        self.0.next().ok_or(PlantFailure)
    }
    fn write(&mut self, _: &[f32; ACT]) -> Result<(), PlantFailure> {
        Ok(())
    }
}

struct Count(u64);

impl Clock for Count {
    fn now(&mut self) -> u64 {
        self.0 += 1;
        self.0
    }
}

/// Observations for `task`: pseudo-random ones inside the guard, then a NaN, an
/// infinity and one beyond the bounds.
fn observations<const OBS: usize>(task: Task, n: usize) -> Vec<[f32; OBS]> {
    let g = &task.spec().guard;
    let mut state = 0x1234_5678u32;
    let mut rows: Vec<[f32; OBS]> = (0..n)
        .map(|_| {
            core::array::from_fn(|i| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                let u = (state >> 8) as f32 / 16_777_216.0;
                let (lo, hi) = (g.obs_low[i].max(-2.0), g.obs_high[i].min(2.0));
                lo + (hi - lo) * u
            })
        })
        .collect();
    let mut nan = rows[0];
    nan[OBS - 1] = f32::NAN;
    let mut inf = rows[1];
    inf[0] = f32::NEG_INFINITY;
    let mut far = rows[2];
    far[0] = 1.0e6;
    rows.extend([nan, inf, far]);
    rows
}

/// The C interface over a `task` blob of shape `OBS-H1-H2-ACT` equals perch-deploy's
/// loop over the decoded actor: every action's bits, status, guard and statistics.
fn same_as_the_host<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    task: Task,
) {
    let mut actor = boxed_zeroed::<OBS, H1, H2, ACT>();
    fill(&mut *actor, (OBS * 1000 + H1) as u32);
    let bytes = blob_of(&*actor, task.name());
    // A 1 MHz clock: the period is the task's in µs.
    let period = task.spec().control_period_us;
    let config = perch_deploy::loop_config::<OBS, ACT>(task, period).unwrap();
    let rows = observations::<OBS>(task, 40);
    let mut host = ControlLoop::new(&*actor, config).unwrap();
    let mut plant = Replay(rows.clone().into_iter());
    let mut host_clock = Count(0);

    let store = placed(&bytes, 0);
    let mut ctrl = controller();
    let mut clock = 0u64;
    assert_eq!(
        init(&mut ctrl, &store, bytes.len(), 1_000_000, &mut clock),
        PerchStatus::Ok,
        "{task:?} {H1}-{H2}"
    );
    let mut dims = PerchDims {
        period_ticks: 0,
        obs: 0,
        h1: 0,
        h2: 0,
        act: 0,
    };
    assert_eq!(
        unsafe { perch_dims(&mut *ctrl, &mut dims) },
        PerchStatus::Ok
    );
    assert_eq!(
        (dims.obs, dims.h1, dims.h2, dims.act),
        (OBS as u32, H1 as u32, H2 as u32, ACT as u32)
    );
    assert_eq!(dims.period_ticks, period);
    for (k, row) in rows.iter().enumerate() {
        let want = host.tick(&mut plant, &mut host_clock);
        let mut action = [99.0f32; ACT];
        let s = unsafe { perch_tick(&mut *ctrl, row.as_ptr(), OBS, action.as_mut_ptr(), ACT) };
        assert_eq!(
            action.map(f32::to_bits),
            want.action.map(f32::to_bits),
            "{task:?} {H1}-{H2} tick {k}"
        );
        let mut guard = PerchGuard {
            ticks: 0,
            fault: PerchFaultKind::BadAction,
            index: 99,
            late: true,
            overrun: true,
        };
        assert_eq!(
            unsafe { perch_guard(&mut *ctrl, &mut guard) },
            PerchStatus::Ok
        );
        assert_eq!(guard.ticks, k as u64 + 1);
        match want.fault {
            None => {
                assert_eq!(s, PerchStatus::Ok);
                assert_eq!(guard.fault, PerchFaultKind::None);
            }
            Some(perch_deploy::Fault::NonFinite { index }) => {
                assert_eq!(s, PerchStatus::Fault);
                assert_eq!(
                    (guard.fault, guard.index),
                    (PerchFaultKind::NonFinite, index as u32)
                );
            }
            Some(perch_deploy::Fault::OutOfRange { index }) => {
                assert_eq!(s, PerchStatus::Fault);
                assert_eq!(
                    (guard.fault, guard.index),
                    (PerchFaultKind::OutOfRange, index as u32)
                );
            }
            Some(f) => panic!("unexpected host fault {f:?}"),
        }
        let mut last = [77.0f32; ACT];
        assert_eq!(
            unsafe { perch_action(&mut *ctrl, last.as_mut_ptr(), ACT) },
            PerchStatus::Ok
        );
        assert_eq!(last.map(f32::to_bits), action.map(f32::to_bits));
    }
    let mut stats = zero_stats();
    assert_eq!(
        unsafe { perch_stats(&mut *ctrl, &mut stats) },
        PerchStatus::Ok
    );
    let h = host.stats();
    assert_eq!(
        (
            stats.ticks,
            stats.faults,
            stats.nonfinite,
            stats.out_of_range
        ),
        (h.ticks, h.faults, h.nonfinite, h.out_of_range)
    );
    assert_eq!(
        (stats.ticks, stats.nonfinite, stats.out_of_range),
        (43, 2, 1)
    );
}

fn zero_stats() -> PerchStats {
    PerchStats {
        ticks: 0,
        faults: 0,
        nonfinite: 0,
        out_of_range: 0,
        read_failures: 0,
        bad_actions: 0,
        overruns: 0,
        late: 0,
        missed_slots: 0,
        compute_min: 0,
        compute_max: 0,
        compute_sum: 0,
    }
}

#[test]
fn every_compiled_shape_of_every_task_matches_the_host_loop_bit_for_bit() {
    same_as_the_host::<4, 16, 16, 1>(Task::InvertedPendulum);
    same_as_the_host::<4, 32, 32, 1>(Task::InvertedPendulum);
    same_as_the_host::<4, 64, 64, 1>(Task::InvertedPendulum);
    same_as_the_host::<9, 16, 16, 1>(Task::InvertedDoublePendulum);
    same_as_the_host::<9, 32, 32, 1>(Task::InvertedDoublePendulum);
    same_as_the_host::<9, 64, 64, 1>(Task::InvertedDoublePendulum);
    same_as_the_host::<11, 16, 16, 3>(Task::Hopper);
    same_as_the_host::<11, 32, 32, 3>(Task::Hopper);
    same_as_the_host::<11, 64, 64, 3>(Task::Hopper);
}

/// A valid 4-64-64-1 pendulum blob.
fn pendulum() -> Vec<u8> {
    perch_deploy::demo::pendulum_blob(64, 64, 1e-3, 1).unwrap()
}

/// `perch_init` of `bytes` (placed with the body aligned) returns `want`, and the
/// controller then ticks to 0.0 with `ErrNotInitialised`.
fn init_fails(bytes: &[u8], want: PerchStatus) {
    let store = placed(bytes, 0);
    let mut ctrl = controller();
    let mut clock = 0u64;
    assert_eq!(
        init(&mut ctrl, &store, bytes.len(), 1_000_000, &mut clock),
        want
    );
    let mut action = [5.0f32];
    let obs = [0.0f32; 4];
    let s = unsafe { perch_tick(&mut *ctrl, obs.as_ptr(), 4, action.as_mut_ptr(), 1) };
    assert_eq!(
        (s, action[0].to_bits()),
        (PerchStatus::ErrNotInitialised, 0)
    );
    let mut stats = zero_stats();
    assert_eq!(
        unsafe { perch_stats(&mut *ctrl, &mut stats) },
        PerchStatus::ErrNotInitialised
    );
}

#[test]
fn bad_blobs_are_status_codes_and_leave_an_empty_controller() {
    let good = pendulum();
    init_fails(&[], PerchStatus::ErrBlobTruncated);
    init_fails(b"PRCH", PerchStatus::ErrBlobTruncated);
    init_fails(b"NOPE\x01\x00\x00\x00\x00\x00", PerchStatus::ErrBlobMagic);
    // An int8 blob (the committed firmware fixture): perch_init runs float actors only.
    let int8 = include_bytes!("../../deploy/firmware/data/inverted-pendulum-int8/policy.blob");
    init_fails(int8, PerchStatus::ErrBlobDataType);
    // Version 3 is one no perch reads (1 and 2 are the float and typed formats).
    let mut v3 = good.clone();
    v3[4] = 3;
    init_fails(&v3, PerchStatus::ErrBlobVersion);
    // Cut short or extended: the header tells either from corruption.
    init_fails(&good[..good.len() - 1], PerchStatus::ErrBlobTruncated);
    let mut longer = good.clone();
    longer.push(0);
    init_fails(&longer, PerchStatus::ErrBlobTrailing);
    let mut flipped = good.clone();
    flipped[100] ^= 0x10;
    init_fails(&flipped, PerchStatus::ErrBlobCrc);
    // Well sealed but not runnable here: an unknown task, an uncompiled shape, a shape
    // that does not fit its task.
    let mut a = Actor::<4, 16, 16, 1>::zeroed();
    fill(&mut a, 3);
    init_fails(&blob_of(&a, "no-such-task"), PerchStatus::ErrUnknownTask);
    let b = boxed_zeroed::<4, 48, 48, 1>();
    init_fails(
        &blob_of(&*b, "inverted-pendulum"),
        PerchStatus::ErrUnsupportedShape,
    );
    let c = Actor::<5, 16, 16, 1>::zeroed();
    init_fails(
        &blob_of(&c, "inverted-pendulum"),
        PerchStatus::ErrUnsupportedShape,
    );
    // Misaligned in memory: the body one byte off a 4-byte boundary.
    let store = placed(&good, 1);
    let mut ctrl = controller();
    let mut clock = 0;
    assert_eq!(
        init(&mut ctrl, &store, good.len(), 1_000_000, &mut clock),
        PerchStatus::ErrBlobMisaligned
    );
    // A clock too slow for a period of one tick, one whose period overflows, a null clock, a null blob, a null controller.
    let store = placed(&good, 0);
    for hz in [0, 10, u64::MAX] {
        assert_eq!(
            init(&mut ctrl, &store, good.len(), hz, &mut clock),
            PerchStatus::ErrConfig,
            "{hz} Hz"
        );
    }
    let base = bytemuck::cast_slice::<u32, u8>(&store.0)[store.1..].as_ptr();
    unsafe {
        assert_eq!(
            perch_init(
                &mut *ctrl,
                base,
                good.len(),
                1_000_000,
                None,
                ptr::null_mut()
            ),
            PerchStatus::ErrNull
        );
        assert_eq!(
            perch_init(
                &mut *ctrl,
                ptr::null(),
                10,
                1000,
                Some(counter),
                ptr::null_mut()
            ),
            PerchStatus::ErrNull
        );
        assert_eq!(
            perch_init(
                ptr::null_mut(),
                base,
                good.len(),
                1000,
                Some(counter),
                ptr::null_mut()
            ),
            PerchStatus::ErrNull
        );
    }
    // And the good blob, at last, in the same controller.
    assert_eq!(
        init(&mut ctrl, &store, good.len(), 1_000_000, &mut clock),
        PerchStatus::Ok
    );
}

#[test]
fn bad_tick_arguments_write_the_safe_action_and_count_a_failed_read() {
    let good = pendulum();
    let store = placed(&good, 0);
    let mut ctrl = controller();
    let mut clock = 0;
    assert_eq!(
        init(&mut ctrl, &store, good.len(), 1_000_000, &mut clock),
        PerchStatus::Ok
    );
    // A real action first, so that a later 0.0 is the safe action being written.
    let obs = [0.1f32, -0.05, 0.3, -0.2];
    let mut action = [0.0f32];
    assert_eq!(
        unsafe { perch_tick(&mut *ctrl, obs.as_ptr(), 4, action.as_mut_ptr(), 1) },
        PerchStatus::Ok
    );
    assert_ne!(action[0], 0.0, "the demo actor pushes back");
    let check = |ctrl: &mut PerchController, s: PerchStatus, want: PerchStatus, a: f32| {
        assert_eq!(s, want);
        assert_eq!(a.to_bits(), 0, "the safe action (zero, clamped) is written");
        let mut guard = PerchGuard {
            ticks: 0,
            fault: PerchFaultKind::None,
            index: 0,
            late: false,
            overrun: false,
        };
        assert_eq!(unsafe { perch_guard(ctrl, &mut guard) }, PerchStatus::Ok);
        assert_eq!(guard.fault, PerchFaultKind::ReadFailed);
        let mut last = [9.0f32];
        assert_eq!(
            unsafe { perch_action(ctrl, last.as_mut_ptr(), 1) },
            PerchStatus::Ok
        );
        assert_eq!(last[0].to_bits(), 0);
    };
    unsafe {
        let mut a = [7.0f32];
        let s = perch_tick(&mut *ctrl, ptr::null(), 4, a.as_mut_ptr(), 1);
        check(&mut ctrl, s, PerchStatus::ErrNull, a[0]);
        let mut a = [7.0f32];
        let s = perch_tick(&mut *ctrl, obs.as_ptr(), 3, a.as_mut_ptr(), 1);
        check(&mut ctrl, s, PerchStatus::ErrLength, a[0]);
        let mut a = [7.0f32];
        let s = perch_tick(&mut *ctrl, obs.as_ptr(), 5, a.as_mut_ptr(), 1);
        check(&mut ctrl, s, PerchStatus::ErrLength, a[0]);
        // A misaligned observation pointer.
        let raw = [0u32; 6];
        let odd = bytemuck::cast_slice::<u32, u8>(&raw)[1..]
            .as_ptr()
            .cast::<f32>();
        let mut a = [7.0f32];
        let s = perch_tick(&mut *ctrl, odd, 4, a.as_mut_ptr(), 1);
        check(&mut ctrl, s, PerchStatus::ErrAlign, a[0]);
        // Two action entries for a one-action task: the safe action in the first.
        let mut a = [7.0f32, 7.0];
        let s = perch_tick(&mut *ctrl, obs.as_ptr(), 4, a.as_mut_ptr(), 2);
        check(&mut ctrl, s, PerchStatus::ErrLength, a[0]);
        assert_eq!(a[1], 7.0, "nothing written past the task's action");
        // No action array at all: still a counted, safe tick.
        let s = perch_tick(&mut *ctrl, obs.as_ptr(), 4, ptr::null_mut(), 1);
        assert_eq!(s, PerchStatus::ErrNull);
        // NaN in the observation: the guard's fault, not an argument error.
        let mut a = [7.0f32];
        let nan = [0.0f32, f32::NAN, 0.0, 0.0];
        assert_eq!(
            perch_tick(&mut *ctrl, nan.as_ptr(), 4, a.as_mut_ptr(), 1),
            PerchStatus::Fault
        );
        assert_eq!(a[0].to_bits(), 0);
        // Null controller and null outputs.
        let mut a = [7.0f32];
        assert_eq!(
            perch_tick(ptr::null_mut(), obs.as_ptr(), 4, a.as_mut_ptr(), 1),
            PerchStatus::ErrNull
        );
        assert_eq!(a[0].to_bits(), 0);
        assert_eq!(
            perch_stats(&mut *ctrl, ptr::null_mut()),
            PerchStatus::ErrNull
        );
        assert_eq!(
            perch_guard(&mut *ctrl, ptr::null_mut()),
            PerchStatus::ErrNull
        );
        assert_eq!(
            perch_dims(&mut *ctrl, ptr::null_mut()),
            PerchStatus::ErrNull
        );
        assert_eq!(
            perch_action(&mut *ctrl, ptr::null_mut(), 1),
            PerchStatus::ErrNull
        );
        assert_eq!(perch_restart(ptr::null_mut()), PerchStatus::ErrNull);
        assert_eq!(perch_restart(&mut *ctrl), PerchStatus::Ok);
        let mut a = [7.0f32, 7.0];
        assert_eq!(
            perch_action(&mut *ctrl, a.as_mut_ptr(), 2),
            PerchStatus::ErrLength
        );
    }
    let mut stats = zero_stats();
    assert_eq!(
        unsafe { perch_stats(&mut *ctrl, &mut stats) },
        PerchStatus::Ok
    );
    assert_eq!(
        (stats.ticks, stats.read_failures, stats.nonfinite),
        (8, 6, 1),
        "{stats:?}"
    );
}

#[test]
fn a_controller_never_initialised_is_refused() {
    let mut ctrl = controller();
    let obs = [0.0f32; 4];
    let mut a = [3.0f32];
    unsafe {
        assert_eq!(
            perch_tick(&mut *ctrl, obs.as_ptr(), 4, a.as_mut_ptr(), 1),
            PerchStatus::ErrNotInitialised
        );
        assert_eq!(a[0].to_bits(), 0);
        let mut stats = zero_stats();
        assert_eq!(
            perch_stats(&mut *ctrl, &mut stats),
            PerchStatus::ErrNotInitialised
        );
        assert_eq!(perch_restart(&mut *ctrl), PerchStatus::ErrNotInitialised);
    }
}

#[test]
fn body_offset_is_perch_core_s() {
    let good = pendulum();
    let header = perch_core::blob::decode_header(&good).unwrap();
    let mut off = 0usize;
    unsafe {
        assert_eq!(
            perch_blob_body_offset(good.as_ptr(), good.len(), &mut off),
            PerchStatus::Ok
        );
        assert_eq!(
            Some(off),
            perch_core::view::body_offset(&header, good.len())
        );
        assert_eq!(
            perch_blob_body_offset(good.as_ptr(), good.len() - 3, &mut off),
            PerchStatus::ErrBlobTruncated
        );
        assert_eq!(
            perch_blob_body_offset(good.as_ptr(), good.len(), ptr::null_mut()),
            PerchStatus::ErrNull
        );
    }
}

/// The committed int8 firmware fixture (4-64-64-1 pendulum).
#[cfg(feature = "int8")]
const INT8: &[u8] = include_bytes!("../../deploy/firmware/data/inverted-pendulum-int8/policy.blob");

#[cfg(feature = "int8")]
/// `perch_init_int8` of `store`'s blob with `tables` (`None`: null) of `len` bytes.
fn init_int8(
    ctrl: &mut PerchController,
    store: &(Vec<u32>, usize),
    blob_len: usize,
    tables: Option<*mut c_void>,
    len: usize,
    clock: &mut u64,
) -> PerchStatus {
    let base = bytemuck::cast_slice::<u32, u8>(&store.0);
    // SAFETY: the blob's storage and the tables outlive the controller in every test.
    unsafe {
        perch_init_int8(
            ctrl,
            base[store.1..].as_ptr(),
            blob_len,
            1_000_000,
            Some(counter),
            ptr::from_mut(clock).cast(),
            tables.unwrap_or(ptr::null_mut()),
            len,
        )
    }
}

#[cfg(feature = "int8")]
#[test]
fn an_int8_blob_runs_through_the_c_interface_as_the_host_loop_runs_it() {
    let store = placed(INT8, 0);
    let bytes = &bytemuck::cast_slice::<u32, u8>(&store.0)[store.1..][..INT8.len()];
    let mut need = 0usize;
    assert_eq!(
        unsafe { perch_int8_tables_len(bytes.as_ptr(), bytes.len(), &mut need) },
        PerchStatus::Ok
    );
    assert_eq!(
        need,
        size_of::<perch_core::quant::QTables<4, 64, 64>>(),
        "the fixture is 4-64-64-1"
    );
    let mut host_tables = perch_core::quant::QTables::<4, 64, 64>::new();
    let task = Task::InvertedPendulum;
    let (mut host, _) =
        perch_deploy::task_qview_loop::<4, 64, 64, 1>(task, bytes, &mut host_tables, 1_000_000)
            .unwrap();
    let rows = observations::<4>(task, 60);
    let mut plant = Replay(rows.clone().into_iter());
    let mut host_clock = Count(0);

    let mut tables = vec![0u32; need.div_ceil(4)];
    let mut ctrl = controller();
    let mut clock = 0u64;
    let t = tables.as_mut_ptr().cast::<c_void>();
    assert_eq!(
        init_int8(&mut ctrl, &store, INT8.len(), Some(t), need, &mut clock),
        PerchStatus::Ok
    );
    let mut moved = 0;
    for (k, row) in rows.iter().enumerate() {
        let want = host.tick(&mut plant, &mut host_clock);
        let mut action = [99.0f32];
        let s = unsafe { perch_tick(&mut *ctrl, row.as_ptr(), 4, action.as_mut_ptr(), 1) };
        assert_eq!(action[0].to_bits(), want.action[0].to_bits(), "tick {k}");
        assert_eq!(s == PerchStatus::Fault, want.fault.is_some(), "tick {k}");
        moved += usize::from(action[0] != 0.0);
    }
    assert!(moved > 30, "the actor acts ({moved} non-zero actions)");
    let mut stats = zero_stats();
    assert_eq!(
        unsafe { perch_stats(&mut *ctrl, &mut stats) },
        PerchStatus::Ok
    );
    assert_eq!(
        (stats.ticks, stats.nonfinite, stats.out_of_range),
        (63, 2, 1)
    );
}

#[cfg(feature = "int8")]
#[test]
fn bad_int8_initialisation_is_a_status_and_leaves_an_empty_controller() {
    let store = placed(INT8, 0);
    let mut need = 0usize;
    let base = &bytemuck::cast_slice::<u32, u8>(&store.0)[store.1..];
    assert_eq!(
        unsafe { perch_int8_tables_len(base.as_ptr(), INT8.len(), &mut need) },
        PerchStatus::Ok
    );
    assert_eq!(
        unsafe { perch_int8_tables_len(base.as_ptr(), INT8.len(), ptr::null_mut()) },
        PerchStatus::ErrNull
    );
    assert_eq!(
        unsafe { perch_int8_tables_len(base.as_ptr(), 3, &mut need) },
        PerchStatus::ErrBlobTruncated
    );
    let mut tables = vec![0u32; need.div_ceil(4) + 1];
    let t = tables.as_mut_ptr().cast::<c_void>();
    let misaligned = tables
        .as_mut_ptr()
        .cast::<u8>()
        .wrapping_add(1)
        .cast::<c_void>();
    let float = pendulum();
    let float_store = placed(&float, 0);
    // (placed blob, blob length, tables, tables length, the status wanted)
    type Case<'a> = (
        &'a (Vec<u32>, usize),
        usize,
        Option<*mut c_void>,
        usize,
        PerchStatus,
    );
    let cases: [Case<'_>; 5] = [
        (&store, INT8.len(), None, need, PerchStatus::ErrNull),
        (
            &store,
            INT8.len(),
            Some(t),
            need - 1,
            PerchStatus::ErrTablesLength,
        ),
        (
            &store,
            INT8.len(),
            Some(misaligned),
            need,
            PerchStatus::ErrAlign,
        ),
        (
            &float_store,
            float.len(),
            Some(t),
            need,
            PerchStatus::ErrBlobDataType,
        ),
        (
            // One byte short.
            &store,
            INT8.len() - 1,
            Some(t),
            need,
            PerchStatus::ErrBlobTruncated,
        ),
    ];
    for (k, (st, len, tab, tlen, want)) in cases.into_iter().enumerate() {
        let mut ctrl = controller();
        let mut clock = 0u64;
        assert_eq!(
            init_int8(&mut ctrl, st, len, tab, tlen, &mut clock),
            want,
            "case {k}"
        );
        let mut action = [5.0f32];
        let obs = [0.0f32; 4];
        let s = unsafe { perch_tick(&mut *ctrl, obs.as_ptr(), 4, action.as_mut_ptr(), 1) };
        assert_eq!(
            (s, action[0].to_bits()),
            (PerchStatus::ErrNotInitialised, 0),
            "case {k}"
        );
    }
    // A blob misplaced by one byte: its body is not 4-aligned.
    let shifted = placed(INT8, 1);
    let mut ctrl = controller();
    let mut clock = 0u64;
    assert_eq!(
        init_int8(&mut ctrl, &shifted, INT8.len(), Some(t), need, &mut clock),
        PerchStatus::ErrBlobMisaligned
    );
}

/// Without the `int8` feature an int8 blob is a data type this build does not run.
#[cfg(not(feature = "int8"))]
#[test]
fn a_build_without_int8_refuses_int8_blobs_with_a_status() {
    let int8 = include_bytes!("../../deploy/firmware/data/inverted-pendulum-int8/policy.blob");
    let store = placed(int8, 0);
    let base = &bytemuck::cast_slice::<u32, u8>(&store.0)[store.1..];
    let mut need = 0usize;
    assert_eq!(
        unsafe { perch_int8_tables_len(base.as_ptr(), int8.len(), &mut need) },
        PerchStatus::ErrBlobDataType
    );
    let mut tables = vec![0u32; 1024];
    let mut ctrl = controller();
    let mut clock = 0u64;
    let s = unsafe {
        perch_init_int8(
            &mut *ctrl,
            base.as_ptr(),
            int8.len(),
            1_000_000,
            Some(counter),
            ptr::from_mut(&mut clock).cast(),
            tables.as_mut_ptr().cast(),
            4096,
        )
    };
    assert_eq!(s, PerchStatus::ErrBlobDataType);
}
