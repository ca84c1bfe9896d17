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

/// The engagement rule `run`, `replay`, `label` and `eval trials` use: the checkpoint's; with
/// `--operating-point F`, the stored curve's rule of least lag with at most F false engagements
/// a minute on its validation sessions; with `--tau`, that threshold.
fn engagement_rule(
    ckpt: &beckon_intent::LiveCheckpoint,
    tau: Option<f32>,
    operating_point: Option<f64>,
) -> anyhow::Result<beckon_models::EngagementConfig> {
    let rule = match operating_point {
        Some(max) => {
            let point = ckpt.header.rule_at(max).map_err(|e| anyhow::anyhow!("--operating-point {max}: {e}"))?;
            eprintln!(
                "operating point: at most {max} false engagements a minute -> on its validation sessions {:.2} a minute, median lag {}",
                point.false_engagements_per_min,
                point.lag_s.map_or_else(|| "never".to_owned(), |l| format!("{l:.2} s"))
            );
            point.rule
        }
        None => ckpt.header.engagement_rule(None),
    };
    let rule = beckon_models::CheckpointHeader::with_tau(rule, tau);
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
