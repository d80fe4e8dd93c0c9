//! The three things a control loop talks to: the [`Plant`] it reads and drives, the
//! [`Clock`] that times it, and the [`Policy`] that maps observations to actions.
//!
//! Contracts: `Clock::now` is monotonic (it may wrap; the loop measures with wrapping
//! differences); `Policy::act` is a pure function of the observation; a `Plant` may fail
//! to read or write, and the loop counts that as a fault instead of stopping.

/// A plant failed to deliver an observation or to take an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlantFailure;

/// The system under control: sensors in, actuators out.
pub trait Plant<const OBS: usize, const ACT: usize> {
    /// Reads the current observation.
    fn read(&mut self) -> Result<[f32; OBS], PlantFailure>;
    /// Applies an action (already guarded and clamped by the loop).
    fn write(&mut self, action: &[f32; ACT]) -> Result<(), PlantFailure>;
}

/// A monotonic time source in ticks of a fixed rate (cycles, microseconds, ...).
///
/// If a reading is ever earlier than the one before (a hardware counter's missed wrap),
/// the loop counts that tick's compute time as zero rather than as a wrapped difference.
pub trait Clock {
    /// The current time in clock ticks.
    fn now(&mut self) -> u64;
}

/// A control policy: observation in, action out.
pub trait Policy<const OBS: usize, const ACT: usize> {
    /// The action for `obs`. May return non-finite values; the loop guards them.
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT];
}

impl<const OBS: usize, const ACT: usize, P: Policy<OBS, ACT> + ?Sized> Policy<OBS, ACT> for &P {
    fn act(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        (**self).act(obs)
    }
}
