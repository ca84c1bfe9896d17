//! One module per top-level subcommand.

pub mod bench;
pub mod data;
pub mod demo;
pub mod eval;
pub mod model_args;
pub mod models;
pub mod perceive;
pub mod run;
pub mod rvae;
pub mod train;
pub mod trials;
