//! Custom Burn ops.

pub mod selective_scan;
