//! HIL-SERL's spatial-embedding pooling head (benches/vision/pooling.rs): not in the learner's
//! path, measured by `cargo bench --bench vision`; its own tests run here.

#[path = "../benches/vision/pooling.rs"]
#[allow(dead_code, reason = "the bench uses what these tests do not")]
mod pooling;
