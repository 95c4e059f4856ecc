//! The `densebody` binary.
fn main() {}
