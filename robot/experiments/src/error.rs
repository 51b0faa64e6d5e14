//! The experiments' one error type.

/// Why an experiment could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An argument, a map or a result that the experiment refuses, in one
    /// sentence naming what and why.
    #[error("{0}")]
    Refused(String),
    /// A failure of a file or of a library the experiment drives, with what
    /// was being done (the path, the step).
    #[error("{what}: {source}")]
    During {
        what: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error(transparent)]
    OpenCv(#[from] opencv::Error),
    #[error(transparent)]
    Dualcam(#[from] homeseek_dualcam::DualcamError),
    /// The household objects' photos could not be loaded.
    #[error(transparent)]
    Household(#[from] homeseek_sim::household::HouseholdError),
    /// A photo could not be read as a texture.
    #[error(transparent)]
    Photo(#[from] homeseek_sim::photo::PhotoError),
    #[error(transparent)]
    Vision(#[from] homeseek_vision::VisionError),
    /// zenoh, or a model, said no (its own words).
    #[error("{0}")]
    Library(Box<dyn std::error::Error + Send + Sync>),
    /// A plot could not be drawn.
    #[error("{0}")]
    Plot(String),
    /// A file, as the system says.
    #[error(transparent)]
    File(#[from] std::io::Error),
    #[error(transparent)]
    Id(#[from] homeseek_keyexprs::IdError),
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
    #[error(transparent)]
    Query(#[from] homeseek_zenoh::QueryError),
    #[error(transparent)]
    Walker(#[from] homeseek_sim::people::WalkerError),
    #[error(transparent)]
    Sim(#[from] homeseek_sim::SimError),
    #[error(transparent)]
    Energy(#[from] homeseek_dualcam::energy::model::EnergyError),
    #[error(transparent)]
    Recognize(#[from] homeseek_dualcam::recognise::RecogniseError),
    #[error(transparent)]
    Model(#[from] homeseek_dualcam::model::ModelError),
    #[error(transparent)]
    Agent(#[from] homeseek_search::agent::AgentError),
    #[error(transparent)]
    Map(#[from] homeseek_search::map::MapError),
    #[error(transparent)]
    Template(#[from] indicatif::style::TemplateError),
    #[error(transparent)]
    Join(#[from] tokio::task::JoinError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Csv(#[from] csv::Error),
    #[error(transparent)]
    Escalation(#[from] homeseek_escalation::InvalidParam),
    #[error(transparent)]
    CloudRecognise(#[from] homeseek_cloud_recognise::RecogniseError),
}

/// The experiments' results.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Refuses with a sentence (the experiments' `bail!`).
macro_rules! refuse {
    ($($t:tt)*) => {
        return Err($crate::error::Error::Refused(format!($($t)*)))
    };
}
pub(crate) use refuse;

/// Adds what was being done to a library's error.
pub trait During<T> {
    /// `what` is computed only on failure.
    fn during(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T> During<T> for Option<T> {
    fn during(self, what: impl FnOnce() -> String) -> Result<T> {
        self.ok_or_else(|| Error::Refused(what()))
    }
}

impl<T, E: std::error::Error + Send + Sync + 'static> During<T> for std::result::Result<T, E> {
    fn during(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| Error::During {
            what: what(),
            source: Box::new(e),
        })
    }
}
