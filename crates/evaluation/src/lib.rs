//! The paper's evaluation (section V): metrics, stratified group folds, the cross-subject and
//! cross-scene protocols, reports and plots.

pub mod folds;
pub mod metrics;
pub mod plots;
pub mod protocol;
pub mod realism;
pub mod report;
pub mod tsne;

pub use protocol::{cross_subject_splits, run_split, AugmentConfig, ExperimentConfig, SplitOutcome};
pub use report::{ConfigReport, Report, Summary};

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
}
