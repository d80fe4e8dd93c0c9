//! The `perch` command line.
fn main() {}
