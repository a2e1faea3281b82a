//! The error of data_prep's geometric stages (lifting, hidden-point removal, sampling). They see
//! no files, so the message says what is wrong and the caller (mpsim's `prep`) adds the scene
//! and view it was working on.

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PrepError {
    /// The input is unusable: an empty or non-finite cloud, sizes that disagree, bad options.
    #[error("{0}")]
    Invalid(String),
    /// The convex hull of the flipped cloud could not be computed (degenerate geometry).
    #[error("hidden-point removal: convex hull failed: {0}")]
    Hull(String),
}

pub type PrepResult<T> = Result<T, PrepError>;

pub(crate) fn invalid<T>(msg: impl Into<String>) -> PrepResult<T> {
    Err(PrepError::Invalid(msg.into()))
}
