//! What a command of ours fails with: an error and the exit code it
//! deserves (the exit-code contract of every binary: 2 for bad input, 1 for
//! anything else; 0 and 130 are a run's own). The command line and the
//! bridge return it; the stage runner's errors map to the same codes.

/// An error and the exit code it deserves: 2 for bad input (scenario,
/// arguments, output folder), 1 for anything else.
#[derive(Debug)]
pub struct Failure {
    /// What went wrong.
    pub error: anyhow::Error,
    /// The process exit code.
    pub code: u8,
}

/// A failure that is not bad input (exit code 1).
pub fn fail1(e: impl Into<anyhow::Error>) -> Failure {
    Failure {
        error: e.into(),
        code: 1,
    }
}

impl Failure {
    /// Bad input: exit code 2.
    pub fn usage(error: impl Into<anyhow::Error>) -> Self {
        Self {
            error: error.into(),
            code: 2,
        }
    }
}

/// A name that is no topic is bad input.
impl From<crate::topics::UnknownTopic> for Failure {
    fn from(e: crate::topics::UnknownTopic) -> Self {
        Self::usage(e)
    }
}

/// A name that is no topic (bad input), naming the topics.
pub fn unknown_topic(name: &str) -> Failure {
    crate::topics::UnknownTopic(name.to_owned()).into()
}

/// The scenario of a `--scenario FILE` option (the built-in one without it);
/// a bad file is bad input.
pub fn load_scenario(
    path: Option<&std::path::Path>,
) -> Result<anticipate_model::Scenario, Failure> {
    anticipate_model::Scenario::load_or_paper(path).map_err(Failure::usage)
}

/// An `--out` folder that cannot be created or written is bad input, found
/// before any work is done (see `anticipate_model::output::check_out_dir`).
pub fn check_out_dir(dir: &std::path::Path) -> Result<(), Failure> {
    anticipate_model::output::check_out_dir(dir).map_err(|e| Failure::usage(anyhow::anyhow!(e)))
}
