//! The estimator's errors: [`EstimatorError`] for what makes a call impossible,
//! [`NoPose`] for one query without a pose.

use thiserror::Error;

use crate::data::DataError;
use crate::geometry::GeometryError;
use crate::model::ModelError;

/// The estimator's one error type. Each variant says which input was bad
/// (file, view index, query index) in `context`. Sources are boxed to keep
/// `Result`s small.
#[derive(Debug, Error)]
pub enum EstimatorError {
    #[error("{context}: {source}")]
    Model {
        context: String,
        #[source]
        source: Box<ModelError>,
    },
    #[error("{context}: {source}")]
    Geometry {
        context: String,
        #[source]
        source: Box<GeometryError>,
    },
    #[error("{context}: {source}")]
    Data {
        context: String,
        #[source]
        source: Box<DataError>,
    },
    /// An option or an in-memory input is unusable.
    #[error("{what}: {message}")]
    Input { what: String, message: String },
}

pub type Result<T, E = EstimatorError> = std::result::Result<T, E>;

/// Attach context to a lower layer's error.
pub trait Context<T> {
    fn context(self, what: impl FnOnce() -> String) -> Result<T>;
}

macro_rules! impl_context {
    ($err:ty, $variant:ident) => {
        impl<T> Context<T> for std::result::Result<T, $err> {
            fn context(self, what: impl FnOnce() -> String) -> Result<T> {
                self.map_err(|source| EstimatorError::$variant { context: what(), source: Box::new(source) })
            }
        }
    };
}
impl_context!(ModelError, Model);
impl_context!(GeometryError, Geometry);
impl_context!(DataError, Data);

pub(crate) fn input_error(what: impl Into<String>, message: impl Into<String>) -> EstimatorError {
    EstimatorError::Input { what: what.into(), message: message.into() }
}

/// Why a query got no pose. Recorded per query; never fails a batch.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum NoPose {
    /// The query's intrinsics or box cannot be used (e.g. an empty box).
    #[error("invalid query: {0}")]
    InvalidQuery(String),
    #[error("{kept} pixels with confidence above tau_min = {tau_min}, need at least {needed}")]
    TooFewPixels { kept: usize, needed: usize, tau_min: f32 },
    #[error("PnP failed: {0}")]
    Pnp(GeometryError),
    /// No box was given and detection found no crop with a pose.
    #[error("object not detected: {0}")]
    NotDetected(String),
}

impl NoPose {
    /// A short machine-readable tag: `invalid_query`, `too_few_pixels`, `pnp_failed`, `not_detected`.
    pub fn tag(&self) -> &'static str {
        match self {
            NoPose::InvalidQuery(_) => "invalid_query",
            NoPose::TooFewPixels { .. } => "too_few_pixels",
            NoPose::Pnp(_) => "pnp_failed",
            NoPose::NotDetected(_) => "not_detected",
        }
    }
}
