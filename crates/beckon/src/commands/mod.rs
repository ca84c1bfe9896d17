//! One module per top-level subcommand.

pub mod bench;
pub mod data;
pub mod demo;
pub mod doctor;
pub mod eval;
pub mod label;
pub mod model_args;
pub mod models;
pub mod perceive;
pub mod replay;
pub mod ros2;
pub mod run;
pub mod rvae;
pub mod train;
pub mod trials;
pub mod values;

/// The engagement rule `run` and `eval trials` use: the checkpoint's, with `--tau` if given.
fn engagement_rule(ckpt: &beckon_models::Checkpoint, tau: Option<f32>) -> anyhow::Result<beckon_models::EngagementConfig> {
    let rule = ckpt.header.engagement_rule(tau);
    match rule.problem() {
        Some(problem) => anyhow::bail!("--tau: {problem}"),
        None => Ok(rule),
    }
}

/// `run`'s source ended before the frames its header declares: every output is complete, the
/// exit code (3) says the input was not.
#[derive(Debug)]
pub struct EndedEarly;

impl std::fmt::Display for EndedEarly {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the source ended early")
    }
}

impl std::error::Error for EndedEarly {}

/// A value from outside the command line (an environment variable) that the command line
/// would have refused: the same exit code as clap's usage errors (2).
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// `doctor` found something the main job needs missing (the FAIL lines say what).
#[derive(Debug)]
pub struct NotReady;

impl std::fmt::Display for NotReady {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("this machine is not ready: fix the FAIL lines above")
    }
}

impl std::error::Error for NotReady {}
