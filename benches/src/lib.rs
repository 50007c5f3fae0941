//! Criterion benchmarks of the stack's hot paths live in `benches/`; run them with
//! `cargo bench -p stack-benches`.
