//! The Cortex-M4F firmware (`deploy/firmware`) under QEMU computes the same actions as
//! the host, bit for bit.
//!
//! The test builds the firmware (release, `--locked`, into `target/firmware`) with its
//! committed fixture (`deploy/firmware/data/`: the 4-64-64-1 demo blob and a recorded
//! observation sequence ending in injected faults), runs it on QEMU's `mps2-an386` under
//! `timeout`, and compares every printed action (hex f32 bits) and fault code with the
//! host's [`ControlLoop`] over the same blob and observations. A missing
//! `qemu-system-arm` is a failure, not a skip (`scripts/setup.sh --qemu` installs it).
//!
//! Fixture provenance: the blob must equal `demo::pendulum_blob(64, 64, 1e-3, 1)`
//! (checked here). The observations were recorded from the simulator with that blob;
//! `PERCH_REGENERATE_FIRMWARE_DATA=1 cargo test -p perch-tests --test firmware_qemu`
//! rewrites both files (the recording comes from MuJoCo, so it is not re-checked).

use perch_core::mlp::Actor;
use perch_deploy::plant::PlantFailure;
use perch_deploy::{Clock, ControlLoop, Plant, sim};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Seed and noise of the fixture's demo blob.
const BLOB_SEED: u64 = 1;
const BLOB_NOISE: f32 = 1e-3;
/// Recorded ticks before the injected fault rows.
const RECORDED_TICKS: u64 = 200;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

fn data_dir() -> PathBuf {
    root().join("deploy/firmware/data")
}

/// Observation rows appended after the recording so that every guard acts on the device:
/// non-finite angle, infinite velocity, cart beyond the rail, then a clean row.
fn fault_rows() -> Vec<[f32; 4]> {
    vec![
        [0.0, f32::NAN, 0.0, 0.0],
        [0.0, 0.0, f32::INFINITY, 0.0],
        [5.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, -100.0],
        [0.01, -0.02, 0.05, 0.1],
    ]
}

fn regenerate() {
    let blob = perch_deploy::demo::pendulum_blob(64, 64, BLOB_NOISE, BLOB_SEED).unwrap();
    let actor = perch_core::shipped::decode_boxed::<4, 1>(&blob).unwrap();
    let mut plant = sim::MujocoPlant::<4, 1>::new("inverted-pendulum", 0).unwrap();
    let period = plant.period_ns();
    let mut lp = ControlLoop::new(actor, pendulum_loop(period)).unwrap();
    let mut obs = Vec::new();
    let config = sim::RunConfig {
        ticks: RECORDED_TICKS,
        dt: period as f64 * 1e-9,
        pacing: sim::Pacing::Fast,
    };
    let outputs = sim::Outputs {
        log: None,
        observations: Some(&mut obs),
    };
    sim::run(
        &mut lp,
        &mut plant,
        &mut sim::WallClock::new(),
        config,
        outputs,
    )
    .unwrap();
    for row in fault_rows() {
        for x in row {
            obs.extend_from_slice(&x.to_le_bytes());
        }
    }
    std::fs::write(data_dir().join("policy.blob"), &blob).unwrap();
    std::fs::write(data_dir().join("obs.bin"), &obs).unwrap();
}

/// Replays raw f32 rows.
struct Replay<'a> {
    rows: std::slice::ChunksExact<'a, u8>,
}

impl Plant<4, 1> for Replay<'_> {
    fn read(&mut self) -> Result<[f32; 4], PlantFailure> {
        let row = self.rows.next().ok_or(PlantFailure)?;
        let mut obs = [0.0f32; 4];
        for (o, b) in obs.iter_mut().zip(row.chunks_exact(4)) {
            *o = f32::from_le_bytes(b.try_into().unwrap());
        }
        Ok(obs)
    }
    fn write(&mut self, _action: &[f32; 1]) -> Result<(), PlantFailure> {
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

/// The lines the firmware must print for `blob` and `obs`, computed on the host.
fn host_lines(blob: &[u8], obs: &[u8]) -> Vec<String> {
    let mut actor = Box::new(Actor::<4, 64, 64, 1>::zeroed());
    // The firmware's period: 25 MHz SysTick × 40 ms (only the schedule depends on it).
    let (mut lp, _) =
        perch_deploy::decode_loop(blob, &mut actor, pendulum_loop(1_000_000)).unwrap();
    let mut plant = Replay {
        rows: obs.chunks_exact(16),
    };
    let mut clock = Count(0);
    (0..obs.len() / 16)
        .map(|_| {
            lp.start(clock.now());
            let r = lp.tick(&mut plant, &mut clock);
            format!("{:08x} {}", r.action[0].to_bits(), sim::fault_code(r.fault))
        })
        .collect()
}

fn build_firmware() -> PathBuf {
    let dir = root().join("deploy/firmware");
    let target = root().join("target/firmware");
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--locked"])
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", &target)
        .env_remove("PERCH_FIRMWARE_BLOB")
        .env_remove("PERCH_FIRMWARE_OBS")
        .env_remove("PERCH_FIRMWARE_BENCH")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .status()
        .expect("cargo runs");
    assert!(status.success(), "building the firmware failed: {status}");
    target.join("thumbv7em-none-eabihf/release/perch-firmware")
}

fn run_qemu(elf: &Path) -> (std::process::ExitStatus, String) {
    let out = Command::new("timeout")
        .arg("120")
        .arg("qemu-system-arm")
        .args(["-M", "mps2-an386", "-nographic"])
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

#[test]
fn firmware_under_qemu_matches_the_host_bit_for_bit() {
    if std::env::var_os("PERCH_REGENERATE_FIRMWARE_DATA").is_some() {
        regenerate();
    }
    let blob = std::fs::read(data_dir().join("policy.blob")).unwrap();
    let obs = std::fs::read(data_dir().join("obs.bin")).unwrap();
    assert_eq!(
        blob,
        perch_deploy::demo::pendulum_blob(64, 64, BLOB_NOISE, BLOB_SEED).unwrap(),
        "the committed blob is not the documented demo blob (regenerate, see module doc)"
    );
    assert_eq!(obs.len() % 16, 0);
    let tail = &obs[obs.len() - 16 * fault_rows().len()..];
    let expected_tail: Vec<u8> = fault_rows()
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    assert_eq!(
        tail, expected_tail,
        "the fixture must end with the fault rows"
    );

    let want = host_lines(&blob, &obs);
    let elf = build_firmware();
    let (status, stdout) = run_qemu(&elf);
    assert!(status.success(), "firmware exited with {status}:\n{stdout}");
    let got: Vec<&str> = stdout
        .lines()
        .map(str::trim_end)
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .collect();
    assert_eq!(got.len(), want.len(), "one line per tick:\n{stdout}");
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "tick {k} differs (firmware vs host)");
    }
    // The guards acted on the device too.
    let faults: Vec<&str> = got.iter().rev().take(5).rev().map(|l| &l[9..]).collect();
    assert_eq!(
        faults,
        ["nonfinite1", "nonfinite2", "range0", "range3", "ok"]
    );
    assert!(
        stdout.contains(&format!(
            "# stats ticks {} faults 4 nonfinite 2 range 2",
            want.len()
        )),
        "{stdout}"
    );
}

/// The inverted pendulum's loop configuration at `period_ticks` ticks per period.
fn pendulum_loop(period_ticks: u64) -> perch_deploy::LoopConfig<4, 1> {
    perch_deploy::loop_config(perch_tasks::Task::InvertedPendulum, period_ticks).unwrap()
}
