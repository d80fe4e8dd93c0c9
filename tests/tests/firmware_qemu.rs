//! The Cortex-M4F firmware (`deploy/firmware`) under QEMU computes the same actions as
//! the host, bit for bit, for every committed fixture.
//!
//! A fixture is a weight blob and an observation sequence (raw little-endian f32 rows)
//! under `deploy/firmware/data/`:
//! - `data/{policy.blob,obs.bin}` (the firmware's default inputs): the inverted
//!   pendulum's 4-64-64-1 demo blob, 200 recorded ticks and 5 fault rows;
//! - `data/inverted-double-pendulum/{policy.blob,obs.bin}`: a trained 9-64-64-1 double
//!   pendulum blob, 300 recorded ticks and 7 fault rows;
//! - `data/inverted-pendulum-int8/{policy.blob,obs.bin}`: the int8 quantisation of the
//!   pendulum's demo blob, run in place by the firmware's int8 view (its packed `SMLAD`
//!   kernels, which the firmware also checks against its portable path on pseudo-random
//!   observations) against the host's portable integer path, with the pendulum's
//!   observations.
//!
//! Each fixture goes through the same code path ([`check`], generic over the actor's
//! sizes): the test builds the firmware (release, `--locked`) with `PERCH_FIRMWARE_BLOB`
//! and `PERCH_FIRMWARE_OBS` pointing at the fixture (the default fixture is built with
//! neither set, which is the firmware's default build), each fixture into its own
//! `CARGO_TARGET_DIR` (`target/firmware`, `target/firmware-idp`) so that the tests, which
//! run in parallel threads, never share or rebuild each other's output. It runs the ELF on
//! QEMU's `mps2-an386` under `timeout`, and asserts: one line per observation row, every
//! printed action (hex f32 bits) and fault code equal to the host's [`ControlLoop`] over
//! the same blob, observations and task loop configuration; the recorded ticks fault-free
//! and each fault row's documented fault code (so that every guard acted on the device);
//! the firmware's statistics line; its RAM (static RAM plus the stack's high-water mark,
//! which the firmware prints) at most 4 KB, the weights being read in place from flash.
//! Then the C example firmware (`capi/examples/qemu-c`, `arm-none-eabi-gcc` linking
//! perch-capi's staticlib) is built around the same fixture and must print the same tick
//! lines and statistics counters, within the same 4 KB of RAM (6 KB for the int8 fixture,
//! whose tables the C program holds).
//! A missing `qemu-system-arm` is a failure, not a skip
//! (`scripts/setup.sh --qemu` installs it).
//!
//! Fixture provenance:
//! - the pendulum blob must equal `demo::pendulum_blob(64, 64, 1e-3, 1)` (checked here);
//! - the int8 blob must equal `perch export data/policy.blob --quantize int8` with the
//!   default calibration (10 episodes from seed 1000; checked here), and its `obs.bin` the
//!   pendulum's;
//! - the double pendulum blob is `best.perch` of `perch train --task
//!   inverted-double-pendulum --preset lillicrap --hidden 64,64 --max-steps 20000
//!   --eval-every 5000 --eval-episodes 5 --seed 0` (today with `--beta-steps 20000`: then
//!   β's horizon was the budget) at commit 2500ea3 (dev build, AMD EPYC
//!   with AVX2; a second run there gave the same bytes; its evaluation at 20,000 steps
//!   averaged 3,025 over 5 episodes, and `perch eval` over 100 episodes gives 1,454). A
//!   test cannot re-derive a trained blob, so it checks that the blob decodes to a
//!   9-64-64-1 actor and names the task;
//! - the observations were recorded from the host simulator (`sim::MujocoPlant`, seed 0,
//!   restarting after each fall) with the fixture's blob in the task's loop, then the
//!   fault rows of [`Fixture::faults`] appended (checked here).
//!
//! A last test runs the int8 fixture's actor on a Cortex-M0 (`deploy/firmware-m0`,
//! QEMU's `microbit`) and compares one action with the host's, bit for bit.
//!
//! `PERCH_REGENERATE_FIRMWARE_DATA=1 cargo test -p perch-tests --test firmware_qemu`
//! rewrites the pendulum's blob and both observation files from the committed (or, for
//! the pendulum, re-made) blobs; to replace the trained blob, copy a new `best.perch` over
//! it first. The recordings come from MuJoCo, so they are not re-checked.

use perch_core::blob::Header;
use perch_core::mlp::Actor;
use perch_core::quant::QActor;
use perch_deploy::plant::{PlantFailure, Policy};
use perch_deploy::{Clock, ControlLoop, LoopConfig, Plant, Stats, sim};
use perch_tasks::Task;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The firmware's core clock (mps2-an386, SysTick's rate), as in `deploy/firmware`.
const CORE_HZ: u64 = 25_000_000;

/// The fixture folder the firmware's build script reads when no path is given.
const DEFAULT_DIR: &str = "data";

/// Where a fixture's blob comes from.
enum Source {
    /// `demo::pendulum_blob(h1, h2, noise, seed)`: re-made and compared byte for byte.
    PendulumDemo {
        h1: usize,
        h2: usize,
        noise: f32,
        seed: u64,
    },
    /// A trained blob, committed as it is (module doc); only its header is checked.
    Trained,
    /// `perch export --quantize int8` of the float blob of fixture folder `from` with the
    /// default calibration: re-made and compared byte for byte; the observations are that
    /// fixture's.
    Int8 { from: &'static str },
}

/// The actor types a fixture's blob decodes into on the host (float or int8).
trait HostActor<const OBS: usize, const ACT: usize>: Policy<OBS, ACT> {
    /// A zeroed actor on the heap.
    fn boxed() -> Box<Self>;
    /// The blob's decoder for this type.
    fn decode(bytes: &[u8], into: &mut Self) -> Result<Header, perch_core::Error>;
}

impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> HostActor<OBS, ACT>
    for Actor<OBS, H1, H2, ACT>
{
    fn boxed() -> Box<Self> {
        perch_core::shipped::boxed_zeroed::<OBS, H1, H2, ACT>()
    }
    fn decode(bytes: &[u8], into: &mut Self) -> Result<Header, perch_core::Error> {
        perch_core::blob::decode_into(bytes, into)
    }
}

impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> HostActor<OBS, ACT>
    for QActor<OBS, H1, H2, ACT>
{
    fn boxed() -> Box<Self> {
        Box::new(QActor::zeroed())
    }
    fn decode(bytes: &[u8], into: &mut Self) -> Result<Header, perch_core::Error> {
        perch_core::blob::int8::decode_into(bytes, into)
    }
}

/// One committed fixture.
struct Fixture<const OBS: usize> {
    task: Task,
    /// The fixture's folder, relative to `deploy/firmware`.
    dir: &'static str,
    /// The firmware's `CARGO_TARGET_DIR`, relative to the workspace root.
    target: &'static str,
    blob: Source,
    /// Ticks recorded from the simulator before the fault rows.
    recorded_ticks: u64,
    /// Rows appended after the recording so that every guard acts, with the fault code
    /// each must produce; the last row is a clean one.
    faults: &'static [([f32; OBS], &'static str)],
}

const PENDULUM: Fixture<4> = Fixture {
    task: Task::InvertedPendulum,
    dir: DEFAULT_DIR,
    target: "target/firmware",
    blob: Source::PendulumDemo {
        h1: 64,
        h2: 64,
        noise: 1e-3,
        seed: 1,
    },
    recorded_ticks: 200,
    // Non-finite angle, infinite velocity, cart beyond the rail, a velocity beyond its
    // bound, then a clean row.
    faults: &[
        ([0.0, f32::NAN, 0.0, 0.0], "nonfinite1"),
        ([0.0, 0.0, f32::INFINITY, 0.0], "nonfinite2"),
        ([5.0, 0.0, 0.0, 0.0], "range0"),
        ([0.0, 0.0, 0.0, -100.0], "range3"),
        ([0.01, -0.02, 0.05, 0.1], "ok"),
    ],
};

/// The double pendulum upright and at rest: `x`, `sin θ1`, `sin θ2`, `cos θ1`, `cos θ2`,
/// the three velocities and the constraint force.
const UPRIGHT: [f32; 9] = [0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0];

/// [`UPRIGHT`] with entry `i` set to `x`.
const fn upright_with(i: usize, x: f32) -> [f32; 9] {
    let mut row = UPRIGHT;
    row[i] = x;
    row
}

const DOUBLE_PENDULUM: Fixture<9> = Fixture {
    task: Task::InvertedDoublePendulum,
    dir: "data/inverted-double-pendulum",
    target: "target/firmware-idp",
    blob: Source::Trained,
    recorded_ticks: 300,
    // The guard's bounds (perch-tasks): x ±1.1, sines and cosines ±1, velocities and the
    // force ±10. A NaN sine, an infinite velocity, the cart beyond the rail, a cosine above
    // 1 (no angle has one), a velocity and the force beyond ±10, then a clean row (the
    // bounds are inclusive: cos = 1 passes).
    faults: &[
        (upright_with(1, f32::NAN), "nonfinite1"),
        (upright_with(7, f32::NEG_INFINITY), "nonfinite7"),
        (upright_with(0, 1.5), "range0"),
        (upright_with(4, 1.25), "range4"),
        (upright_with(6, 25.0), "range6"),
        (upright_with(8, -12.0), "range8"),
        ([0.02, 0.01, -0.03, 1.0, 0.9995, 0.1, -0.2, 0.3, 0.0], "ok"),
    ],
};

const PENDULUM_INT8: Fixture<4> = Fixture {
    dir: "data/inverted-pendulum-int8",
    target: "target/firmware-int8",
    blob: Source::Int8 { from: DEFAULT_DIR },
    ..PENDULUM
};

#[test]
fn pendulum_firmware_under_qemu_matches_the_host_bit_for_bit() {
    check::<4, 64, 64, 1, Actor<4, 64, 64, 1>>(&PENDULUM);
}

#[test]
fn double_pendulum_firmware_under_qemu_matches_the_host_bit_for_bit() {
    check::<9, 64, 64, 1, Actor<9, 64, 64, 1>>(&DOUBLE_PENDULUM);
}

#[test]
fn int8_pendulum_firmware_under_qemu_matches_the_host_bit_for_bit() {
    check::<4, 64, 64, 1, QActor<4, 64, 64, 1>>(&PENDULUM_INT8);
}

/// The Cortex-M0 build (`deploy/firmware-m0`, `thumbv6m-none-eabi`: no FPU, no DSP, so the
/// portable integer path with software floats) on QEMU's `microbit` computes the int8
/// pendulum fixture's action for the observation `[0.01; 4]` with the host's bits.
#[test]
fn int8_actor_on_a_cortex_m0_under_qemu_matches_the_host_bit_for_bit() {
    let blob = std::fs::read(firmware_dir().join(PENDULUM_INT8.dir).join("policy.blob")).unwrap();
    let mut actor = Box::new(QActor::<4, 64, 64, 1>::zeroed());
    perch_core::blob::int8::decode_into(&blob, &mut actor).unwrap();
    let want = actor.forward(&[0.01; 4])[0].to_bits();

    let dir = root().join("deploy/firmware-m0");
    let target = root().join("target/firmware-m0");
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--locked"])
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", &target)
        .env_remove("PERCH_M0_BENCH")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .status()
        .expect("cargo runs");
    assert!(
        status.success(),
        "building deploy/firmware-m0 failed: {status}"
    );
    let elf = target.join("thumbv6m-none-eabi/release/perch-firmware-m0");
    let (status, stdout) = run_qemu_on("microbit", &elf);
    assert!(
        status.success(),
        "the M0 firmware exited with {status}:\n{stdout}"
    );
    assert!(
        stdout.contains(&format!("# bench 1 inferences, checksum {want:08x}")),
        "host action bits {want:08x}, firmware said:\n{stdout}"
    );
}

/// Everything the module doc says, for one fixture whose actor is `OBS-H1-H2-ACT` of type
/// `A` (float or int8).
fn check<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize, A>(f: &Fixture<OBS>)
where
    A: HostActor<OBS, ACT>,
{
    let name = f.task.name();
    if std::env::var_os("PERCH_REGENERATE_FIRMWARE_DATA").is_some() {
        match f.blob {
            Source::Int8 { from } => regenerate_int8(f, from),
            _ => regenerate::<OBS, H1, H2, ACT>(f),
        }
    }
    let dir = firmware_dir().join(f.dir);
    let (blob_path, obs_path) = (dir.join("policy.blob"), dir.join("obs.bin"));
    let blob = std::fs::read(&blob_path).unwrap();
    let obs = std::fs::read(&obs_path).unwrap();

    // The blob: the documented one, for this task and actor shape.
    if let Some(demo) = demo_blob(&f.blob) {
        assert_eq!(
            blob, demo,
            "{name}: the committed blob is not the documented demo blob (module doc)"
        );
    }
    if let Source::Int8 { from } = f.blob {
        let float = std::fs::read(firmware_dir().join(from).join("policy.blob")).unwrap();
        assert_eq!(
            blob,
            int8_blob(&float),
            "{name}: the committed int8 blob is not the documented export (module doc)"
        );
        let float_obs = std::fs::read(firmware_dir().join(from).join("obs.bin")).unwrap();
        assert_eq!(
            obs, float_obs,
            "{name}: the int8 fixture replays {from}'s observations"
        );
    }
    let mut actor = A::boxed();
    let header = A::decode(&blob, &mut actor)
        .unwrap_or_else(|e| panic!("{name}: the blob is not a {OBS}-{H1}-{H2}-{ACT} actor: {e}"));
    assert_eq!(header.meta.task.as_str(), name, "the blob names its task");

    // The observations: the recording, then exactly the fault rows.
    let row = 4 * OBS;
    assert_eq!(obs.len() % row, 0, "{name}: whole rows of {OBS} f32");
    let rows = obs.len() / row;
    assert_eq!(
        rows as u64,
        f.recorded_ticks + f.faults.len() as u64,
        "{name}: recorded ticks plus fault rows"
    );
    let expected_tail: Vec<u8> = f
        .faults
        .iter()
        .flat_map(|(r, _)| r.iter().flat_map(|x| x.to_le_bytes()))
        .collect();
    assert_eq!(
        &obs[obs.len() - expected_tail.len()..],
        expected_tail,
        "{name}: the fixture must end with the fault rows"
    );

    let (want, host_stats) = host_lines::<OBS, ACT>(&*actor, f.task, &obs);
    assert_eq!(want.len(), rows);
    // The recording is clean and every fault row trips its guard (on the host, here; on
    // the device, through the comparison below).
    let codes: Vec<&str> = want.iter().map(|l| fault_code_of(l)).collect();
    let (recorded, injected) = codes.split_at(f.recorded_ticks as usize);
    assert!(
        recorded.iter().all(|c| *c == "ok"),
        "{name}: a recorded tick faulted: {recorded:?}"
    );
    let documented: Vec<&str> = f.faults.iter().map(|(_, c)| *c).collect();
    assert_eq!(injected, documented, "{name}: the fault rows' codes");

    let elf = build_firmware(f);
    let (status, stdout) = run_qemu(&elf);
    assert!(
        status.success(),
        "{name}: firmware exited with {status}:\n{stdout}"
    );
    assert!(
        stdout.contains(&format!("# actor {OBS}-{H1}-{H2}-{ACT} task {name:?}")),
        "{name}: the firmware runs the fixture's actor:\n{stdout}"
    );
    let got: Vec<&str> = stdout
        .lines()
        .map(str::trim_end)
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .collect();
    assert_eq!(
        got.len(),
        want.len(),
        "{name}: one line per tick:\n{stdout}"
    );
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "{name}: tick {k} differs (firmware vs host)");
    }

    // The statistics: the firmware's counters are the host loop's, which are the fault
    // rows' (timing counters depend on QEMU's clock and are not compared).
    let nonfinite = documented
        .iter()
        .filter(|c| c.starts_with("nonfinite"))
        .count() as u64;
    let range = documented.iter().filter(|c| c.starts_with("range")).count() as u64;
    assert_eq!(
        (
            host_stats.ticks,
            host_stats.faults,
            host_stats.nonfinite,
            host_stats.out_of_range
        ),
        (rows as u64, nonfinite + range, nonfinite, range),
        "{name}: host statistics"
    );
    let stats = format!(
        "# stats ticks {rows} faults {} nonfinite {nonfinite} range {range} ",
        nonfinite + range
    );
    assert!(
        stdout.lines().any(|l| l.starts_with(&stats)),
        "{name}: expected a line starting {stats:?}:\n{stdout}"
    );

    // An int8 blob runs in place too (perch-core's QActorView), its derived constants in
    // a static QTables: the same 4 KB. The firmware first checks its packed assembly path
    // against the portable one on pseudo-random observations.
    let int8 = matches!(f.blob, Source::Int8 { .. });
    if int8 {
        assert!(
            stdout.contains("# int8 packed kernels match the portable path"),
            "{name}: the firmware's kernel check:\n{stdout}"
        );
    }
    check_ram::<H1, H2>(name, &stdout);

    // The C example firmware (capi/examples/qemu-c) through perch-capi: the same lines
    // (an int8 blob through perch_init_int8, its tables in a buffer of the C program's).
    let tables = if int8 {
        size_of::<perch_core::quant::QTables<OBS, H1, H2>>()
    } else {
        0
    };
    let c_elf = build_c_firmware(f, &blob_path, &obs_path, &blob, tables);
    let (status, c_stdout) = run_qemu(&c_elf);
    assert!(
        status.success(),
        "{name}: C firmware exited with {status}:\n{c_stdout}"
    );
    assert!(
        c_stdout.contains(&format!("# actor {OBS}-{H1}-{H2}-{ACT} through perch-capi")),
        "{name}: the C firmware runs the fixture's actor:\n{c_stdout}"
    );
    let c_got: Vec<&str> = c_stdout
        .lines()
        .map(str::trim_end)
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .collect();
    assert_eq!(
        c_got, got,
        "{name}: the C firmware's ticks differ from the Rust one's"
    );
    assert!(
        c_stdout.lines().any(|l| l.starts_with(&stats)),
        "{name}: expected a line starting {stats:?}:\n{c_stdout}"
    );
    // The C firmware's int8 build holds the tables in its own buffer and its stack
    // peaks in perch_init_int8's validation: bounded at 6 KB, not 4 (README, "Int8
    // actors", has the figure).
    let limit = if int8 { 6144 } else { 4096 };
    check_ram_within::<H1, H2>(&format!("{name} (C)"), &c_stdout, limit);
}

/// The `# ram static S stack P` line of a firmware's output: RAM within 4 KB.
fn check_ram<const H1: usize, const H2: usize>(name: &str, stdout: &str) {
    // RAM: the weights stay in flash, so static RAM and the stack's high-water mark
    // (printing included) fit in 4 KB for these 64-64 actors.
    check_ram_within::<H1, H2>(name, stdout, 4096);
}

/// The `# ram static S stack P` line of a firmware's output: RAM within `limit` bytes.
fn check_ram_within<const H1: usize, const H2: usize>(name: &str, stdout: &str, limit: usize) {
    let (statics, stack) = ram(name, stdout);
    eprintln!("{name}: RAM {statics} static + {stack} stack bytes");
    assert!(
        stack > 4 * (H1 + H2) && statics + stack <= limit,
        "{name}: RAM {statics} static + {stack} stack bytes, over {limit} (or a stack too \
         shallow to hold the hidden activations)"
    );
}

/// The static RAM and stack bytes of a firmware's `# ram static S stack P` line.
fn ram(name: &str, stdout: &str) -> (usize, usize) {
    let ram: Vec<usize> = stdout
        .lines()
        .find_map(|l| l.strip_prefix("# ram static "))
        .map(|r| {
            r.split(" stack ")
                .map(|v| v.trim().parse().unwrap())
                .collect()
        })
        .unwrap_or_else(|| panic!("{name}: no `# ram` line:\n{stdout}"));
    match ram[..] {
        [statics, stack] => (statics, stack),
        _ => panic!("{name}: a `# ram` line of two numbers:\n{stdout}"),
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

fn firmware_dir() -> PathBuf {
    root().join("deploy/firmware")
}

/// The blob `source` re-makes, if it is one that can be re-made.
fn demo_blob(source: &Source) -> Option<Vec<u8>> {
    match *source {
        Source::PendulumDemo {
            h1,
            h2,
            noise,
            seed,
        } => Some(perch_deploy::demo::pendulum_blob(h1, h2, noise, seed).unwrap()),
        Source::Trained | Source::Int8 { .. } => None,
    }
}

/// `perch export --quantize int8` of `float` with the default calibration.
fn int8_blob(float: &[u8]) -> Vec<u8> {
    use perch_trainer::quantize::{CALIBRATION_EPISODES, CALIBRATION_SEED, quantize_int8};
    quantize_int8(float, CALIBRATION_EPISODES, CALIBRATION_SEED)
        .unwrap()
        .blob
}

/// Re-makes an int8 fixture from fixture folder `from`: its quantized blob, its
/// observations.
fn regenerate_int8<const OBS: usize>(f: &Fixture<OBS>, from: &str) {
    let dir = firmware_dir().join(f.dir);
    std::fs::create_dir_all(&dir).unwrap();
    let src = firmware_dir().join(from);
    let float = std::fs::read(src.join("policy.blob")).unwrap();
    std::fs::write(dir.join("policy.blob"), int8_blob(&float)).unwrap();
    std::fs::copy(src.join("obs.bin"), dir.join("obs.bin")).unwrap();
}

/// The task's loop configuration at the firmware's SysTick rate (only the schedule
/// depends on the period; actions and faults do not).
fn firmware_loop<const OBS: usize, const ACT: usize>(task: Task) -> LoopConfig<OBS, ACT> {
    let period = CORE_HZ * task.spec().control_period_us / 1_000_000;
    perch_deploy::loop_config(task, period).unwrap()
}

/// Re-makes the fixture's blob (if it can be re-made) and re-records its observations.
fn regenerate<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    f: &Fixture<OBS>,
) {
    let dir = firmware_dir().join(f.dir);
    std::fs::create_dir_all(&dir).unwrap();
    let blob = match demo_blob(&f.blob) {
        Some(blob) => {
            std::fs::write(dir.join("policy.blob"), &blob).unwrap();
            blob
        }
        None => std::fs::read(dir.join("policy.blob")).unwrap(),
    };
    let mut plant = sim::MujocoPlant::<OBS, ACT>::new(f.task.name(), 0).unwrap();
    let period = plant.period_ns();
    let mut actor = perch_core::shipped::boxed_zeroed::<OBS, H1, H2, ACT>();
    let config = perch_deploy::loop_config(f.task, period).unwrap();
    let (mut control, _) = perch_deploy::decode_loop(&blob, &mut actor, config).unwrap();
    let mut obs = Vec::new();
    let config = sim::RunConfig {
        ticks: f.recorded_ticks,
        dt: period as f64 * 1e-9,
        pacing: sim::Pacing::Fast,
    };
    let outputs = sim::Outputs {
        log: None,
        observations: Some(&mut obs),
    };
    sim::run(
        &mut control,
        &mut plant,
        &mut sim::WallClock::new(),
        config,
        outputs,
    )
    .unwrap();
    for (row, _) in f.faults {
        for x in row {
            obs.extend_from_slice(&x.to_le_bytes());
        }
    }
    std::fs::write(dir.join("obs.bin"), &obs).unwrap();
}

/// Replays raw f32 rows of `OBS` values.
struct Replay<'a, const OBS: usize> {
    rows: std::slice::ChunksExact<'a, u8>,
}

impl<const OBS: usize, const ACT: usize> Plant<OBS, ACT> for Replay<'_, OBS> {
    fn read(&mut self) -> Result<[f32; OBS], PlantFailure> {
        let row = self.rows.next().ok_or(PlantFailure)?;
        let mut obs = [0.0f32; OBS];
        for (o, b) in obs.iter_mut().zip(row.chunks_exact(4)) {
            *o = f32::from_le_bytes(b.try_into().unwrap());
        }
        Ok(obs)
    }
    fn write(&mut self, _action: &[f32; ACT]) -> Result<(), PlantFailure> {
        Ok(())
    }
}

/// A clock advancing by one per reading (timing is not compared).
struct Count(u64);

impl Clock for Count {
    fn now(&mut self) -> u64 {
        self.0 += 1;
        self.0
    }
}

/// The lines the firmware must print for `actor` in `task`'s loop over `obs`, computed on
/// the host, and the loop's statistics after them.
fn host_lines<const OBS: usize, const ACT: usize>(
    actor: &impl Policy<OBS, ACT>,
    task: Task,
    obs: &[u8],
) -> (Vec<String>, Stats) {
    let mut control = ControlLoop::new(actor, firmware_loop::<OBS, ACT>(task)).unwrap();
    let mut plant = Replay::<OBS> {
        rows: obs.chunks_exact(4 * OBS),
    };
    let mut clock = Count(0);
    let lines = (0..obs.len() / (4 * OBS))
        .map(|_| {
            control.start(clock.now());
            let r = control.tick(&mut plant, &mut clock);
            let actions: Vec<String> = r
                .action
                .iter()
                .map(|a| format!("{:08x}", a.to_bits()))
                .collect();
            format!("{} {}", actions.join(" "), sim::fault_code(r.fault))
        })
        .collect();
    (lines, *control.stats())
}

/// The fault code at the end of an output line.
fn fault_code_of(line: &str) -> &str {
    line.rsplit(' ').next().unwrap_or("")
}

/// Builds the firmware for fixture `f` into its own target folder; returns the ELF.
fn build_firmware<const OBS: usize>(f: &Fixture<OBS>) -> PathBuf {
    let target = root().join(f.target);
    let dir = firmware_dir().join(f.dir);
    let mut cargo = Command::new(env!("CARGO"));
    cargo
        .args(["build", "--release", "--locked"])
        .current_dir(firmware_dir())
        .env("CARGO_TARGET_DIR", &target)
        .env_remove("PERCH_FIRMWARE_BENCH")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS");
    if f.dir == DEFAULT_DIR {
        // The firmware's default build (also `scripts/test.sh`'s): no rebuild between them.
        cargo
            .env_remove("PERCH_FIRMWARE_BLOB")
            .env_remove("PERCH_FIRMWARE_OBS");
    } else {
        cargo
            .env("PERCH_FIRMWARE_BLOB", dir.join("policy.blob"))
            .env("PERCH_FIRMWARE_OBS", dir.join("obs.bin"));
    }
    let status = cargo.status().expect("cargo runs");
    assert!(
        status.success(),
        "building the firmware for {} failed: {status}",
        f.task
    );
    target.join("thumbv7em-none-eabihf/release/perch-firmware")
}

/// Builds perch-capi for the Cortex-M4F (one target folder for every fixture) and the C
/// example firmware around fixture `f`'s blob and observations (`tables`: the bytes of
/// an int8 blob's tables buffer, 0 for a float blob); returns the ELF.
fn build_c_firmware<const OBS: usize>(
    f: &Fixture<OBS>,
    blob_path: &Path,
    obs_path: &Path,
    blob: &[u8],
    tables: usize,
) -> PathBuf {
    // The int8 build has perch-capi's `int8` feature, in a target folder of its own (the
    // tests run in parallel, and each links its own library).
    let (target, features) = if tables > 0 {
        (root().join("target/capi-firmware-int8"), "int8")
    } else {
        (root().join("target/capi-firmware"), "")
    };
    let status = Command::new(env!("CARGO"))
        .args(["build", "--profile", "capi", "--locked", "-p", "perch-capi"])
        .args(["--features", features])
        .args(["--target", "thumbv7em-none-eabihf"])
        .current_dir(root())
        .env("CARGO_TARGET_DIR", &target)
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .status()
        .expect("cargo runs");
    assert!(status.success(), "building perch-capi for thumbv7em failed");
    let lib = target.join("thumbv7em-none-eabihf/capi/libperch_capi.a");
    let header = perch_core::blob::decode_any_header(blob).unwrap();
    let offset = perch_core::blob::any_body_offset(&header, blob.len()).unwrap();
    let kind = if tables > 0 { "-int8" } else { "" };
    let elf = target.join(format!("{}{kind}-c.elf", f.task.name()));
    let status = Command::new("bash")
        .arg(root().join("capi/examples/qemu-c/build.sh"))
        .args([lib.as_path(), blob_path, obs_path, elf.as_path()])
        .env("PERCH_BLOB_PAD", ((4 - offset % 4) % 4).to_string())
        .env("PERCH_TABLES_BYTES", tables.to_string())
        .status()
        .expect("bash runs");
    assert!(
        status.success(),
        "building the C firmware failed (arm-none-eabi-gcc: scripts/setup.sh --qemu)"
    );
    elf
}

fn run_qemu(elf: &Path) -> (std::process::ExitStatus, String) {
    run_qemu_on("mps2-an386", elf)
}

fn run_qemu_on(machine: &str, elf: &Path) -> (std::process::ExitStatus, String) {
    let out = Command::new("timeout")
        .arg("120")
        .arg("qemu-system-arm")
        .args(["-M", machine, "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .arg("-kernel")
        .arg(elf)
        .output();
    let out = match out {
        Ok(o) => o,
        Err(e) => panic!("cannot run timeout/qemu-system-arm ({e}): run scripts/setup.sh --qemu"),
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("qemu-system-arm: not found")
            && out.status.code() != Some(127)
            && out.status.code() != Some(126),
        "qemu-system-arm is missing: run scripts/setup.sh --qemu ({stderr})"
    );
    assert_ne!(
        out.status.code(),
        Some(124),
        "QEMU timed out (firmware hung?)"
    );
    (
        out.status,
        String::from_utf8(out.stdout).expect("ASCII output"),
    )
}
