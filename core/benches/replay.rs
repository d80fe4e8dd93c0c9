//! (placeholder benchmark, filled by the perch-core work)
fn main() {}
