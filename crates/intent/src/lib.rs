//! The live intent model, as a robot's pipeline runs it: a checkpoint read without a training
//! framework (its header and burnpack weights), the paper's GRU, LSTM and one-block Transformer
//! (section V.A) stepped frame by frame on plain vectors, and the engagement rule a checkpoint
//! carries. Training (burn) lives in `beckon-models`, which writes what this reads; nothing here
//! depends on it, so the live path builds in seconds and cross-compiles to small boards.

pub mod burnpack;
pub mod checkpoint;
pub mod config;
pub mod engagement;
pub mod step;
pub mod streamer;

pub use checkpoint::{load, CheckpointError, CheckpointHeader, FirstProbability, LiveCheckpoint, Stepping};
pub use config::{Arch, TemporalConfig};
pub use engagement::{ApproachGate, Engagement, EngagementConfig, EngagementPhase, OperatingPoint, Transition};
pub use step::LiveModel;
pub use streamer::{temperature_scaled, Streamer};
