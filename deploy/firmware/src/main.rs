//! perch's Cortex-M4F firmware example, for QEMU's `mps2-an386` board.
//!
//! At reset (cortex-m-rt has already enabled the FPU and painted the stack): validate the
//! embedded weight blob once and run its actor in place from flash (perch-core's
//! `ActorView`, or for an int8 blob `QActorView` with its packed `SMLAD` kernels and its
//! derived constants in a static `QTables`; `build.rs` picks by the blob's data type): no
//! weight is copied to RAM. On a blob error print it and exit with status 1. Then run
//! perch-deploy's [`ControlLoop`] against a plant that replays the embedded observation
//! sequence, print one line per tick, print the loop's statistics and its RAM use, and
//! exit with status 0 through semihosting.
//!
//! Output lines (so that the host can compare bit for bit):
//! - per tick: the action entries as 8-digit hex f32 bits, then the fault code
//!   (`ok`, `read`, `nonfinite<i>`, `range<i>`, `action<i>`), e.g. `3f7ae148 ok`;
//! - lines starting with `#` are information (shape, statistics), not data; `# ram static
//!   S stack P` gives the bytes of static RAM (`.data`, `.bss`, `.uninit`) and the stack's
//!   high-water mark, measured from cortex-m-rt's `paint-stack` (the stack is filled with
//!   `0xcccccccc` at reset; the lowest word no longer holding it is the deepest the stack
//!   went, printing included).
//!
//! Timing: the [`Clock`] is SysTick (the core clock, 25 MHz on this board) extended to 64
//! bits by counting its wraps in the SysTick exception; QEMU does not emulate the DWT
//! cycle counter. The replayed plant has no physical time, so ticks run back to back:
//! the schedule is re-anchored before every tick (as the host simulator's default mode
//! does), and no tick is late. Compute times are QEMU's, not a real chip's.
//!
//! Before the replay, the firmware checks perch-core's `dot2` (which on this core runs the
//! `vldmia`/`vmla.f32` assembly kernel for rows of whole eight-lane chunks) against the
//! portable single-row `dot`, bit for bit, on pseudo-random rows of 8, 16 and 24 elements
//! (the kernel's loop runs zero, one and two times; the replay's 64-64 actor covers 64); a
//! mismatch prints `# dot2 mismatch ...` and exits with status 1. The host test only sees
//! the exit status and the `#` line. The check costs about 2.4 KB of flash (`dot` and
//! `dot2` unroll per length, hence only three lengths).
//!
//! For an int8 blob it first checks the actor's packed assembly path (`forward`) against
//! its portable integer path on 64 pseudo-random observations and NaN, infinite and zero
//! ones, bit for bit; a mismatch prints `# int8 kernel mismatch ...` and exits with
//! status 1.
//!
//! With `PERCH_FIRMWARE_BENCH=N` at build time the firmware skips the checks and the
//! replay and runs `N` inferences back to back, for `scripts/firmware-measure.sh` to count
//! instructions.
#![no_std]
#![no_main]

use core::fmt::Write as _;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::SCB;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{ExceptionFrame, entry, exception};
use cortex_m_semihosting::{debug, hio, hprintln};
use perch_deploy::plant::PlantFailure;
use perch_deploy::{Clock, Fault, Plant};

include!(concat!(env!("OUT_DIR"), "/config.rs"));

/// The blob in flash and the task's loop around it (shared with the board example).
mod flash;

/// The observations to replay, raw little-endian f32 (default `data/obs.bin`).
static OBSERVATIONS: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/obs.bin"));

/// SysTick reload value: the full 24-bit range.
const SYST_RELOAD: u32 = 0x00ff_ffff;

/// Core clock of the mps2-an386 board in Hz (QEMU's model), SysTick's rate.
const CORE_HZ: u64 = 25_000_000;

/// The int8 view's derived constants (`flash::FwTables`), filled once by `main`.
#[cfg(fw_int8)]
static mut TABLES: flash::FwTables = flash::FwTables::new();

/// SysTick wraps so far (incremented by the SysTick exception).
static SYST_WRAPS: AtomicU32 = AtomicU32::new(0);

/// Replays `OBSERVATIONS` row by row; a read past the end fails (counted by the loop).
struct Replay {
    rows: core::slice::ChunksExact<'static, u8>,
}

impl Plant<OBS, ACT> for Replay {
    fn read(&mut self) -> Result<[f32; OBS], PlantFailure> {
        let row = self.rows.next().ok_or(PlantFailure)?;
        let mut obs = [0.0f32; OBS];
        for (o, b) in obs.iter_mut().zip(row.chunks_exact(4)) {
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        Ok(obs)
    }

    fn write(&mut self, _action: &[f32; ACT]) -> Result<(), PlantFailure> {
        Ok(())
    }
}

/// SysTick extended to 64 bits, in core clock cycles; never reads earlier than its
/// previous reading (under QEMU the counter can show a reload before the wrap is pending,
/// which would read one period early).
struct SysTickClock {
    last: u64,
}

impl SysTickClock {
    fn start(mut syst: cortex_m::peripheral::SYST) -> Self {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(SYST_RELOAD);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        Self { last: 0 }
    }
}

impl Clock for SysTickClock {
    fn now(&mut self) -> u64 {
        loop {
            let before = SYST_WRAPS.load(Ordering::Acquire);
            let value = cortex_m::peripheral::SYST::get_current();
            let after = SYST_WRAPS.load(Ordering::Acquire);
            if before != after {
                continue; // the exception ran in between: read again
            }
            let mut wraps = u64::from(before);
            let elapsed = u64::from(SYST_RELOAD - value);
            // The counter reloaded but its exception is not taken yet: count the wrap
            // here (an elapsed time this small can only belong to the new period).
            if SCB::is_pendst_pending() && elapsed < u64::from(SYST_RELOAD / 2) {
                wraps += 1;
            }
            let t = wraps * (u64::from(SYST_RELOAD) + 1) + elapsed;
            self.last = self.last.max(t);
            return self.last;
        }
    }
}

#[exception]
fn SysTick() {
    SYST_WRAPS.fetch_add(1, Ordering::AcqRel);
}

/// Writes the fault code of a tick.
fn fault_code(w: &mut impl core::fmt::Write, fault: Option<Fault>) -> core::fmt::Result {
    match fault {
        None => w.write_str("ok"),
        Some(Fault::ReadFailed) => w.write_str("read"),
        Some(Fault::NonFinite { index }) => write!(w, "nonfinite{index}"),
        Some(Fault::OutOfRange { index }) => write!(w, "range{index}"),
        Some(Fault::BadAction { index }) => write!(w, "action{index}"),
    }
}

/// Exits QEMU through semihosting with `ok`'s status; spins if no debugger listens.
fn exit(ok: bool) -> ! {
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}

/// Fills `row` with pseudo-random values in about `[-2, 2)` (xorshift32; deterministic).
#[inline(never)]
fn fill_row(state: &mut u32, row: &mut [f32]) {
    for v in row {
        *state ^= *state << 13;
        *state ^= *state >> 17;
        *state ^= *state << 5;
        // 24 random bits scaled to [0, 4), then shifted: exact in f32.
        *v = (*state >> 8) as f32 * (4.0 / 16_777_216.0) - 2.0;
    }
}

/// `dot2(w0, w1, x) == (dot(w0, x), dot(w1, x))` bit for bit for a few rows of length
/// `N`; on the first mismatch, prints it and returns `false`. Not inlined, to keep the
/// check's code out of `main`'s.
#[inline(never)]
fn dot2_matches_dot<const N: usize>(out: &mut impl core::fmt::Write) -> bool {
    use perch_core::mlp::{dot, dot2};
    let mut state = 0x9e37_79b9u32 ^ N as u32;
    let (mut w0, mut w1, mut x) = ([0.0f32; N], [0.0f32; N], [0.0f32; N]);
    // An opaque trip count, so that the compiler does not unroll the check four times.
    for _ in 0..core::hint::black_box(4u32) {
        fill_row(&mut state, &mut w0);
        fill_row(&mut state, &mut w1);
        fill_row(&mut state, &mut x);
        let (got0, got1) = dot2(
            core::hint::black_box(&w0),
            core::hint::black_box(&w1),
            core::hint::black_box(&x),
        );
        let (want0, want1) = (dot(&w0, &x), dot(&w1, &x));
        if got0.to_bits() != want0.to_bits() || got1.to_bits() != want1.to_bits() {
            let _ = writeln!(
                out,
                "# dot2 mismatch at N = {N}: {:08x} {:08x} vs dot {:08x} {:08x}",
                got0.to_bits(),
                got1.to_bits(),
                want0.to_bits(),
                want1.to_bits()
            );
            return false;
        }
    }
    true
}

/// The int8 actor's packed assembly path (`forward`) against its portable integer path
/// (`forward_portable`), bit for bit, on 64 pseudo-random observations (entries in about
/// `[-2, 2)` times 1, 4 and 16, so that inputs also saturate) and on NaN, infinite and
/// zero observations; on the first mismatch, prints it and returns `false`.
#[cfg(fw_int8)]
#[inline(never)]
fn int8_kernels_match(actor: &FwActor, out: &mut impl core::fmt::Write) -> bool {
    let mut state = 0x2545_f491u32;
    let mut obs = [0.0f32; OBS];
    for case in 0..core::hint::black_box(64u32) {
        fill_row(&mut state, &mut obs);
        let gain = [1.0f32, 4.0, 16.0][(case % 3) as usize];
        for o in &mut obs {
            *o *= gain;
        }
        if case >= 60 {
            obs = [[f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0][(case - 60) as usize]; OBS];
        }
        let got = packed(actor, core::hint::black_box(&obs));
        let want = portable(actor, core::hint::black_box(&obs));
        if got.map(f32::to_bits) != want.map(f32::to_bits) {
            let _ = writeln!(
                out,
                "# int8 kernel mismatch at case {case}: {:08x} vs portable {:08x}",
                got[0].to_bits(),
                want[0].to_bits()
            );
            return false;
        }
    }
    let _ = writeln!(
        out,
        "# int8 packed kernels match the portable path (64 observations)"
    );
    true
}

/// The int8 actor's `forward`, in a frame of its own (not inlined: the check's two
/// passes then share stack instead of adding up).
#[cfg(fw_int8)]
#[inline(never)]
fn packed(actor: &FwActor, obs: &[f32; OBS]) -> [f32; ACT] {
    actor.forward(obs)
}

/// The int8 actor's `forward_portable`, in a frame of its own.
#[cfg(fw_int8)]
#[inline(never)]
fn portable(actor: &FwActor, obs: &[f32; OBS]) -> [f32; ACT] {
    actor.forward_portable(obs)
}

/// Runs the actor `n` times back to back on a fixed observation (instruction counting).
#[inline(never)]
fn bench(actor: &impl perch_deploy::plant::Policy<OBS, ACT>, n: u32) -> f32 {
    let obs = [0.01f32; OBS];
    let mut sum = 0.0;
    for _ in 0..n {
        let a = actor.act(core::hint::black_box(&obs));
        sum += core::hint::black_box(a)[0];
    }
    sum
}

unsafe extern "C" {
    // cortex-m-rt's linker script: the start of `.data` (the start of static RAM), the
    // end of static RAM (the stack's lowest word), and the stack's top.
    static __sdata: u32;
    static _stack_end: u32;
    static _stack_start: u32;
}

/// Bytes of static RAM and the stack's high-water mark in bytes (module doc).
#[inline(never)]
fn ram_use() -> (usize, usize) {
    let data = (&raw const __sdata) as usize;
    let end = (&raw const _stack_end) as usize;
    let top = (&raw const _stack_start) as usize;
    let mut p = end;
    while p < top {
        // SAFETY: `p` is 4-aligned (cortex-m-rt asserts `_stack_end % 4 == 0`) and in
        // `[_stack_end, _stack_start)`, the stack's RAM, which is mapped and readable for
        // the whole run; a volatile read of a `u32` there creates no reference and races
        // with nothing (single core, no interrupt writes below the current frame's live
        // stack that we compare with the paint value only).
        let word = unsafe { core::ptr::read_volatile(p as *const u32) };
        if word != 0xcccc_cccc {
            break;
        }
        p += 4;
    }
    (end - data, top - p)
}

#[entry]
fn main() -> ! {
    let Ok(mut out) = hio::hstdout() else {
        exit(false)
    };
    let Some(core) = cortex_m::Peripherals::take() else {
        exit(false)
    };
    let blob: &'static [u8] = &flash::PLACED.blob;
    #[cfg(not(fw_int8))]
    let made = flash::control_loop(CORE_HZ);
    #[cfg(fw_int8)]
    let made = {
        // SAFETY: `main` runs once (cortex-m-rt's entry, never returns) and is the only
        // code naming `TABLES`, so this is the one reference to it ever made. A const-
        // initialised static rather than `cortex_m::singleton!`, whose initialiser would
        // be built on the stack first (1.5 KB for 4-64-64-1).
        let tables_ptr = &raw mut TABLES;
        let tables = unsafe { &mut *tables_ptr };
        flash::control_loop_int8(CORE_HZ, tables)
    };
    let (mut control, header) = match made {
        Ok(v) => v,
        Err(e) => {
            hprintln!("# decode error: {}", e);
            exit(false)
        }
    };
    let actor: flash::FwPolicy = *control.policy();
    let _ = writeln!(
        out,
        "# actor {} task {:?} ({} blob bytes, {} observation rows)",
        header.shape,
        header.meta.task.as_str(),
        blob.len(),
        OBSERVATIONS.len() / (4 * OBS)
    );
    if BENCH != 0 {
        let s = bench(&actor, BENCH);
        let _ = writeln!(
            out,
            "# bench {} inferences, checksum {:08x}",
            BENCH,
            s.to_bits()
        );
        exit(true)
    }

    #[cfg(fw_int8)]
    if !int8_kernels_match(&actor, &mut out) {
        exit(false)
    }
    let kernel_ok = dot2_matches_dot::<8>(&mut out)
        & dot2_matches_dot::<16>(&mut out)
        & dot2_matches_dot::<24>(&mut out);
    if !kernel_ok {
        exit(false)
    }
    let _ = writeln!(out, "# dot2 matches dot bit for bit (N = 8, 16, 24)");

    let mut clock = SysTickClock::start(core.SYST);
    let mut plant = Replay {
        rows: OBSERVATIONS.chunks_exact(4 * OBS),
    };
    let ticks = OBSERVATIONS.len() / (4 * OBS);
    for _ in 0..ticks {
        control.start(clock.now());
        let r = control.tick(&mut plant, &mut clock);
        for (i, a) in r.action.iter().enumerate() {
            let sep = if i == 0 { "" } else { " " };
            let _ = write!(out, "{sep}{:08x}", a.to_bits());
        }
        let _ = out.write_str(" ");
        let _ = fault_code(&mut out, r.fault);
        let _ = out.write_str("\n");
    }
    let s = control.stats();
    let _ = writeln!(
        out,
        "# stats ticks {} faults {} nonfinite {} range {} late {} overruns {} compute_cycles min {} mean {} max {}",
        s.ticks,
        s.faults,
        s.nonfinite,
        s.out_of_range,
        s.late,
        s.overruns,
        s.compute_min,
        s.compute_mean(),
        s.compute_max
    );
    let (statics, stack) = ram_use();
    let _ = writeln!(out, "# ram static {statics} stack {stack}");
    exit(true)
}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    hprintln!("# hard fault at pc {:#010x}", frame.pc());
    exit(false)
}

#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    hprintln!("# unexpected exception {}", irqn);
    exit(false)
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    hprintln!("# panic: {}", info);
    exit(false)
}
