//! `egonav`: the command line of the EgoNav navigation stack and its test bench.

fn main() {}
