//! perch-trainer: the host side of perch. MuJoCo tasks ([`env`]), the batched network
//! engine ([`nn`]), and (to come) DDPG, the training loop, export and experiments.

pub mod env;
pub mod error;
pub mod nn;

pub use error::Error;
