//! The paper's evaluation (section V): metrics, stratified group folds, the cross-subject and
//! cross-scene protocols, the deployment trials, reports and plots, and MINT-RVAE's realism score.

pub mod adaptation;
pub mod bench;
pub mod calibration;
pub mod checkpoints;
pub mod folds;
pub mod metrics;
pub mod offline_trials;
pub mod output;
pub mod plots;
pub mod protocol;
pub mod realism;
pub mod recipe;
pub mod report;
pub mod rule_trials;
pub mod scoring;
pub mod stress;
pub mod timegan;
pub mod trials;
pub mod tsne;

pub use protocol::{cross_subject_splits, fit, run_protocol, run_split, AugmentConfig, ExperimentConfig, Fitted, SplitOutcome};
pub use report::{ConfigReport, DataFacts, Report, Summary};

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A session is on both sides of a split.
    #[error("session {0} is in both the training and the test split")]
    Leak(String),
    /// Fewer sessions than folds.
    #[error("{sessions} sessions cannot make {folds} folds")]
    TooFewSessions {
        /// Sessions with tracks.
        sessions: usize,
        /// Folds asked for.
        folds: usize,
    },
    /// Features could not be built.
    #[error(transparent)]
    Features(#[from] beckon_features::FeatureError),
    /// Training failed.
    #[error(transparent)]
    Model(#[from] beckon_models::ModelError),
    /// A plot could not be drawn.
    #[error("plot {0}: {1}")]
    Plot(String, String),
    /// The realism score's inputs do not fit together.
    #[error("realism: {0}")]
    Realism(String),
    /// A record could not be turned into JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A protocol's sessions could not be chosen.
    #[error("{0}")]
    Sessions(String),
    /// A report file could not be written (nothing is left under its name).
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file or folder.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}
