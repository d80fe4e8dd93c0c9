//! perch-deploy: runs an exported policy in a fixed-timestep control loop.
#![no_std]
