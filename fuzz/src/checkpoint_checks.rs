//! The `checkpoint_decode` target: perch-trainer's checks of `checkpoint.bin`, everything a
//! resume verifies before it restores anything (`perch_trainer::train::check_checkpoint`).
//!
//! Input: the first byte chooses the mode, the rest is the file. With bit 0 set the rest is
//! a body and the check appends its CRC-32, so mutations reach the decoder behind the
//! checksum; otherwise the rest is the file as it is.
//!
//! Checks:
//! - no input panics or aborts (a panic is the fuzzer's crash);
//! - a file whose last four bytes are not the CRC-32 of the others is refused;
//! - an accepted file is accepted again (the checks are a function of the bytes), and the
//!   same file with one bit flipped (at a position drawn from its CRC) is refused.
//!
//! A configuration whose replay holds more than [`MAX_FUZZ_BUFFER`] transitions is not
//! checked further: what it would test is an allocation of up to 10^8 transitions, not the
//! decoder.

use perch_trainer::checkpoint;
use perch_trainer::train::check_checkpoint;

/// The largest replay capacity a fuzzed configuration is checked with.
pub const MAX_FUZZ_BUFFER: usize = 1 << 16;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Whether `file` ends in the CRC-32 of what comes before.
fn checksum_holds(file: &[u8]) -> bool {
    let Some(split) = file.len().checked_sub(4) else {
        return false;
    };
    let (body, tail) = file.split_at(split);
    tail == CRC.checksum(body).to_le_bytes()
}

/// The `checkpoint_decode` target (see the module doc).
pub fn checkpoint_decode(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut file = rest.to_vec();
    if mode & 1 == 1 {
        file.extend_from_slice(&CRC.checksum(rest).to_le_bytes());
    }
    if let Ok(config) = checkpoint::decode_config(&file)
        && config.buffer_size > MAX_FUZZ_BUFFER
    {
        return;
    }
    let verdict = check_checkpoint(&file);
    if !checksum_holds(&file) {
        assert!(
            verdict.is_err(),
            "a file with a wrong checksum was accepted"
        );
    }
    if verdict.is_ok() {
        assert_eq!(check_checkpoint(&file), verdict, "the verdict changed");
        let bit = CRC.checksum(&file) as usize % (file.len() * 8);
        let mut flipped = file.clone();
        flipped[bit / 8] ^= 1 << (bit % 8);
        assert!(
            check_checkpoint(&flipped).is_err(),
            "bit {bit} of an accepted checkpoint flipped, still accepted"
        );
    }
}

#[cfg(test)]
mod tests {
    /// The committed seeds are real checkpoints, so the fuzzer starts from accepted files.
    #[test]
    fn the_seeds_are_accepted() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/checkpoint_decode");
        for name in ["seed-raw", "seed-body"] {
            let data = std::fs::read(dir.join(name)).unwrap();
            let mut file = data[1..].to_vec();
            if data[0] & 1 == 1 {
                file.extend_from_slice(&super::CRC.checksum(&data[1..]).to_le_bytes());
            }
            assert_eq!(
                perch_trainer::train::check_checkpoint(&file),
                Ok(()),
                "{name}"
            );
        }
    }
}
